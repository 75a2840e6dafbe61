"""Batched simulator speed of this tree against another commit, side by side in one run.

    .venv/bin/python bench/bench_batch_vs.py --old 748dfc8 --scenario clelia_mass --batch 400

Each repetition flies the same batch (``bench/bench_batch.py``'s ``setup``: B runs differing in
their seed, ``--duration`` s each) once in a checkout of ``--old`` (a temporary git worktree)
and once in this tree, alternating, each in a fresh interpreter with that tree first on
``sys.path``; the process CPU time and the wall time of ``simulate_batch`` (setup excluded) are
printed per run, then the medians and the ratios old / new (> 1: this tree is faster). Both
trees use this venv's packages; on a loaded machine the CPU-time ratio is the steadier.

``--instructions`` counts instead, under valgrind's callgrind (independent of the load): each
tree flies the batch for ``--short`` and ``--duration`` s once, and the difference of the two
counts is the flight's own instructions (imports and setup cancel); printed with old / new.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

from tree_compare import ROOT, callgrind_count, old_worktree, run_snippet

SNIPPET = r"""
import json, sys, time
sys.path.insert(0, sys.argv[1] + "/bench")
import quadnn_core
assert quadnn_core.__file__.startswith(sys.argv[1]), quadnn_core.__file__
from bench_batch import setup
from quadnn_core.sim.batch import simulate_batch
est = sys.argv[6] if len(sys.argv) > 6 else None
runs = setup(sys.argv[2], sys.argv[3], int(sys.argv[4]), float(sys.argv[5]), False,
             *([est] if est else []))
t0, c0 = time.perf_counter(), time.process_time()
logs = simulate_batch(runs, contiguous=False)
wall, cpu = time.perf_counter() - t0, time.process_time() - c0
engine = sum(1 for lg in logs if "batch_rerun" not in lg.meta)
print(json.dumps({"wall_s": wall, "cpu_s": cpu, "batched": engine,
                  "rows": sum(len(lg.t) for lg in logs)}))
"""


def _argv(args: argparse.Namespace, duration: float) -> list[str]:
    est = [args.estimator] if args.estimator else []
    return [args.scenario, args.controller, str(args.batch), str(duration), *est]


def run_once(tree: Path, args: argparse.Namespace) -> dict[str, float]:
    return run_snippet(tree, SNIPPET, _argv(args, args.duration), single_thread=True)


def instructions(tree: Path, args: argparse.Namespace, duration: float) -> int:
    """Instructions callgrind counts for one batch of ``duration`` s in ``tree``."""
    return callgrind_count(tree, SNIPPET, _argv(args, duration))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--old", required=True, help="git revision to compare against")
    ap.add_argument("--scenario", default="clelia_mass")
    ap.add_argument("--controller", default="nn")
    ap.add_argument("--batch", type=int, default=400)
    ap.add_argument("--estimator", default=None, choices=("differences", "kalman"),
                    help="sim.estimator.kind of every run (default: the scenario's; the old "
                         "tree's bench_batch.setup must take it)")
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--instructions", action="store_true",
                    help="count instructions under callgrind instead of timing")
    ap.add_argument("--short", type=float, default=0.5,
                    help="with --instructions: the shorter flight, s")
    args = ap.parse_args()
    cpus: dict[str, list[float]] = {"old": [], "new": []}
    walls: dict[str, list[float]] = {"old": [], "new": []}
    with old_worktree(args.old) as old_tree:
        if args.instructions:
            n = {}
            for name, tree in (("old", old_tree), ("new", ROOT)):
                n[name] = instructions(tree, args, args.duration) - instructions(
                    tree, args, args.short)
                print(f"{name}: {n[name] / 1e6:.1f} M instructions for "
                      f"{args.duration - args.short:g} s of B={args.batch}", flush=True)
            print(f"{args.scenario} {args.controller} B={args.batch}: speed new/old "
                  f"(instructions old/new) = {n['old'] / n['new']:.3f}")
            return 0
        for k in range(args.repeats):
            for name, tree in (("old", old_tree), ("new", ROOT)):
                r = run_once(tree, args)
                cpus[name].append(r["cpu_s"])
                walls[name].append(r["wall_s"])
                print(f"run {k} {name}: {r['cpu_s']:.2f} s CPU, {r['wall_s']:.2f} s wall, "
                      f"{r['batched']:g} of {args.batch} runs batched, {r['rows']:g} rows",
                      flush=True)
    for what, times in (("CPU", cpus), ("wall", walls)):
        old, new = statistics.median(times["old"]), statistics.median(times["new"])
        print(f"{args.scenario} {args.controller} B={args.batch} {args.duration:g} s, {what}: "
              f"median old {old:.2f} s, new {new:.2f} s, speed new/old = {old / new:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
