"""Benchmarks of the core: one NN controller step (n = 1024) and a 60 s clelia_wind run.

Run: ``make bench`` (or ``.venv/bin/python bench/bench_core.py``). Prints medians; the machine is
shared, so compare numbers from one run, not across runs.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
import timeit

import numpy as np

from quadnn_core.controllers.registry import make_controller
from quadnn_core.so3 import expm_so3
from quadnn_core.trajectories import Clelia
from quadnn_core.types import VehicleState
from quadnn_tools.cli import run_scenario


def bench_step(repeats: int = 15, number: int = 2000) -> dict[str, float]:
    """Median wall time of one ``NNAdaptiveController.step`` with adaptation on (us)."""
    ctrl = make_controller("nn", {})
    rng = np.random.default_rng(0)
    traj = Clelia()
    x = VehicleState(np.array([1.0, 0.1, -2.1]), rng.normal(size=3) * 0.3,
                     expm_so3(rng.normal(size=3) * 0.1), rng.normal(size=3) * 0.2)
    ref = traj.sample(1.0)
    for _ in range(2000):  # warm up and move the weights off zero
        ctrl.step(x, ref, 1e-3)
    times = timeit.repeat(lambda: ctrl.step(x, ref, 1e-3), number=number, repeat=repeats)
    per = [t / number * 1e6 for t in times]
    return {"step_median_us": statistics.median(per), "step_min_us": min(per)}


def bench_run(runs: int = 3, duration: float = 60.0) -> dict[str, float]:
    """Median wall time of a full ``clelia_wind`` run (controller at 1 kHz, RK4 at 1 kHz)."""
    walls = []
    for seed in range(runs):
        t0 = time.perf_counter()
        log, _ = run_scenario("clelia_wind", "nn", seed, duration=duration)
        walls.append(time.perf_counter() - t0)
        assert len(log.t) >= duration * 1000 - 1
    med = statistics.median(walls)
    return {"run_60s_median_wall_s": med, "run_60s_realtime_factor": duration / med,
            "runs": runs}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    out = {**bench_step(), **bench_run(args.runs)}
    for k, v in out.items():
        print(f"{k:28s} {v:10.3f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
