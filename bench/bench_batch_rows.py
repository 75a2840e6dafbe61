"""CPU time of one simulate_batch call against its number of rows (why ``quadnn tune --ask 50``).

Run: ``.venv/bin/python bench/bench_batch_rows.py [--duration 3] [ROWS ...]``. Flies
``clelia_mass_wind`` with the model-based filter and one NN gain set on seeds ``0..ROWS-1`` in
one call and prints the call's CPU time and the time per row (docs/design.md section 12).
"""

from __future__ import annotations

import argparse
import time

from quadnn_core.sim.batch import simulate_batch
from quadnn_tools.tune import make_problem


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("rows", type=int, nargs="*", default=[10, 50, 100, 200])
    ap.add_argument("--duration", type=float, default=3.0)
    args = ap.parse_args()
    spec = {"scenario": "clelia_mass_wind", "controller": "nn", "duration": args.duration,
            "seeds": 1, "params": [["adaptation.K_theta", 0.01, 2.0, True],
                                   ["gains.K_p", 2.0, 16.0, False],
                                   ["gains.K_v", 1.5, 12.0, False]],
            "set": [["sim.estimator.kind", "kalman"], ["adaptation.max_disturbance", 6.0]],
            "log_every": 1, "sampler_seed": 0, "ask": 1}
    problem = make_problem(spec)
    values = {"adaptation.K_theta": 0.3, "gains.K_p": 8.0, "gains.K_v": 6.0}
    for n in args.rows:
        runs = problem.runs(values, list(range(n)))
        c0 = time.process_time()
        simulate_batch(runs, log_every=1, contiguous=False)
        cpu = time.process_time() - c0
        print(f"{n:4d} rows: {cpu:.2f} s CPU, {1000 * cpu / n:.1f} ms per row", flush=True)


if __name__ == "__main__":
    main()
