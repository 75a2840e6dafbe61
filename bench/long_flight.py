"""A long clelia_wind flight: steady-state error and weight norms per minute.

Run: ``.venv/bin/python bench/long_flight.py [--duration 600] [--seed 0]``. The README's
long-flight table comes from this script. Pass/fail (exit code 1 on a failure): the flight
completes, the mean error over the last 60 s is at most 1.25 x the one over 30-90 s (it does not
degrade), and the weights stay inside their projection bounds ``B + eps1`` all along. This was
``test/test_long_flight.py``; a 600 s flight takes 2.5-5 minutes on the 2-core machine, most of
``make test``'s budget, so it is run here.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from quadnn_core.metrics import window_mean_error
from quadnn_core.sim import ExitStatus
from quadnn_tools.cli import run_scenario

#: The late window's mean error may be at most this times the early one's.
DEGRADE_LIMIT = 1.25


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    t0 = time.perf_counter()
    log, run = run_scenario("clelia_wind", "nn", args.seed, duration=args.duration)
    wall = time.perf_counter() - t0
    early = window_mean_error(log.t, log.p, log.p_d, 30.0, 90.0)
    late = window_mean_error(log.t, log.p, log.p_d, args.duration - 60.0, args.duration + 1.0)
    print(f"status {log.status.value}; mean error 30-90 s {100 * early:.2f} cm; last 60 s "
          f"{100 * late:.2f} cm (ratio {late / early:.2f}); max column norm of theta_hat "
          f"{log.theta_norms.max():.4f}; max ||psi_hat|| {log.psi_norm.max():.4f}; "
          f"wall {wall:.0f} s")
    print("| minute | mean error (cm) | max ||theta_1|| | max ||theta_2|| | max ||theta_3|| |")
    print("|---|---|---|---|---|")
    for k in range(int(args.duration // 60)):
        w = (log.t >= 60 * k) & (log.t < 60 * (k + 1))
        n = np.round(log.theta_norms[w].max(axis=0), 3)
        e = window_mean_error(log.t, log.p, log.p_d, 60 * k, 60 * (k + 1))
        print(f"| {k} | {100 * e:.2f} | {n[0]} | {n[1]} | {n[2]} |")
    ac = run.controller_params["adaptation"]
    checks = {
        "completed": log.status is ExitStatus.COMPLETED,
        f"last 60 s <= {DEGRADE_LIMIT} x 30-90 s": late <= DEGRADE_LIMIT * early,
        "theta columns <= theta_B + theta_eps1":
            log.theta_norms.max() <= ac["theta_B"] + ac["theta_eps1"],
        "||psi_hat|| <= psi_B + psi_eps1": log.psi_norm.max() <= ac["psi_B"] + ac["psi_eps1"],
    }
    for name, ok in checks.items():
        print(f"{'PASS' if ok else 'FAIL'}: {name}")
    return 0 if all(checks.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
