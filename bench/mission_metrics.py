"""Take-off and landing figures of a commanded flight (README, "Commanded flight").

    .venv/bin/python bench/mission_metrics.py --scenario clelia_mass --controller nn
    .venv/bin/python bench/mission_metrics.py --controller nn --estimator kalman

Flies ``params/missions/clelia.yaml`` from the floor (``quadnn sim --mission``: over the
mission file's floor, the thrust-scaled ground effect) and prints the take-off's height error
from 1 s after its segment ends, its overshoot, whether a rotor clipped after the first 100 ms
of it, the simulator's touchdown (``meta["floor_contacts"]``: time and vertical speed), the
largest height after it, the time from touchdown to IDLE, the deepest penetration of the floor,
whether the weights changed on the floor, and the largest thrust (% of hover) and torque (% of
the limit) steps between consecutive commands at the phase switches and over the whole flight
(arm to disarm). ``--estimator`` replaces the scenario's estimator (``differences``: the
paper's raw finite differences; ``kalman``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from quadnn_core.guards import TORQUE_MAX_DEFAULT
from quadnn_tools.cli import run_scenario

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="clelia_mass")
    ap.add_argument("--controller", default="nn")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--estimator", default=None, choices=("differences", "kalman"))
    args = ap.parse_args()
    over = {} if args.estimator is None else {"estimator": {"kind": args.estimator}}
    log, run = run_scenario(args.scenario, args.controller, args.seed, duration=70.0,
                            mission=ROOT / "params/missions/clelia.yaml", sim_overrides=over)
    tr: dict[tuple[str, str], float] = {}
    for t_i, old, new, _ in log.meta["phase_transitions"]:  # type: ignore[attr-defined]
        tr.setdefault((old, new), t_i)
    t, h, h_d = log.t, -log.p[:, 2], -log.p_d[:, 2]
    end = tr[("takeoff", "hover")]
    settled = (t >= end + 1.0) & (t < tr[("hover", "track")])
    climb = (t >= tr[("armed", "takeoff")]) & (t < tr[("hover", "track")])
    spooled = (t >= tr[("armed", "takeoff")] + 0.1) & (t < tr[("hover", "track")])
    contacts = log.meta["floor_contacts"]
    t_c, vz_c = contacts[0]  # type: ignore[index]
    idle = tr[("land", "idle")]
    floor = ((t > tr[("idle", "armed")]) & (t < tr[("armed", "takeoff")] + 0.3)) | (t > idle)
    w_floor = float(np.ptp(log.theta_norms[floor], axis=0).max())
    hover = run.airframe.mass * run.airframe.gravity
    limit = np.array(TORQUE_MAX_DEFAULT)
    dT_all = np.abs(np.diff(log.T)) / hover
    dtau_all = (np.abs(np.diff(log.tau, axis=0)) / limit).max(axis=1)
    dT, dtau, at = 0.0, 0.0, ""
    for t_switch, old, new, _ in log.meta["phase_transitions"]:  # type: ignore[attr-defined]
        i = int(np.searchsorted(t, t_switch - 1e-9))
        w = slice(max(i - 1, 0), i + 2)  # the steps between rows i-1 .. i+2
        dT = max(dT, float(dT_all[w].max()))
        if float(dtau_all[w].max()) > dtau:
            dtau, at = float(dtau_all[w].max()), f"{old} -> {new} at {t_switch:.2f} s"
    flown = ((t >= tr[("idle", "armed")]) & (t <= idle + 0.5))[1:]
    k = int(np.argmax(np.where(flown, dtau_all, -1.0)))
    est = args.estimator or run.sim.estimator.kind
    print(f"{args.scenario} {args.controller} seed {args.seed} ({est}): take-off height error "
          f"from 1 s after the segment {100 * np.abs(h - h_d)[settled].max():.2f} cm, overshoot "
          f"{100 * (h[climb].max() - 1.0):.2f} cm, rotors clipped after 100 ms: "
          f"{int(log.saturated[spooled].sum())} ticks; {len(contacts)} touchdown(s), first at "
          f"{t_c:.3f} s, {vz_c:.3f} m/s, highest after {100 * h[t >= t_c].max():.2f} cm, idle "
          f"{idle - t_c:.2f} s after it; deepest in the floor {1000 * -h.min():.2f} mm; "
          f"weights' change on the floor {w_floor:.3g}; steps at the switches "
          f"{100 * dT:.1f} % hover thrust, {100 * dtau:.1f} % torque limit ({at}); over the "
          f"flight "
          f"{100 * dT_all[flown].max():.1f} %, {100 * dtau_all[k]:.1f} % (t = {t[k + 1]:.2f} s, "
          f"phase {log.phase[k + 1]})")


if __name__ == "__main__":
    main()
