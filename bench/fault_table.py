"""The README's fault table (issue 7): clelia_mass at 45 Hz under injected faults.

Run: ``.venv/bin/python bench/fault_table.py [--seed 0] [--estimator kalman] [--overlay F]``
(``--overlay``: a params overlay such as ``params/profiles/tuned_45hz.yaml``). With
``--estimator kalman`` the model-based filter estimates (``stamp_jitter`` set to the case's
jitter fault: the mocap's own number, as a user would set it). For each fault prints the
steady-state mean error and max error (t >= 30 s), the max error after the fault starts (for
faults with a start time; frame drops run from t = 0, so their steady-state max is the number),
when the failsafe engaged and the estimator's rejection counts.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from quadnn_core.metrics import metrics_of
from quadnn_tools.cli import run_scenario

CASES: list[tuple[str, list[str], str]] = [
    ("none", [], "nn"),
    ("10 % random frame drops", ["drops:0.1"], "nn"),
    ("300 ms blackout at 35 s", ["blackout:35:0.3"], "nn"),
    ("2 s blackout at 35 s", ["blackout:35:2.0"], "nn"),
    ("5 frames 1 m off at 40 s", ["outliers:40:5:1.0"], "nn"),
    ("20 ms latency, 3 ms jitter", ["latency:0.02", "jitter:0.003"], "nn"),
    ("rotor 0 at 70 % for 2 s at 40 s", ["motor:40:2:0:0.7"], "nn"),
    ("mass +20 % at 30 s", ["mass:30:1.2"], "nn"),
    ("mass +20 % at 30 s (NN off)", ["mass:30:1.2"], "nn_off"),
]


def one(case: tuple[str, list[str], str, int, str, tuple[Path, ...]]) -> dict[str, Any]:
    name, faults, ctrl, seed, estimator, overlays = case
    est: dict[str, Any] = {"kind": estimator}
    if estimator == "kalman":
        est["stamp_jitter"] = float(sum(float(f.split(":")[1]) for f in faults
                                        if f.startswith("jitter:")))
    log, run = run_scenario("clelia_mass", ctrl, seed, faults=faults,
                            sim_overrides={"estimator": est}, overlays=overlays)
    m = metrics_of(log, run.scenario.metrics)
    m["case"] = name
    return m


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--estimator", choices=("differences", "kalman"), default="differences")
    ap.add_argument("--overlay", type=Path, action="append", default=[])
    args = ap.parse_args()
    jobs = [(n, f, c, args.seed, args.estimator, tuple(args.overlay)) for n, f, c in CASES]
    with ProcessPoolExecutor(2) as ex:
        res = list(ex.map(one, jobs))
    print("| fault | ss mean err (cm) | max err t >= 30 s (cm) | max err after fault (cm) | "
          "failsafe at (s) | failsafe transitions | rejected samples |")
    print("|---|---|---|---|---|---|---|")
    for m in res:
        ss = "diverged" if m["ss_mean_err_m"] is None else f"{100 * m['ss_mean_err_m']:.2f}"
        ss_max = "—" if m["max_err_m"] is None else f"{100 * m['max_err_m']:.2f}"
        mx = m["max_err_after_fault_m"]
        mx_s = "—" if mx is None else f"{100 * mx:.2f}"
        fs = "never" if m["failsafe_at_s"] is None else f"{m['failsafe_at_s']:.3f}"
        tr = "; ".join(f"{t:.3f} s {a}->{b}" for t, a, b, _ in m["failsafe_transitions"]) or "—"
        rej = ", ".join(f"{k} {v}" for k, v in m["rejections"].items() if v) or "0"
        print(f"| {m['case']} | {ss} | {ss_max} | {mx_s} | {fs} | {tr} | {rej} |")


if __name__ == "__main__":
    main()
