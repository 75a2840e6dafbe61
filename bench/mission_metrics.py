"""Take-off and landing figures of a commanded flight (README, "Commanded flight").

    .venv/bin/python bench/mission_metrics.py --scenario clelia_mass --controller nn

Flies ``params/missions/clelia.yaml`` from the floor (``quadnn sim --mission``) and prints the
take-off's height error from 1 s after its segment ends, its overshoot, the vertical speed at
first floor contact, the largest height after it, the time from contact to IDLE, and the
largest thrust (% of hover) and torque (% of the limit) steps at the phase switches.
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
    args = ap.parse_args()
    log, run = run_scenario(args.scenario, args.controller, args.seed, duration=70.0,
                            mission=ROOT / "params/missions/clelia.yaml")
    tr: dict[tuple[str, str], float] = {}
    for t_i, old, new, _ in log.meta["phase_transitions"]:  # type: ignore[attr-defined]
        tr.setdefault((old, new), t_i)
    t, h, h_d = log.t, -log.p[:, 2], -log.p_d[:, 2]
    end = tr[("takeoff", "hover")]
    settled = (t >= end + 1.0) & (t < tr[("hover", "track")])
    climb = (t >= tr[("armed", "takeoff")]) & (t < tr[("hover", "track")])
    first = int(np.argmax((t >= tr[("hover", "land")]) & (h <= 1e-9)))
    hover = run.airframe.mass * run.airframe.gravity
    limit = np.array(TORQUE_MAX_DEFAULT)
    dT, dtau = 0.0, 0.0
    for t_switch, *_ in log.meta["phase_transitions"]:  # type: ignore[attr-defined]
        i = int(np.searchsorted(t, t_switch - 1e-9))
        w = slice(max(i - 1, 0), i + 3)
        dT = max(dT, float(np.abs(np.diff(log.T[w])).max()) / hover)
        dtau = max(dtau, float((np.abs(np.diff(log.tau[w], axis=0)) / limit).max()))
    print(f"{args.scenario} {args.controller} seed {args.seed}: take-off height error from "
          f"1 s after the segment {100 * np.abs(h - h_d)[settled].max():.2f} cm, overshoot "
          f"{100 * (h[climb].max() - 1.0):.2f} cm; contact at {log.v[first - 1, 2]:.3f} m/s, "
          f"highest after {100 * h[first:].max():.2f} cm, idle "
          f"{tr[('land', 'idle')] - t[first]:.2f} s after contact; switch steps "
          f"{100 * dT:.1f} % hover thrust, {100 * dtau:.1f} % torque limit")


if __name__ == "__main__":
    main()
