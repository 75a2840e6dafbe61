"""Take-off and landing through the ground-effect zone with the network on and off (README,
"Ground effect at take-off and landing").

    .venv/bin/python bench/ground_effect_missions.py --seeds 0 1 2

The ``ground_effect`` scenario's vehicle and path (100 Hz mocap, 45 Hz commands, flight board;
the controller's model is the true vehicle) flies two missions from the floor with ``nn`` and
``nn_off`` (the same law with its weights frozen at zero), same seeds, over both floors: the
paper's ground effect (``bounded``, independent of thrust, Sec. V-G) and the missions'
``thrust_scaled`` one, and without ground effect (``none``: what is the law's own).
``up-down``: take off to 1 m, hover 2 s, land; ``low hover``: take off to 10 cm, hover 4 s,
land. Printed (markdown, mean ± std over the seeds): the height bias (mean
of height minus reference height) while the reference is in the ground-effect zone (5-45 cm)
during take-off and during the landing, the low hover's bias over its last 2 s, the vertical
speed at touchdown and the time from the land request to disarmed; then (``up-down``) the
bias per band of reference height, take-off and landing apart, as the ground effect grows
towards the floor.
"""

from __future__ import annotations

import argparse
import dataclasses
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

ZONE = (0.05, 0.45)  # m: reference heights counted as "in the ground-effect zone" (z0 = 0.5 m)
BANDS = ((0.0, 0.02), (0.02, 0.05), (0.05, 0.10), (0.10, 0.20), (0.20, 0.45))  # m, reference
MISSIONS: dict[str, list[dict[str, Any]]] = {
    "up-down": [{"do": "wait", "seconds": 0.5}, {"do": "arm"}, {"do": "wait", "seconds": 0.5},
                {"do": "takeoff", "height": 1.0}, {"do": "wait", "seconds": 2.0},
                {"do": "land"}],
    "low hover": [{"do": "wait", "seconds": 0.5}, {"do": "arm"},
                  {"do": "wait", "seconds": 0.5}, {"do": "takeoff", "height": 0.1},
                  {"do": "wait", "seconds": 4.0}, {"do": "land"}],
}


def fly(mission: str, controller: str, form: str, seed: int) -> dict[str, float]:
    from quadnn_core.airframe import Airframe
    from quadnn_core.control.mission import parse_mission
    from quadnn_core.controllers.registry import make_controller
    from quadnn_core.sim import simulate
    from quadnn_core.trajectories import make_trajectory
    from quadnn_tools.params_files import load_scenario, resolve_run

    sc = load_scenario("ground_effect")
    run = resolve_run(sc, sim_overrides={"duration": 40.0, "initial_position": [0.0, 0.0, 0.0]})
    ground = (dataclasses.replace(run.airframe.ground, enabled=False) if form == "none" else
              dataclasses.replace(run.airframe.ground, form=form))
    air = dataclasses.replace(run.airframe, ground=ground)
    spec = dict(sc.trajectory)
    traj = make_trajectory(str(spec.pop("type")), spec)
    ctrl = make_controller(controller, run.controller_params, source=run.controller_source)
    log = simulate(Airframe(air), ctrl, traj, run.sim, np.random.default_rng(seed),
                   mission=parse_mission(MISSIONS[mission]))
    tr: dict[tuple[str, str], float] = {}
    for t_i, old, new, _ in log.meta["phase_transitions"]:  # type: ignore[attr-defined]
        tr.setdefault((old, new), t_i)
    t, h, h_d = log.t, -log.p[:, 2], -log.p_d[:, 2]
    zone = (h_d > ZONE[0]) & (h_d < ZONE[1])
    up = zone & (t >= tr[("armed", "takeoff")]) & (t < tr[("takeoff", "hover")])
    land_t = tr[("hover", "land")]
    down = zone & (t >= land_t) & (t < tr.get(("land", "idle"), np.inf))
    out = {f"{leg} {lo:.2f}-{hi:.2f}": _mean((h - h_d)[m & (h_d > lo) & (h_d <= hi)])
           for leg, m in (("up", (t >= tr[("armed", "takeoff")]) & (t < tr[("takeoff", "hover")])),
                          ("down", (t >= land_t) & (t < tr.get(("land", "idle"), np.inf))))
           for lo, hi in BANDS}
    out |= {"takeoff_bias": float(np.mean(h[up] - h_d[up])),
           "land_bias": float(np.mean(h[down] - h_d[down])) if down.any() else np.nan,
           "touchdown_v": (float(log.meta["floor_contacts"][0][1])  # type: ignore[index]
                           if log.meta["floor_contacts"] else np.nan),
           "land_time": tr.get(("land", "idle"), np.nan) - land_t}
    if mission == "low hover":
        held = (t >= land_t - 2.0) & (t < land_t)
        out["hover_bias"] = float(np.mean(h[held] - h_d[held]))
    return out


def _mean(x: np.ndarray) -> float:
    return float(np.mean(x)) if x.size else np.nan


def _cell(vals: list[float], scale: float = 100.0, fmt: str = "+.2f") -> str:
    a = np.array(vals) * scale
    if np.isnan(a).any():
        return "n/a"
    return f"{a.mean():{fmt}} ± {a.std():.2f}" if len(a) > 1 else f"{a.mean():{fmt}}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    rows = [(f, c) for f in ("bounded", "thrust_scaled", "none") for c in ("nn", "nn_off")]
    jobs = [(m, c, f, s) for f, c in rows for m in MISSIONS for s in args.seeds]
    with ProcessPoolExecutor(args.workers) as ex:
        res = dict(zip(jobs, ex.map(fly, *zip(*jobs, strict=True)), strict=True))
    print("| floor | controller | take-off bias (cm) | landing bias (cm) | low hover bias (cm) "
          "| touchdown (m/s) | land to disarmed (s) |")
    print("|---|---|---|---|---|---|---|")
    for f, c in rows:
        ud = [res[("up-down", c, f, s)] for s in args.seeds]
        lo = [res[("low hover", c, f, s)] for s in args.seeds]
        print(f"| `{f}` | {c} | {_cell([r['takeoff_bias'] for r in ud])} | "
              f"{_cell([r['land_bias'] for r in ud])} | {_cell([r['hover_bias'] for r in lo])} | "
              f"{_cell([r['touchdown_v'] for r in ud], 1.0, '.3f')} | "
              f"{_cell([r['land_time'] for r in ud], 1.0, '.2f')} |")
    print("\nBias (cm) per band of reference height, up-down mission, take-off / landing:\n")
    print("| floor | controller | " + " | ".join(f"{100 * lo:.0f}-{100 * hi:.0f} cm"
                                                 for lo, hi in BANDS) + " |")
    print("|---|---|" + "---|" * len(BANDS))
    for f, c in rows:
        ud = [res[("up-down", c, f, s)] for s in args.seeds]
        cells = [f"{_cell([r[f'up {lo:.2f}-{hi:.2f}'] for r in ud])} / "
                 f"{_cell([r[f'down {lo:.2f}-{hi:.2f}'] for r in ud])}" for lo, hi in BANDS]
        print(f"| `{f}` | {c} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
