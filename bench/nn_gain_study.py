"""NN adaptation gain on the experimental path: Table I (n = 1024) against lower gains.

For each variant of the controller params (JSON overrides), flies the experimental scenarios
over seeds and prints mean steady-state errors. Run:
``.venv/bin/python bench/nn_gain_study.py [--seeds 3]``.
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from quadnn_core.airframe import Airframe
from quadnn_core.controllers.registry import make_controller
from quadnn_core.metrics import metrics_of
from quadnn_core.sim import simulate
from quadnn_core.trajectories import make_trajectory
from quadnn_tools.params_files import deep_merge, load_scenario, resolve_run

#: Each sets n itself: the experimental scenarios ship n = 512, Table I has 1024.
VARIANTS = [
    '{"network": {"n": 1024}}',
    '{"network": {"n": 512}}',
    '{"network": {"n": 1024}, "adaptation": {"K_theta": 0.075}}',
    '{"network": {"n": 1024}, "adaptation": {"K_theta": 0.05}}',
]
SCENARIOS = ["clelia_wind", "clelia_mass", "fan_hover", "ground_effect"]
KEYS = {"clelia_wind": "ss_mean_err_m", "clelia_mass": "ss_mean_err_m",
        "fan_hover": "fan_on_ss_mean_err_m", "ground_effect": "ss_mean_err_m"}


def job(args: tuple[str, int, str]) -> tuple[str, int, str, float | None]:
    scen, seed, over = args
    sc = load_scenario(scen)
    run = resolve_run(sc)
    params = deep_merge(run.controller_params, json.loads(over))
    tr = dict(sc.trajectory)
    traj = make_trajectory(str(tr.pop("type")), tr)
    log = simulate(Airframe(run.airframe), make_controller("nn", params), traj, run.sim,
                   np.random.default_rng(seed))
    m: dict[str, Any] = metrics_of(log, sc.metrics)
    return scen, seed, over, m[KEYS[scen]]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    jobs = [(s, k, v) for v in VARIANTS for s in SCENARIOS for k in range(args.seeds)]
    with ProcessPoolExecutor(args.workers) as ex:
        res = list(ex.map(job, jobs))
    print("| variant | " + " | ".join(f"{s} ({KEYS[s][:-2]}, cm)" for s in SCENARIOS) + " |")
    print("|---|" + "---|" * len(SCENARIOS))
    for v in VARIANTS:
        cells = []
        for s in SCENARIOS:
            vals = [r[3] for r in res if r[0] == s and r[2] == v]
            ok = [x for x in vals if x is not None]
            div = len(vals) - len(ok)
            cell = f"{100 * np.mean(ok):.2f} ± {100 * np.std(ok):.2f}" if ok else "n/a"
            cells.append(cell + (f" ({div} diverged)" if div else ""))
        print(f"| `{v}` | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
