"""The README's clelia_wind table: NN and NN off over seeds 0-4 (60 s each, 2 processes).

Run: ``.venv/bin/python bench/seeds_table.py [--seeds 5] [--scenario clelia_wind]``.
Prints a markdown table of steady-state mean error (t >= 30 s) and the NN-output/disturbance
correlation per axis (1 s moving average, t >= 10 s).
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from quadnn_core.metrics import metrics_of
from quadnn_tools.cli import run_scenario


def one(job: tuple[str, str, int]) -> dict[str, Any]:
    scenario, controller, seed = job
    log, _ = run_scenario(scenario, controller, seed)
    return metrics_of(log)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--scenario", default="clelia_wind")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    jobs = [(args.scenario, c, s) for s in range(args.seeds) for c in ("nn", "nn_off")]
    with ProcessPoolExecutor(args.workers) as ex:
        res = dict(zip(jobs, ex.map(one, jobs), strict=True))
    print("| seed | NN ss mean err (cm) | NN off ss mean err (cm) | ratio | corr x | corr y |"
          " corr z | status |")
    print("|---|---|---|---|---|---|---|---|")
    for s in range(args.seeds):
        a, b = res[(args.scenario, "nn", s)], res[(args.scenario, "nn_off", s)]
        cx, cy, cz = a["d_hat_corr_xyz"]
        print(f"| {s} | {100 * a['ss_mean_err_m']:.2f} | {100 * b['ss_mean_err_m']:.2f} | "
              f"{b['ss_mean_err_m'] / a['ss_mean_err_m']:.2f} | {cx:.3f} | {cy:.3f} | {cz:.3f} | "
              f"{a['status']}/{b['status']} |")


if __name__ == "__main__":
    main()
