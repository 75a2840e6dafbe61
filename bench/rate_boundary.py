"""The 45 Hz problem (docs/design.md section 3): where the fast damping loop must run.

Flies ``clelia_mass`` (20 % mass error, 100 Hz mocap + finite differences) for each candidate
and prints the steady-state mean error (t >= 20 s of a 40 s run) or DIVERGED. Run:
``.venv/bin/python bench/rate_boundary.py [--duration 40] [--workers 2]``.
"""

from __future__ import annotations

import argparse
import itertools
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from quadnn_core.airframe import Airframe, AirframeParams
from quadnn_core.config import from_mapping, to_mapping
from quadnn_core.controllers.registry import make_controller
from quadnn_core.metrics import tracking_metrics
from quadnn_core.sim import ExitStatus, simulate
from quadnn_core.trajectories import make_trajectory
from quadnn_tools.params_files import deep_merge, load_scenario, resolve_run


def fly(case: dict[str, Any]) -> dict[str, Any]:
    sc = load_scenario("clelia_mass")
    run = resolve_run(sc, sim_overrides={"duration": case["duration"],
                                         "control_rate": case["rate"]})
    air = deep_merge(to_mapping(run.airframe), {"board.enabled": case["where"] == "onboard",
                                           "rotors.time_constant": case["lag"]})
    ctrl = deep_merge(run.controller_params, {
        "gains.damping": case["where"],
        "gains.K_d": [k * case["kd"] for k in run.controller_params["gains"]["K_d"]],
        "model.delta": case["delta"],
    })
    cfg = make_controller("nn", ctrl, lenient=True)
    # the board copies the law's damping term for this K_d and delta
    board = cfg.config.gains.board_damping(cfg.config.model)  # type: ignore[attr-defined]
    af = from_mapping(AirframeParams, deep_merge(air, {"board.rate_damping": list(board)}),
                      lenient=True)
    tr = dict(sc.trajectory)
    traj = make_trajectory(str(tr.pop("type")), tr)
    log = simulate(Airframe(af), cfg, traj, run.sim, np.random.default_rng(case["seed"]))
    m = tracking_metrics(log.t, log.p, log.p_d, ss_start=case["duration"] / 2,
                         diverged=log.status is not ExitStatus.COMPLETED)
    w = log.t >= case["duration"] / 2
    sat = float(log.saturated[w].mean()) if w.any() else float("nan")
    return {**case, "ss": m["ss_mean_err_m"], "status": log.status.value, "sat": sat}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--set", default="candidates", choices=("candidates", "boundary"))
    args = ap.parse_args()
    base = {"duration": args.duration, "seed": 0, "lag": 0.0, "delta": -0.005, "kd": 1.0}
    if args.set == "candidates":
        cases = [
            {**base, "rate": 45.0, "where": "controller"},
            {**base, "rate": 45.0, "where": "onboard"},
            {**base, "rate": 100.0, "where": "controller"},
            {**base, "rate": 45.0, "where": "controller", "delta": -0.02},
            {**base, "rate": 45.0, "where": "controller", "kd": 0.25},
            {**base, "rate": 45.0, "where": "controller", "lag": 0.005},
            {**base, "rate": 45.0, "where": "onboard", "lag": 0.005},
        ]
    else:
        cases = [{**base, "rate": r, "where": "controller", "kd": k}
                 for r, k in itertools.product((45.0, 60.0, 90.0, 100.0, 200.0, 500.0),
                                               (0.25, 0.5, 1.0, 2.0))]
    with ProcessPoolExecutor(args.workers) as ex:
        for r in ex.map(fly, cases):
            ss = "DIVERGED" if r["ss"] is None else f"{100 * r['ss']:.2f} cm"
            print(f"rate {r['rate']:5.0f} Hz  damping {r['where']:10s}  K_d x{r['kd']:<4}  "
                  f"delta {r['delta']:+.3f}  motor lag {1000 * r['lag']:.0f} ms  ->  {ss}"
                  f"  (rotors clipped {100 * r['sat']:.0f} % of updates)",
                  flush=True)


if __name__ == "__main__":
    main()
