"""Throughput of the batched simulator vs the sequential ``simulate()`` (issue 6).

Flies ``--scenario`` (default ``clelia_mass``: the experimental path, 45 Hz commands with a
zero-order hold, 100 Hz mocap and finite differences, the 1 kHz flight-board rate loop, RK4 at
1 kHz, 20 % mass error, n = 512) once through ``simulate()`` and as batches of B runs
(``--batches``, default 1, 10, 100; runs differ in their seed, with ``--grid`` also in the Fig. 3
gains h_p, h_v in 0.5..5) through ``simulate_batch()``, every run ``--duration`` s. Throughput
is simulated seconds per wall second (for a batch, the sum over runs of the time actually
flown: a diverged run counts only up to its end), also per CPU second of this process, which
other load on the shared machine disturbs less. The configurations are measured in turn,
``--repeats`` times, in one process; medians are printed with the ratio to the sequential run,
and ``/proc/loadavg`` before and after. Config resolution is outside the timing; building the
batch (moments, log allocation, random draws taken ahead) and splitting the logs are inside.

Run: ``.venv/bin/python bench/bench_batch.py [--scenario clelia_mass] [--batches 1,10,100]
[--duration 20] [--repeats 5] [--estimator kalman]``; ``--scenario clelia_wind --batches 400
--duration 10`` is the ideal path of Fig. 3. A full log costs ~370 B per run and row (rows at
the controller rate).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import time
from pathlib import Path

import numpy as np

from quadnn_core.controllers.registry import controller_config
from quadnn_core.sim.batch import BatchRun, check_run, simulate_batch
from quadnn_core.trajectories import make_trajectory
from quadnn_tools.params_files import deep_merge, load_scenario, resolve_run


def loadavg() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "n/a"


def setup(scenario: str, controller: str, batch: int, duration: float, grid: bool,
          estimator: str | None = None) -> list[BatchRun]:
    """B runs of ``scenario`` differing in their seed (``estimator``: ``sim.estimator.kind``
    over the scenario's, None: the scenario's)."""
    sc = load_scenario(scenario)
    over: dict[str, object] = {"duration": duration}
    if estimator is not None:
        over["estimator"] = {"kind": estimator}
    run = resolve_run(sc, sim_overrides=over)
    spec = dict(sc.trajectory)
    traj = make_trajectory(str(spec.pop("type")), spec)
    gains = np.linspace(0.5, 5.0, 10)
    runs = []
    for b in range(batch):
        params = run.controller_params
        if grid:
            cell = b % 100
            params = deep_merge(params, {"network": {"h_p": float(gains[cell // 10]),
                                                     "h_v": float(gains[cell % 10])}})
        cfg = controller_config(controller, params, source=run.controller_source)
        runs.append(BatchRun(run.airframe, cfg, traj, run.sim, b, kind=controller))
    return runs


def sequential(run: BatchRun) -> tuple[float, float]:
    """(simulated s per wall s, per CPU s) of one ``simulate()`` run."""
    from quadnn_core.airframe import Airframe
    from quadnn_core.sim import simulate

    ctrl = run.make_controller()
    t0, c0 = time.perf_counter(), time.process_time()
    log = simulate(Airframe(run.airframe), ctrl, run.trajectory, run.sim,
                   np.random.default_rng(0))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    flown = len(log.t) * _period(run)
    return flown / wall, flown / cpu


def _period(run: BatchRun) -> float:
    """The controller period: one log row."""
    rate = run.sim.control_rate or run.airframe.integrator_rate
    return 1.0 / rate


def batched(runs: list[BatchRun], log_every: int, contiguous: bool
            ) -> tuple[float, float, int]:
    """(simulated s per wall s, per CPU s, runs not completed) of one batch."""
    t0, c0 = time.perf_counter(), time.process_time()
    logs = simulate_batch(runs, log_every=log_every, contiguous=contiguous)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    flown = sum(len(lg.t) * log_every * _period(runs[0]) for lg in logs)
    return flown / wall, flown / cpu, sum(lg.status.value != "completed" for lg in logs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="clelia_mass")
    ap.add_argument("--controller", default="nn", choices=("nn", "nn_off", "ia"))
    ap.add_argument("--batches", default="1,10,100", help="comma-separated batch sizes B")
    ap.add_argument("--duration", type=float, default=20.0, help="s per run (both simulators)")
    ap.add_argument("--log-every", type=int, default=1, help="simulate_batch(log_every=...)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--grid", action="store_true", help="Fig. 3 gain grid besides the seeds")
    ap.add_argument("--estimator", default=None, choices=("differences", "kalman"),
                    help="sim.estimator.kind of every run (default: the scenario's)")
    ap.add_argument("--contiguous", action="store_true",
                    help="simulate_batch(contiguous=True): copy each log into its own arrays "
                         "(default: views, as the sweep takes them)")
    ap.add_argument("--json", default=None, help="write the results here")
    args = ap.parse_args()

    sizes = [int(b) for b in args.batches.split(",")]
    runs = {B: setup(args.scenario, args.controller, B, args.duration, args.grid,
                     args.estimator) for B in sizes}
    check_run(runs[sizes[0]][0])
    seq_run = dataclasses.replace(runs[sizes[0]][0], rng=0)
    load0 = loadavg()
    print(f"{args.scenario} / {args.controller} / estimator "
          f"{seq_run.sim.estimator.kind}, {args.duration:g} s per run; "
          f"load average before: {load0}", flush=True)
    seq_w: list[float] = []
    seq_c: list[float] = []
    bat: dict[int, tuple[list[float], list[float]]] = {B: ([], []) for B in sizes}
    n_div = dict.fromkeys(sizes, 0)
    for rep in range(args.repeats):
        w, c = sequential(seq_run)
        seq_w.append(w)
        seq_c.append(c)
        line = [f"repeat {rep}: sequential {w:7.1f}"]
        for B in sizes:
            w, c, n_div[B] = batched(runs[B], args.log_every, args.contiguous)
            bat[B][0].append(w)
            bat[B][1].append(c)
            line.append(f"B={B} {w:7.1f}")
        print("   ".join(line) + "  sim-s/wall-s", flush=True)
    load1 = loadavg()
    s, sc = statistics.median(seq_w), statistics.median(seq_c)
    out: dict[str, object] = {
        "scenario": args.scenario, "controller": args.controller,
        "estimator": seq_run.sim.estimator.kind,
        "duration_s": args.duration, "repeats": args.repeats, "log_every": args.log_every,
        "grid": args.grid, "contiguous": args.contiguous,
        "loadavg_before": load0, "loadavg_after": load1,
        "sequential_sim_s_per_wall_s": s, "sequential_sim_s_per_cpu_s": sc, "batch": {},
    }
    print(f"sequential simulate()  : {s:8.1f} simulated s per wall s "
          f"({sc:.1f} per CPU s; one run)")
    for B in sizes:
        b, bc = statistics.median(bat[B][0]), statistics.median(bat[B][1])
        out["batch"][str(B)] = {  # type: ignore[index]
            "sim_s_per_wall_s": b, "sim_s_per_cpu_s": bc, "ratio": b / s,
            "ratio_cpu": bc / sc, "runs_not_completed": n_div[B]}
        print(f"simulate_batch B={B:<5d}: {b:8.1f} simulated s per wall s "
              f"({bc:.1f} per CPU s): {b / s:5.1f} x sequential ({bc / sc:.1f} x per CPU s"
              f"{f'; {n_div[B]} not completed' if n_div[B] else ''})")
    print(f"medians of {args.repeats}; load average before {load0}, after {load1} "
          "(1, 5, 15 min; 2 cores)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
