"""Several vehicles on one sim: each vehicle's error against its single-vehicle flight.

Flies ``clelia_mass`` with ``python -m quadnn_ros.closed_loop --vehicles N`` (one sim, one
``/clock``, a controller and a recorder per vehicle under ``/uavK``; vehicle ``k`` draws its
noise from ``seed + k``), then each vehicle alone with its seed, and prints the steady-state
errors side by side with the wall times. Exit 1 if a vehicle is more than 10 % off its
single-vehicle error.

Run: ``.venv/bin/python bench/bench_vehicles.py --vehicles 2 --duration 60 [--mode realtime]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

from quadnn_ros.closed_loop import run_closed_loop, vehicle_names


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="clelia_mass")
    p.add_argument("--vehicles", type=int, default=2)
    p.add_argument("--duration", type=float, default=60.0)
    p.add_argument("--ss-start", type=float, default=None)
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    args = p.parse_args()
    kw = {"duration": args.duration, "ss_start": args.ss_start, "mode": args.mode}
    failed = False
    with tempfile.TemporaryDirectory() as tmp:
        fleet = run_closed_loop(args.scenario, Path(tmp) / "fleet", vehicles=args.vehicles,
                                **kw)
        cl = fleet["closed_loop"]
        print(f"{args.vehicles} vehicles ({args.mode}): {args.duration:g} s in "
              f"{cl['wall_time_s']:.1f} s wall (x{cl['real_time_factor']:.2f} real time)")
        for k, name in enumerate(vehicle_names(args.vehicles)):
            alone = run_closed_loop(args.scenario, Path(tmp) / name, seed=k, **kw)
            a, b = fleet["vehicles"][name]["ss_mean_err_m"], alone["ss_mean_err_m"]
            ok = abs(a - b) <= 0.10 * b
            failed |= not ok
            print(f"{name} (seed {k}): {100 * a:.3f} cm with the others, {100 * b:.3f} cm alone "
                  f"({100 * (a - b) / b:+.2f} %), alone in {alone['wall_time_s']:.1f} s wall"
                  f"{'' if ok else '  <-- FAIL'}")
    print(f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
