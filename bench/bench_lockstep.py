"""The lockstep ROS closed loop (``make run``) of this tree against another commit, side by side.

    .venv/bin/python bench/bench_lockstep.py --old af0913a --repeats 3
    .venv/bin/python bench/bench_lockstep.py --old main --mission params/missions/clelia.yaml \
        --duration 70 --repeats 3

Each repetition flies the closed loop (``quadnn_ros.closed_loop``: sim, controller and recorder
(and with ``--mission`` the mission runner) as separate processes over DDS, lockstep,
``--scenario`` for ``--duration`` s) once in a checkout of ``--old`` (a temporary git worktree)
and once in this tree, alternating, each in a fresh interpreter with that tree first on
``sys.path`` (both on this venv's packages). Per run it prints the real-time factor the loop
prints (sim duration / wall time from starting the nodes to the sim's exit, start-up
included), the sim loop's own factor, the CPU time of the node processes per sim second
(steadier than wall time on a loaded machine; each node's too) and the steady-state error
(t >= min(30 s, duration / 2)); then the medians, the ratios and the load average before and
after. ``--profile DIR`` runs this tree's nodes once under cProfile on CPU time
(``QUADNN_PROFILE=DIR``) and prints each process's top functions.
"""

from __future__ import annotations

import argparse
import json
import os
import pstats
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from tree_compare import ROOT, old_worktree, tree_env

NODES = ("sim", "controller", "recorder", "mission")

SNIPPET = r"""
import json, os, resource, sys, threading
from pathlib import Path
import quadnn_core
assert quadnn_core.__file__.startswith(sys.argv[1]), quadnn_core.__file__
from quadnn_ros.closed_loop import run_closed_loop

NODES = ("sim", "controller", "recorder", "mission")
cpu = {}  # node -> CPU s, the last value read from /proc of each child of this process
done = threading.Event()
tick = os.sysconf("SC_CLK_TCK")

def node_name(args):
    for a in args:
        base = a.rsplit("/", 1)[-1].rsplit(".", 1)[-1]
        if base in NODES:
            return base
    return None

def poll():
    me = str(os.getpid())
    while not done.wait(0.05):
        for pid in os.listdir("/proc"):
            try:
                stat = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
                if stat[1] != me:
                    continue
                name = node_name(open(f"/proc/{pid}/cmdline").read().split("\0"))
            except (OSError, IndexError):
                continue
            if name:
                cpu[name] = (int(stat[11]) + int(stat[12])) / tick

threading.Thread(target=poll, daemon=True).start()
d = float(sys.argv[4])
extra = {"mission": Path(sys.argv[5])} if sys.argv[5] else {}
m = run_closed_loop(sys.argv[2], sys.argv[3], duration=d, seed=0, ss_start=min(30.0, d / 2),
                    **extra)
done.set()
ru = resource.getrusage(resource.RUSAGE_CHILDREN)  # the node processes (reaped by the runner)
cl = m["closed_loop"]
print(json.dumps({"rtf": cl["real_time_factor"], "wall_s": cl["wall_time_s"],
                  "sim_loop_rtf": cl["sim_loop_real_time_factor"],
                  "node_cpu_s": ru.ru_utime + ru.ru_stime, "cpu": cpu, "status": m["status"],
                  "unanswered": cl["sim"].get("unanswered_startup_ticks"),
                  "ss_mean_err_m": m.get("ss_mean_err_m"),
                  "mission_done": m.get("mission", {}).get("done")}))
"""


def run_once(tree: Path, out: Path, args: argparse.Namespace,
             extra_env: dict[str, str] | None = None) -> dict[str, Any] | None:
    """One flight in ``tree``: its numbers, or None (printed) if the loop failed."""
    env = {**tree_env(tree, single_thread=False), **(extra_env or {})}
    mission = str(args.mission.resolve()) if args.mission is not None else ""
    proc = subprocess.run([sys.executable, "-c", SNIPPET, str(tree), args.scenario, str(out),
                           str(args.duration), mission], cwd=tree, env=env,
                          capture_output=True, text=True)
    if proc.returncode != 0:
        tail = proc.stderr.strip().splitlines()[-1:] or [""]
        print(f"run in {tree} failed ({proc.returncode}): {tail[0][-400:]}", flush=True)
        return None
    result: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    return result


def print_profiles(folder: Path, top: int) -> None:
    for f in sorted(folder.glob("*.prof")):
        print(f"== {f.name}: top {top} by own time")
        pstats.Stats(str(f)).sort_stats("tottime").print_stats(top)


def describe(k: int, name: str, r: dict[str, Any], duration: float) -> str:
    err = r["ss_mean_err_m"]
    return (f"run {k} {name}: x{r['rtf']:.2f} real time ({r['wall_s']:.1f} s wall; sim loop "
            f"alone x{r['sim_loop_rtf']:.2f}), node CPU {r['node_cpu_s'] / duration:.3f} s per "
            "sim s (" + ", ".join(f"{n} {v:.1f} s" for n, v in sorted(r["cpu"].items()))
            + f"), {r['status']} ({r['unanswered']} start-up ticks unanswered"
            + ("" if r["mission_done"] is None else f", mission done {r['mission_done']}")
            + "), steady-state error "
            + ("n/a" if err is None else f"{100 * err:.3f} cm"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--old", default="af0913a", help="git revision to compare against")
    ap.add_argument("--scenario", default="clelia_mass")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--mission", type=Path, default=None, metavar="FILE",
                    help="fly this mission file in both trees (as make run does)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--profile", type=Path, default=None, metavar="DIR",
                    help="only profile this tree's nodes once (cProfile files into DIR)")
    ap.add_argument("--top", type=int, default=25, help="with --profile: functions per node")
    args = ap.parse_args()
    if args.profile is not None:
        args.profile.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory() as tmp:
            r = run_once(ROOT, Path(tmp) / "run", args,
                         {"QUADNN_PROFILE": str(args.profile.resolve())})
        print(json.dumps(r))
        print_profiles(args.profile, args.top)
        return 0
    runs: dict[str, list[dict[str, Any]]] = {"old": [], "new": []}
    failed = {"old": 0, "new": 0}
    load0 = os.getloadavg()
    with old_worktree(args.old) as old_tree, tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeats):
            for name, tree in (("old", old_tree), ("new", ROOT)):
                r = run_once(tree, Path(tmp) / f"{name}{k}", args)
                if r is None:
                    failed[name] += 1
                    continue
                runs[name].append(r)
                print(describe(k, name, r, args.duration), flush=True)
    load1 = os.getloadavg()
    if not runs["old"] or not runs["new"]:
        print(f"no completed run of each tree (failed: {failed})")
        return 1

    def med(name: str, key: str) -> float:
        return statistics.median(float(r[key]) for r in runs[name])

    def med_node(name: str, node: str) -> float:
        return statistics.median(r["cpu"].get(node, 0.0) for r in runs[name]) / args.duration

    d = args.duration
    what = f"{args.scenario} {d:g} s" + (f" mission {args.mission}" if args.mission else "")
    print(f"{what} lockstep, medians of {len(runs['old'])} old ({args.old}) and "
          f"{len(runs['new'])} new runs (failed: old {failed['old']}, new {failed['new']}); "
          f"load average {load0[0]:.1f} before, {load1[0]:.1f} after (1 min)")
    print(f"  real-time factor: old x{med('old', 'rtf'):.2f}, new x{med('new', 'rtf'):.2f}, "
          f"new/old = {med('new', 'rtf') / med('old', 'rtf'):.2f}; sim loop alone old "
          f"x{med('old', 'sim_loop_rtf'):.2f}, new x{med('new', 'sim_loop_rtf'):.2f}")
    print(f"  node CPU per sim s: old {med('old', 'node_cpu_s') / d:.3f} s, new "
          f"{med('new', 'node_cpu_s') / d:.3f} s, old/new = "
          f"{med('old', 'node_cpu_s') / med('new', 'node_cpu_s'):.2f}; "
          + ", ".join(f"{n} {med_node('old', n):.3f} -> {med_node('new', n):.3f}"
                      for n in NODES if any(n in r["cpu"] for r in runs["new"])))
    return 0


if __name__ == "__main__":
    sys.exit(main())
