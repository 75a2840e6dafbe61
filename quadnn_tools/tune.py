"""``quadnn tune``: tune controller gains with optuna over the batched simulator.

Each round asks optuna for ``--ask`` trials at once, flies trials x training seeds as rows of
:func:`~quadnn_core.sim.batch.simulate_batch` calls spread over the workers (local processes
or a Dask scheduler), and tells optuna each trial's objective: the mean over the training seeds
``0..K-1`` of the steady-state mean error ``ss_mean_err_m``. A law the batch does not fly
(``gnn``) is flown run by run with ``simulate()`` in the same workers (``engine`` column:
``sequential``). Trials whose gains the config validation refuses (a Theorem-1 stability
condition, a range) are told PRUNED with the reason and never become the result; a trial with a
diverged run is told :data:`DIVERGED_PENALTY_M`. The best trial is flown on the held-out seeds.

Files in ``--out DIR``: ``tune.json`` (the definition; a rerun must match it, then resumes),
``study.journal`` (optuna's journal storage), ``trials.csv``, ``tuned.yaml`` (a params overlay:
the ``--set`` keys and the tuned keys only, for ``quadnn sim --overlay`` or a second ROS
``--params-file``), ``convergence.png`` and ``summary.json``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import resource
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from msg_bridge.interfaces import CONTROLLER_NODE, SIM_NODE, params_key
from quadnn_core.config import ConfigError, flatten
from quadnn_core.controllers.registry import CONTROLLERS, controller_config
from quadnn_core.sim.batch import BatchRun, check_run
from quadnn_core.trajectories import make_trajectory
from quadnn_tools.params_files import RunConfig, deep_merge, load_scenario, resolve_run
from quadnn_tools.sweep import (
    check_spec,
    default_log_every,
    lock_dir,
    resolve_key,
    run_chunk,
    run_keys,
)

#: Objective (m) told for a trial with a diverged run: far above any tracking error.
DIVERGED_PENALTY_M = 10.0
SPEC_KEYS = ("scenario", "controller", "duration", "seeds", "params", "set", "log_every",
             "sampler_seed", "ask")
_SRC = "quadnn tune"


# -- the definition ----------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Range:
    """One tuned parameter: dotted key, bounds, log scale, and its kind in the params block."""

    key: str
    lo: float
    hi: float
    log: bool
    kind: str  # "float" | "int" | "vector" (one value for every axis)
    length: int = 0  # vector length


def parse_range(spec: str) -> tuple[str, float, float, bool]:
    """``KEY=LO:HI`` or ``KEY=LO:HI:log`` -> key, lo, hi, log; ConfigError naming the problem."""
    key, sep, rhs = spec.partition("=")
    key = key.strip()
    if not sep or not key or not rhs.strip():
        raise ConfigError(_SRC, "--param", f"{spec!r}: expected KEY=LO:HI or KEY=LO:HI:log")
    parts = rhs.split(":")
    log = len(parts) == 3 and parts[2].strip() == "log"
    if len(parts) != 2 and not log:
        raise ConfigError(_SRC, key, f"{rhs!r}: expected LO:HI or LO:HI:log")
    try:
        lo, hi = float(parts[0]), float(parts[1])
    except ValueError:
        raise ConfigError(_SRC, key, f"{rhs!r}: LO and HI must be numbers") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ConfigError(_SRC, key, f"{rhs!r}: LO and HI must be finite")
    if not lo < hi:
        raise ConfigError(_SRC, key, f"{rhs!r}: expected LO < HI, got {lo:g} >= {hi:g}")
    if log and lo <= 0.0:
        raise ConfigError(_SRC, key, f"{rhs!r}: a log range needs LO > 0")
    return key, lo, hi, log


def parse_set(spec: str) -> tuple[str, Any]:
    """``KEY=VALUE`` (a YAML scalar or list) -> key, value."""
    key, sep, rhs = spec.partition("=")
    if not sep or not key.strip() or not rhs.strip():
        raise ConfigError(_SRC, "--set", f"{spec!r}: expected KEY=VALUE")
    try:
        value = yaml.safe_load(rhs)
    except yaml.YAMLError:
        raise ConfigError(_SRC, key.strip(), f"{rhs!r}: not a YAML value") from None
    if value is None or isinstance(value, dict):
        raise ConfigError(_SRC, key.strip(), f"{rhs!r}: expected a scalar or a list")
    return key.strip(), value


@dataclasses.dataclass(frozen=True)
class Problem:
    """A resolved tune: the base run (``--set`` applied), the tuned ranges, seeds, metrics."""

    spec: dict[str, Any]
    base: RunConfig
    sets: dict[str, Any]  # resolved key -> value
    ranges: tuple[Range, ...]
    metrics: dict[str, Any]
    engine: str  # "batch" | "sequential"
    fallback: str  # why the batch refused the law

    def params_of(self, values: dict[str, float]) -> dict[str, Any]:
        """The controller params block of a trial (its values on the base block)."""
        over: dict[str, Any] = {}
        for r in self.ranges:
            v = values[r.key]
            over[r.key] = [float(v)] * r.length if r.kind == "vector" else (
                int(v) if r.kind == "int" else float(v))
        return deep_merge(self.base.controller_params, over)

    def runs(self, values: dict[str, float], seeds: Sequence[int]) -> list[BatchRun]:
        """The trial's runs on ``seeds``; ConfigError if its gains are refused."""
        law = self.spec["controller"]
        cfg = controller_config(law, self.params_of(values),
                                source=self.base.controller_source)
        tspec = dict(self.base.scenario.trajectory)
        traj = make_trajectory(str(tspec.pop("type")), tspec)
        return [BatchRun(self.base.airframe, cfg, traj, self.base.sim, s, kind=law)
                for s in seeds]


def _split_sets(sets: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """``--set`` keys as (controller, sim, airframe) overlays."""
    ctrl = {k: v for k, v in sets.items() if not k.startswith(("sim.", "airframe."))}
    sim = {k[4:]: v for k, v in sets.items() if k.startswith("sim.")}
    air = {k[9:]: v for k, v in sets.items() if k.startswith("airframe.")}
    return ctrl, sim, air


def make_problem(spec: dict[str, Any]) -> Problem:
    """Resolve and check ``spec`` (:data:`SPEC_KEYS`)."""
    law = spec["controller"]
    if law not in CONTROLLERS:
        raise ConfigError(_SRC, "--controller", f"{law!r}: expected one of "
                          f"{', '.join(CONTROLLERS)}")
    if spec["seeds"] < 1:
        raise ConfigError(_SRC, "--seeds", f"{spec['seeds']}: expected >= 1")
    if not spec["params"]:
        raise ConfigError(_SRC, "--param", "give at least one --param KEY=LO:HI")
    sc = load_scenario(spec["scenario"])
    over = {"duration": float(spec["duration"])} if spec["duration"] is not None else {}
    known = run_keys(resolve_run(sc, sim_overrides=over))

    def resolve(key: str) -> str:
        return resolve_key(key, law, *known, source=_SRC)

    sets = {resolve(k): v for k, v in spec["set"]}
    c_set, s_set, a_set = _split_sets(sets)
    sc = dataclasses.replace(sc, sim=deep_merge(sc.sim, s_set),
                             airframe=deep_merge(sc.airframe, a_set))
    base = resolve_run(sc, sim_overrides=over)
    base = dataclasses.replace(base, controller_params=deep_merge(base.controller_params,
                                                                  c_set))
    flat = flatten(base.controller_params)
    ranges = []
    for k, lo, hi, log in spec["params"]:
        key = resolve(k)
        if key.startswith(("sim.", "airframe.")):
            raise ConfigError(_SRC, key, "tune controller parameters; give scenario values "
                              "with --set")
        v = flat.get(key)
        if isinstance(v, bool) or not isinstance(v, (int, float, list, tuple)):
            raise ConfigError(_SRC, key, f"{v!r} is not a number: only numeric gains tune")
        if isinstance(v, (list, tuple)):
            if not all(isinstance(x, float) for x in v):
                raise ConfigError(_SRC, key, f"{v!r}: expected a list of doubles")
            ranges.append(Range(key, lo, hi, log, "vector", len(v)))
        elif isinstance(v, int):
            if lo != int(lo) or hi != int(hi):
                raise ConfigError(_SRC, key, f"an integer parameter: LO and HI must be "
                                  f"integers, got {lo:g}:{hi:g}")
            ranges.append(Range(key, lo, hi, log, "int"))
        else:
            ranges.append(Range(key, lo, hi, log, "float"))
    if len({r.key for r in ranges}) != len(ranges):
        raise ConfigError(_SRC, "--param", "a parameter is given twice")
    metrics = dict(sc.metrics)
    ss = float(metrics.get("ss_start", 30.0))
    if float(base.sim.duration) <= ss:
        metrics["ss_start"] = float(base.sim.duration) / 2
    problem = Problem(spec, base, sets, tuple(ranges), metrics, "batch", "")
    mid = {r.key: (r.lo + r.hi) / 2 for r in ranges}
    try:
        probe = problem.runs(mid, [0])[0]
    except ConfigError:
        return problem  # the middle is infeasible; the batch question is asked of the law
    try:
        check_run(probe)
    except NotImplementedError as exc:
        return dataclasses.replace(problem, engine="sequential", fallback=str(exc))
    return problem


# -- flying ------------------------------------------------------------------------------------

def fly_chunk(runs: Sequence[BatchRun], log_every: int, scenario_metrics: dict[str, Any]
              ) -> tuple[list[dict[str, Any]], float]:
    """:func:`~quadnn_tools.sweep.run_chunk` in a worker, with the worker's CPU time (s)."""
    c0 = time.process_time()
    rows, _ = run_chunk(runs, log_every, scenario_metrics, min_batch=2)
    return rows, time.process_time() - c0


class Workers:
    """Local worker processes or a Dask cluster, kept for the whole tune."""

    def __init__(self, workers: int, scheduler: str | None) -> None:
        self.scheduler = scheduler
        if scheduler:
            try:
                from distributed import Client
            except ImportError:  # pragma: no cover
                raise ConfigError(_SRC, "--scheduler", "needs dask.distributed (pip install "
                                  "-r requirements.txt)") from None
            self.client = Client(scheduler)  # type: ignore[no-untyped-call]
            self.n = max(1, len(self.client.scheduler_info().get("workers", {})) or workers)
        else:
            from concurrent.futures import ProcessPoolExecutor

            self.pool = ProcessPoolExecutor(max_workers=max(1, workers))
            self.n = max(1, workers)

    def map(self, chunks: list[list[BatchRun]], log_every: int, metrics: dict[str, Any]
            ) -> list[tuple[list[dict[str, Any]], float]]:
        """Fly each chunk; results in chunk order."""
        if self.scheduler:
            futs = [self.client.submit(fly_chunk, ch, log_every, metrics, pure=False,
                                       key=f"quadnn-tune-{i}-{time.time_ns()}")
                    for i, ch in enumerate(chunks)]
            return [f.result() for f in futs]
        return [f.result() for f in [self.pool.submit(fly_chunk, ch, log_every, metrics)
                                     for ch in chunks]]

    def close(self) -> None:
        if self.scheduler:
            self.client.close()  # type: ignore[no-untyped-call]
        else:
            self.pool.shutdown(wait=True, cancel_futures=True)


def chunks_of(runs: list[BatchRun], engine: str, n_workers: int, batch: int
              ) -> list[list[BatchRun]]:
    """Batched runs cut into about one chunk per worker (at most ``batch`` runs each);
    sequential runs split evenly so every worker stays busy."""
    if not runs:
        return []
    per = math.ceil(len(runs) / n_workers)
    if engine == "batch":
        per = min(batch, per)
    else:
        per = max(1, min(per, 4))  # small chunks: the slow sequential runs spread evenly
    return [runs[i:i + per] for i in range(0, len(runs), per)]


def fly(problem: Problem, trials: list[tuple[int, dict[str, float]]], seeds: Sequence[int],
        workers: Workers, batch: int) -> tuple[dict[int, list[dict[str, Any]]], float]:
    """Fly every trial on ``seeds``: per trial the per-seed metric rows, and the CPU s."""
    runs: list[BatchRun] = []
    owner: list[int] = []
    for number, values in trials:
        for run in problem.runs(values, seeds):
            runs.append(run)
            owner.append(number)
    chunks = chunks_of(runs, problem.engine, workers.n, batch)
    results = workers.map(chunks, problem.spec["log_every"], problem.metrics)
    out: dict[int, list[dict[str, Any]]] = {n: [] for n, _ in trials}
    cpu = 0.0
    rows = [row for rs, c in results for row in rs]
    cpu = sum(c for _, c in results)
    for number, row in zip(owner, rows, strict=True):
        out[number].append(row)
    return out, cpu


def objective(rows: Sequence[dict[str, Any]]) -> tuple[float, bool]:
    """Mean ``ss_mean_err_m`` over the rows (m), and whether any run diverged."""
    bad = any(r.get("diverged") or r.get("ss_mean_err_m") is None for r in rows)
    if bad:
        return DIVERGED_PENALTY_M, True
    return float(np.mean([r["ss_mean_err_m"] for r in rows])), False


# -- the study ---------------------------------------------------------------------------------

def open_study(out: Path, spec: dict[str, Any]) -> Any:
    """The study in ``DIR/study.journal`` (created or resumed); trials an interrupted run left
    RUNNING are told FAIL, so they are asked again."""
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = JournalStorage(JournalFileBackend(str(out / "study.journal")))
    sampler = optuna.samplers.TPESampler(seed=spec["sampler_seed"], multivariate=True,
                                         constant_liar=True, n_startup_trials=spec["ask"])
    study = optuna.create_study(study_name="quadnn-tune", storage=storage, sampler=sampler,
                                direction="minimize", load_if_exists=True)
    for t in study.get_trials(deepcopy=False,
                              states=(optuna.trial.TrialState.RUNNING,)):
        study.tell(t.number, state=optuna.trial.TrialState.FAIL)
    return study


def suggest(trial: Any, r: Range) -> float:
    """The trial's value of ``r``."""
    if r.kind == "int":
        return float(trial.suggest_int(r.key, int(r.lo), int(r.hi), log=r.log))
    return float(trial.suggest_float(r.key, r.lo, r.hi, log=r.log))


def finished(study: Any) -> list[Any]:
    """Trials that count towards ``--trials``: COMPLETE or PRUNED (infeasible)."""
    import optuna

    states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    return list(study.get_trials(deepcopy=False, states=states))


def best_trial(study: Any) -> Any:
    """The best COMPLETE trial with no diverged run (None if there is none)."""
    import optuna

    ok = [t for t in study.get_trials(deepcopy=False,
                                      states=(optuna.trial.TrialState.COMPLETE,))
          if not t.user_attrs.get("diverged")]
    return min(ok, key=lambda t: t.value) if ok else None


def run_round(study: Any, problem: Problem, n: int, workers: Workers, batch: int) -> float:
    """Ask ``n`` trials, fly the feasible ones, tell all; returns the workers' CPU s."""
    import optuna

    asked = [study.ask() for _ in range(n)]
    feasible: list[tuple[int, dict[str, float]]] = []
    for trial in asked:
        values = {r.key: suggest(trial, r) for r in problem.ranges}
        try:
            problem.runs(values, [0])
        except ConfigError as exc:
            trial.set_user_attr("reason", f"parameter '{exc.key}': {exc.message}")
            study.tell(trial, state=optuna.trial.TrialState.PRUNED)
            continue
        feasible.append((trial.number, values))
    seeds = list(range(problem.spec["seeds"]))
    results, cpu = fly(problem, feasible, seeds, workers, batch) if feasible else ({}, 0.0)
    by_number = {t.number: t for t in asked}
    for number, rows in results.items():
        value, diverged = objective(rows)
        trial = by_number[number]
        trial.set_user_attr("diverged", diverged)
        trial.set_user_attr("engine", ",".join(sorted({r["engine"] for r in rows})))
        trial.set_user_attr("per_seed_m", [r.get("ss_mean_err_m") for r in rows])
        study.tell(trial, value)
    return cpu


# -- outputs -----------------------------------------------------------------------------------

def overlay_doc(problem: Problem, values: dict[str, float]) -> dict[str, Any]:
    """The params overlay of ``values``: the ``--set`` keys and the tuned keys only."""
    c_set, s_set, a_set = _split_sets(problem.sets)
    trial = problem.params_of(values)
    flat = flatten(trial)
    ctrl = deep_merge(c_set, {r.key: flat[r.key] for r in problem.ranges})
    doc: dict[str, Any] = {params_key(CONTROLLER_NODE): {"ros__parameters": _nested(ctrl)}}
    sim_block: dict[str, Any] = {}
    if s_set:
        sim_block["sim"] = _nested(s_set)
    if a_set:
        sim_block["airframe"] = _nested(a_set)
    if sim_block:
        doc[params_key(SIM_NODE)] = {"ros__parameters": sim_block}
    return doc


def _nested(flat: dict[str, Any]) -> dict[str, Any]:
    return deep_merge({}, flat)


def write_overlay(path: Path, problem: Problem, values: dict[str, float], note: str) -> None:
    spec = problem.spec
    head = (f"# quadnn tune: {spec['controller']} on {spec['scenario']}, {note}\n"
            f"# Overlay: only these keys, over the scenario (quadnn sim --scenario "
            f"{spec['scenario']} --controller {spec['controller']} --overlay {path.name}).\n")
    text = yaml.safe_dump(overlay_doc(problem, values), sort_keys=False,
                          default_flow_style=None)
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(head + text)
    os.replace(tmp, path)


def write_trials(path: Path, study: Any, problem: Problem) -> None:
    keys = [r.key for r in problem.ranges]
    cols = ["number", "state", *keys, "value_m", "diverged", "engine", "reason"]
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(cols)
        for t in study.get_trials(deepcopy=False):
            w.writerow([t.number, t.state.name, *[t.params.get(k, "") for k in keys],
                        "" if t.value is None else repr(t.value),
                        t.user_attrs.get("diverged", ""), t.user_attrs.get("engine", ""),
                        t.user_attrs.get("reason", "")])
    os.replace(tmp, path)


def plot_convergence(path: Path, study: Any, problem: Problem) -> None:
    """Each trial's objective (cm) and the best so far, infeasible trials marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import optuna

    trials = study.get_trials(deepcopy=False)
    done = [t for t in trials if t.state == optuna.trial.TrialState.COMPLETE]
    pruned = [t.number for t in trials if t.state == optuna.trial.TrialState.PRUNED]
    fig, ax = plt.subplots(figsize=(7.0, 4.2))
    ok = [t for t in done if not t.user_attrs.get("diverged")]
    ax.scatter([t.number for t in ok], [100 * t.value for t in ok], s=10,
               label="trial (mean over training seeds)")
    best, line = math.inf, []
    for t in sorted(ok, key=lambda t: t.number):
        best = min(best, 100 * t.value)
        line.append((t.number, best))
    if line:
        ax.step(*zip(*line, strict=True), where="post", color="red", label="best so far")
    div = [t.number for t in done if t.user_attrs.get("diverged")]
    top = max([100 * t.value for t in ok], default=1.0)
    if div:
        ax.scatter(div, [top] * len(div), marker="x", color="black", label="diverged")
    if pruned:
        ax.scatter(pruned, [top] * len(pruned), marker="|", color="grey",
                   label="refused (stability / range)")
    ax.set_yscale("log")
    ax.set_xlabel("trial")
    ax.set_ylabel("mean steady-state error (cm)")
    spec = problem.spec
    ax.set_title(f"quadnn tune: {spec['controller']} on {spec['scenario']}, "
                 f"seeds 0-{spec['seeds'] - 1}", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# -- CLI ---------------------------------------------------------------------------------------

def parse_seeds(text: str) -> list[int]:
    """``10-14`` or ``10,11,12`` -> seeds."""
    try:
        if "-" in text:
            a, b = text.split("-", 1)
            seeds = list(range(int(a), int(b) + 1))
        else:
            seeds = [int(s) for s in text.split(",")]
    except ValueError:
        raise ConfigError(_SRC, "--holdout-seeds", f"{text!r}: expected A-B or a,b,c") from None
    if not seeds:
        raise ConfigError(_SRC, "--holdout-seeds", f"{text!r}: no seeds")
    return seeds


def spec_of(args: argparse.Namespace) -> dict[str, Any]:
    if args.trials < 1:
        raise ConfigError(_SRC, "--trials", f"{args.trials}: expected >= 1")
    if args.ask < 1:
        raise ConfigError(_SRC, "--ask", f"{args.ask}: expected >= 1")
    log_every = args.log_every if args.log_every is not None else default_log_every(
        args.scenario)
    if log_every < 1:
        raise ConfigError(_SRC, "--log-every", "expected >= 1")
    return {
        "scenario": args.scenario, "controller": args.controller,
        "duration": None if args.duration is None else float(args.duration),
        "seeds": args.seeds, "params": [list(parse_range(p)) for p in args.param],
        "set": [list(parse_set(s)) for s in args.set], "log_every": log_every,
        "sampler_seed": args.sampler_seed, "ask": args.ask,
    }


def run_tune(args: argparse.Namespace) -> int:
    spec = spec_of(args)
    problem = make_problem(spec)
    holdout = parse_seeds(args.holdout_seeds)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    lock = lock_dir(out, "quadnn tune")
    try:
        return _tune(args, problem, holdout, out)
    finally:
        lock.close()


def _cpu_self() -> float:
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


def _tune(args: argparse.Namespace, problem: Problem, holdout: list[int], out: Path) -> int:
    check_spec(out / "tune.json", problem.spec, SPEC_KEYS, "tune")
    study = open_study(out, problem.spec)
    n_before = len(finished(study))
    if problem.engine == "sequential":
        print(f"quadnn tune: engine sequential (simulate() run by run in the workers) because "
              f"{problem.fallback}", file=sys.stderr)
    t0, c0 = time.perf_counter(), _cpu_self()
    cpu_workers = 0.0
    load0 = os.getloadavg()
    workers = Workers(args.workers, args.scheduler)
    try:
        while (left := args.trials - len(finished(study))) > 0:
            cpu_workers += run_round(study, problem, min(problem.spec["ask"], left), workers,
                                     args.batch)
            best = best_trial(study)
            txt = "-" if best is None else f"{100 * best.value:.2f} cm (trial {best.number})"
            print(f"quadnn tune: {len(finished(study))}/{args.trials} trials, best {txt}, "
                  f"{time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
        wall = time.perf_counter() - t0
        best = best_trial(study)
        write_trials(out / "trials.csv", study, problem)
        plot_convergence(out / "convergence.png", study, problem)
        summary: dict[str, Any] = {
            "spec": problem.spec, "engine": problem.engine, "fallback": problem.fallback,
            "trials": len(finished(study)), "trials_this_run": len(finished(study)) - n_before,
            "wall_s_this_run": wall, "cpu_s_this_run": _cpu_self() - c0 + cpu_workers,
            "loadavg_start": load0, "loadavg_end": os.getloadavg(),
            "infeasible": sum(t.state.name == "PRUNED" for t in finished(study)),
        }
        if best is None:
            summary["best"] = None
            (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
            print("quadnn tune: no feasible trial that did not diverge; no tuned.yaml",
                  file=sys.stderr)
            return 3
        values = {r.key: float(best.params[r.key]) for r in problem.ranges}
        rows, _ = fly(problem, [(best.number, values)], holdout, workers, args.batch)
        held, held_div = objective(rows[best.number])
        summary["best"] = {"trial": best.number, "params": best.params,
                           "train_mean_m": best.value, "holdout_seeds": holdout,
                           "holdout_mean_m": held, "holdout_diverged": held_div,
                           "holdout_per_seed_m": [r.get("ss_mean_err_m")
                                                  for r in rows[best.number]]}
    finally:
        workers.close()
    note = (f"best of {summary['trials']} trials: {100 * best.value:.2f} cm on training seeds "
            f"0-{problem.spec['seeds'] - 1}, {100 * held:.2f} cm on held-out seeds "
            f"{holdout[0]}-{holdout[-1]}")
    write_overlay(out / "tuned.yaml", problem, values, note)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"quadnn tune: {note}; {summary['trials_this_run']} trials this run in {wall:.1f} s "
          f"wall, {summary['cpu_s_this_run']:.1f} s CPU; wrote {out / 'tuned.yaml'}, "
          f"{out / 'convergence.png'}, {out / 'trials.csv'}")
    print("quadnn tune: " + ", ".join(f"{k} = {v:.6g}" for k, v in best.params.items()))
    return 0


TUNE_DESCRIPTION = """\
Tune controller gains with optuna (TPE) over the batched simulator: each round asks --ask
trials at once and flies trials x training seeds (0..K-1) as rows of a few batches spread over
the workers; the objective is the mean steady-state error over the training seeds. Gains the
config validation refuses (a stability condition) are pruned and never the result. The best
trial is re-flown on the held-out seeds. A rerun with the same --out resumes."""

TUNE_EPILOG = """\
files in --out DIR:
  tune.json        the definition (a rerun must match it; it then resumes)
  study.journal    optuna's journal storage
  trials.csv       one row per trial: state, values, objective (m), diverged, engine, reason
  tuned.yaml       params overlay: the --set keys and the tuned keys only
                   (quadnn sim --overlay DIR/tuned.yaml; a second ROS --params-file)
  convergence.png  objective per trial and best so far
  summary.json     best trial, held-out result, wall and CPU time, load average

A vector gain (gains.K_p) is tuned as one value for all axes. Example:
  quadnn tune --scenario clelia_mass_wind --controller nn --set sim.estimator.kind=kalman \\
    --param adaptation.K_theta=0.01:0.3:log --param gains.K_p=2:8 --param gains.K_v=1.5:5 \\
    --seeds 4 --trials 200 --out out/tune_nn"""


def add_tune_parser(sub: Any) -> None:
    """Register ``quadnn tune`` on the ``quadnn`` subparsers."""
    s = sub.add_parser("tune", help="tune gains with optuna over the batched simulator "
                       "(objective: mean steady-state error over training seeds); resumable",
                       description=TUNE_DESCRIPTION, epilog=TUNE_EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    s.add_argument("--scenario", required=True, help="scenario name or YAML")
    s.add_argument("--controller", default="nn", choices=CONTROLLERS, help="(nn)")
    s.add_argument("--param", action="append", default=[], metavar="KEY=LO:HI[:log]",
                   help="tuned parameter (repeatable): a dotted controller key "
                        "(adaptation.K_theta, gains.K_p, ia.k_I, gnn.gains.k_x)")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="fixed value for every trial, written to tuned.yaml too (repeatable): "
                        "sim.estimator.kind=kalman, adaptation.max_disturbance=6.0")
    s.add_argument("--seeds", type=int, default=4, help="training seeds 0..K-1 (4)")
    s.add_argument("--holdout-seeds", default="10-14", help="held-out seeds (10-14)")
    s.add_argument("--trials", type=int, default=200, help="total trials (200)")
    s.add_argument("--ask", type=int, default=25,
                   help="trials asked (and flown) per round (25)")
    s.add_argument("--duration", type=float, default=None, help="s (scenario's)")
    s.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                   help="local worker processes (ignored with --scheduler)")
    s.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="fly the batches on this Dask distributed scheduler")
    s.add_argument("--batch", type=int, default=100, help="max runs per simulate_batch call")
    s.add_argument("--log-every", type=int, default=None,
                   help="keep every k-th log row for the metrics (rows at about 100 Hz)")
    s.add_argument("--sampler-seed", type=int, default=0, help="optuna sampler seed (0)")
    s.add_argument("--out", required=True, help="output directory (resumes if it exists)")
    s.set_defaults(func=run_tune)
