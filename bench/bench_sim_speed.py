"""Sequential simulator speed of this tree against another commit, side by side in one run.

    .venv/bin/python bench/bench_sim_speed.py --old 30a5f49 --scenario clelia_wind --repeats 3
    .venv/bin/python bench/bench_sim_speed.py --old main --scenario clelia_mass_wind \
        --estimator kalman

Each repetition runs the same ``quadnn sim`` flight (scenario, controller, seed, duration) once
in a checkout of ``--old`` (a temporary git worktree) and once in this tree, alternating, each in
a fresh interpreter with that tree first on ``sys.path``; the wall time of the flight itself
(imports excluded) and its process CPU time are printed per run, then the medians and the
ratios new / old. On a loaded machine the CPU-time ratio is the steadier of the two. Both trees use
this venv's packages. The machine may be loaded: the alternation shares the load between them.

``--instructions`` counts instead, under valgrind's callgrind (about 70x slower, independent of
the load): each tree flies ``--short`` and ``--duration`` s once, and the difference of the two
counts is the flight's own instructions (imports cancel); printed with the ratio new / old.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

from tree_compare import ROOT, callgrind_count, old_worktree, run_snippet

SNIPPET = r"""
import json, sys, time
try:
    from quadnn_tools.cli import run_scenario
except ImportError:
    from quadnn_ros.cli import run_scenario
import quadnn_core
assert quadnn_core.__file__.startswith(sys.argv[1]), quadnn_core.__file__
t0, c0 = time.perf_counter(), time.process_time()
over = {"sim_overrides": {"estimator": {"kind": sys.argv[6]}}} if len(sys.argv) > 6 else {}
log, run = run_scenario(sys.argv[2], sys.argv[3], int(sys.argv[4]), duration=float(sys.argv[5]),
                        **over)
wall, cpu = time.perf_counter() - t0, time.process_time() - c0
w = log.t >= 30.0
import numpy as np
err = float(np.linalg.norm(log.p[w] - log.p_d[w], axis=1).mean()) if w.any() else float("nan")
print(json.dumps({"wall_s": wall, "cpu_s": cpu, "rows": len(log.t), "ss_mean_err_m": err}))
"""


def _argv(args: argparse.Namespace, duration: float) -> list[str]:
    est = [args.estimator] if args.estimator else []
    return [args.scenario, args.controller, str(args.seed), str(duration), *est]


def run_once(tree: Path, args: argparse.Namespace) -> dict[str, float]:
    return run_snippet(tree, SNIPPET, _argv(args, args.duration))


def instructions(tree: Path, args: argparse.Namespace, duration: float) -> int:
    """Instructions callgrind counts for one flight of ``duration`` s in ``tree``."""
    return callgrind_count(tree, SNIPPET, _argv(args, duration))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--old", required=True, help="git revision to compare against")
    ap.add_argument("--scenario", default="clelia_wind")
    ap.add_argument("--controller", default="nn")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--estimator", default=None, choices=("differences", "kalman"),
                    help="sim.estimator.kind over the scenario's (default: the scenario's)")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--instructions", action="store_true",
                    help="count instructions under callgrind instead of timing")
    ap.add_argument("--short", type=float, default=0.5,
                    help="with --instructions: the shorter flight, s")
    args = ap.parse_args()
    with old_worktree(args.old) as old_tree:
        if args.instructions:
            n = {}
            for name, tree in (("old", old_tree), ("new", ROOT)):
                n[name] = instructions(tree, args, args.duration) - instructions(
                    tree, args, args.short)
                print(f"{name}: {n[name] / 1e6:.1f} M instructions for "
                      f"{args.duration - args.short:g} s of flight", flush=True)
            print(f"{args.scenario} {args.controller}: instructions new/old = "
                  f"{n['new'] / n['old']:.3f}")
            return 0
        walls: dict[str, list[float]] = {"old": [], "new": []}
        cpus: dict[str, list[float]] = {"old": [], "new": []}
        for k in range(args.repeats):
            for name, tree in (("old", old_tree), ("new", ROOT)):
                r = run_once(tree, args)
                walls[name].append(r["wall_s"])
                cpus[name].append(r["cpu_s"])
                print(f"run {k} {name}: {r['wall_s']:.2f} s wall, {r['cpu_s']:.2f} s CPU, "
                      f"{r['rows']} rows, "
                      f"steady-state error {100 * r['ss_mean_err_m']:.2f} cm", flush=True)
    for what, times in (("wall", walls), ("CPU", cpus)):
        old, new = statistics.median(times["old"]), statistics.median(times["new"])
        print(f"{args.scenario} {args.controller} {args.duration:g} s, {what}: median old "
              f"{old:.2f} s, new {new:.2f} s, new/old = {new / old:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
