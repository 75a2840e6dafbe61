"""A +20 % mass step at 30 s on clelia_mass (README, "The disturbance bound").

Run: ``.venv/bin/python bench/mass_step.py [--overlay FILE ...] [--seeds 10-14]``. For each seed
prints the 1 s mean error windows after the step and the recovery time: from the step until
the error stays below 3 cm to the end of the run (a 1 s mean: single samples of mocap noise do
not end it). Without an overlay the paper's bound (theta_B = 0.25) flies.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from quadnn_tools.cli import run_scenario
from quadnn_tools.tune import parse_seeds

STEP_S = 30.0
LIMIT_M = 0.03


def one(job: tuple[int, tuple[Path, ...], str]) -> dict[str, Any]:
    seed, overlays, controller = job
    log, _ = run_scenario("clelia_mass", controller, seed, faults=[f"mass:{STEP_S}:1.2"],
                          overlays=overlays)
    t, err = log.t, log.error_norm
    windows = [float(err[(t >= a) & (t < a + 1.0)].mean()) for a in np.arange(STEP_S, t[-1], 1.0)
               if ((t >= a) & (t < a + 1.0)).any()]
    above = [i for i, w in enumerate(windows) if w >= LIMIT_M]
    recovery = None if above and above[-1] == len(windows) - 1 else (
        0.0 if not above else float(above[-1] + 1))
    return {"seed": seed, "windows_m": windows, "recovery_s": recovery,
            "max_after_m": float(err[t >= STEP_S].max()), "status": log.status.value}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--overlay", type=Path, action="append", default=[])
    ap.add_argument("--seeds", default="10-14")
    ap.add_argument("--controller", default="nn")
    args = ap.parse_args()
    jobs = [(s, tuple(args.overlay), args.controller) for s in parse_seeds(args.seeds)]
    with ProcessPoolExecutor(2) as ex:
        res = list(ex.map(one, jobs))
    print("| seed | 30-31 s | 31-32 | 32-33 | 33-34 | 34-35 | 35-36 | mean 35-60 s | max after "
          "30 s | back under 3 cm after |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in res:
        w = r["windows_m"]
        rec = "never" if r["recovery_s"] is None else f"{r['recovery_s']:.0f} s"
        print(f"| {r['seed']} | " + " | ".join(f"{100 * x:.2f}" for x in w[:6])
              + f" | {100 * float(np.mean(w[5:])):.2f} | {100 * r['max_after_m']:.2f} | {rec} |")


if __name__ == "__main__":
    main()
