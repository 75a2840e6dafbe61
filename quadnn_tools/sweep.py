"""``quadnn sweep``: Monte Carlo parameter sweeps on the batched simulator (the paper's Fig. 3).

A sweep is the Cartesian product of ``--param`` values (controller gains, or scenario
parameters prefixed ``sim.`` / ``airframe.``) times ``--seeds`` seeds, for any scenario and
controller. Every cell is resolved and validated first; cells the config validation refuses
(:class:`ConfigError`, e.g. a Theorem-1 stability condition) are recorded as infeasible with
the reason. The feasible runs that the batched simulator covers
(:func:`~quadnn_core.sim.batch.check_run`) are grouped by the settings a batch must share
(:func:`~quadnn_core.sim.batch.schedule_key`) and cut into fixed chunks of ``--batch`` runs;
each chunk is one :func:`~quadnn_core.sim.batch.simulate_batch` call (``--fault`` injects a
fault schedule into every run). Every other run (e.g. ``--controller gnn``) is flown by the
sequential ``simulate()`` (:func:`~quadnn_core.sim.batch.simulate_run`), one run per chunk.
Chunks run in local worker processes (``--workers``) or on a Dask cluster
(``--scheduler tcp://HOST:PORT``); the column ``engine`` says which simulator flew each run
(``batch`` | ``sequential``; a batched run whose
failsafe left NOMINAL is re-flown by ``simulate()`` and says ``sequential``).

Files in ``--out DIR``:

- ``sweep.json``: the sweep's definition. A rerun with the same ``DIR`` must define the same
  sweep (else exit 2); it then skips every run already in ``results.csv``.
- ``results.csv``: one row per run (cell index, swept parameters, seed, metrics, ``diverged``,
  ``infeasible``, ``reason``, ``runtime_s`` = the batch's wall time / its runs or the
  sequential run's wall time, ``engine``). Rows are
  appended per finished chunk in one ``write`` with SIGINT blocked, then fsync'ed: an
  interrupted sweep never leaves a partial row (a torn last line from a crash is dropped on
  restart) and a finished run is never lost or recomputed. When the sweep completes the file is
  rewritten atomically in (cell, seed) order, so the final table does not depend on
  interruptions or on the order chunks finished.
- ``heatmap.png``: mean over seeds (and any further swept parameters) of ``ss_mean_err_m`` over
  the first two swept parameters; infeasible and diverged cells marked, best cell annotated.

Metrics are those of ``quadnn sim`` (:func:`quadnn_tools.cli.metrics_of`) computed on the log
thinned by ``--log-every`` (default: rows at about 100 Hz, i.e. 10 at the 1 kHz controller
of the ideal path, 1 at the 45 Hz controller of the experimental path). The
steady-state window starts at the scenario's ``ss_start`` (30 s), or at half the duration for
runs shorter than that.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import itertools
import json
import math
import os
import signal
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from quadnn_core.config import ConfigError, flatten
from quadnn_core.controllers.registry import (
    CONTROLLERS,
    controller_config,
    controller_keys,
    kind,
)
from quadnn_core.faults import FaultSchedule
from quadnn_core.sim.batch import (
    RERUN_KEY,
    BatchRun,
    check_run,
    schedule_key,
    simulate_batch,
    simulate_run,
)
from quadnn_core.sim.log import SimLog
from quadnn_core.trajectories import make_trajectory
from quadnn_tools.params_files import RunConfig, deep_merge, load_scenario, resolve_run

SWEEP_CONTROLLERS = CONTROLLERS
METRIC_KEYS = ("ss_mean_err_m", "ss_std_err_m", "ss_mean_err_xy_m", "rmse_m", "max_err_m",
               "mean_err_m", "duration_s", "saturation_time_s", "max_theta_norm", "status")
TAIL_KEYS = ("diverged", "infeasible", "reason", "runtime_s", "engine")
SPEC_KEYS = ("scenario", "controller", "duration", "seeds", "params", "log_every", "faults")
PRESETS: dict[str, dict[str, Any]] = {
    "fig3": {"params": ["network.h_p=0.5:5:10", "network.h_v=0.5:5:10"], "seeds": 4,
             "duration": 60.0, "scenario": "clelia_wind", "controller": "nn"},
}
_SRC = "quadnn sweep"


# -- the grid ----------------------------------------------------------------------------------

def _num(x: float) -> float:
    """``x`` rounded to 12 significant digits (linspace noise off: 0.5:5:10 gives 1.0, 1.5...)."""
    return float(f"{x:.12g}")


def parse_param(spec: str) -> tuple[str, list[Any]]:
    """``KEY=LO:HI:N`` (``numpy.linspace``) or ``KEY=v1,v2,...`` (YAML scalars) -> key, values."""
    key, sep, rhs = spec.partition("=")
    key = key.strip()
    if not sep or not key or not rhs.strip():
        raise ConfigError(_SRC, "--param", f"{spec!r}: expected KEY=LO:HI:N or KEY=v1,v2,...")
    parts = rhs.split(":")
    if len(parts) == 3:
        try:
            lo, hi, n = float(parts[0]), float(parts[1]), int(parts[2])
        except ValueError:
            raise ConfigError(_SRC, key, f"{rhs!r}: expected LO:HI:N (numbers, N an integer)"
                              ) from None
        if n < 1:
            raise ConfigError(_SRC, key, f"{rhs!r}: N must be >= 1")
        values: list[Any] = [_num(float(v)) for v in np.linspace(lo, hi, n)]
    else:
        values = []
        for item in rhs.split(","):
            try:
                v = yaml.safe_load(item.strip())
            except yaml.YAMLError:
                v = item.strip()
            if v is None or isinstance(v, (list, dict)):
                raise ConfigError(_SRC, key, f"{item!r}: expected a scalar value")
            values.append(_num(v) if isinstance(v, float) else v)
    if len(set(map(fmt, values))) != len(values):
        raise ConfigError(_SRC, key, f"{rhs!r}: repeated values")
    return key, values


def fmt(v: Any) -> str:
    """Canonical text of a parameter value (CSV cells and resume keys)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


@dataclasses.dataclass(frozen=True)
class Cell:
    """One grid cell: its values (in ``--param`` order) and its resolved runs or the reason."""

    index: int
    values: tuple[Any, ...]
    runs: tuple[BatchRun, ...] = ()  # one per seed, feasible cells only
    reason: str = ""  # non-empty: infeasible
    engine: str = ""  # feasible cells: "batch" or "sequential"
    fallback: str = ""  # why the batch refused the cell's runs (engine "sequential")


def resolve_key(key: str, law: str, ctrl_keys: set[str], air_keys: set[str],
                sim_keys: set[str], *, source: str = _SRC) -> str:
    """The full dotted key for controller ``law`` (``h_p`` -> ``network.h_p``, ``gains.k_R``
    -> ``gnn.gains.k_R`` for gnn, when unique); ConfigError if unknown or ignored by ``law``."""
    if key.startswith("sim."):
        if key[4:] not in sim_keys:
            raise ConfigError(source, key, "unknown sim parameter (known: "
                              f"{', '.join(sorted(sim_keys))})")
        return key
    if key.startswith("airframe."):
        if key[9:] not in air_keys:
            raise ConfigError(source, key, "unknown airframe parameter (known: "
                              f"{', '.join(sorted(air_keys))})")
        return key
    scope = controller_keys(law, ctrl_keys)
    own = kind(law).section
    for full in (key, f"{own}.{key}" if own else None):
        if full in scope:
            return full
    hits = sorted(k for k in scope if k.endswith("." + key))
    if len(hits) == 1:
        return hits[0]
    if hits:
        why = f"ambiguous ({', '.join(hits)})"
    elif key in ctrl_keys or any(k.endswith("." + key) for k in ctrl_keys):
        why = f"not a parameter of controller {law!r} (it would be ignored)"
    else:
        why = "unknown controller parameter"
    raise ConfigError(source, key, f"{why}; use a dotted key such as network.h_p, gains.beta, "
                      "adaptation.K_theta, gains.k_R (gnn), sim.duration or "
                      "airframe.wind.enabled")


def run_keys(run: RunConfig) -> tuple[set[str], set[str], set[str]]:
    """The dotted controller, airframe and sim keys of ``run`` (for :func:`resolve_key`)."""
    return (set(flatten(run.controller_params)), set(flatten(dataclasses.asdict(run.airframe))),
            set(flatten(dataclasses.asdict(run.sim))))


def _like(base: Any, v: Any) -> Any:
    """``v`` as a float where the base parameter is a float (``1`` -> ``1.0``)."""
    if isinstance(base, float) and isinstance(v, int) and not isinstance(v, bool):
        return float(v)
    return v


@dataclasses.dataclass(frozen=True)
class Plan:
    """A resolved sweep."""

    spec: dict[str, Any]
    keys: list[str]
    cells: list[Cell]
    metrics: dict[str, Any]
    grid: list[list[Any]]  # the typed values of each swept parameter

    def run_ids(self) -> Iterator[tuple[Cell, int]]:
        for cell in self.cells:
            for seed in range(self.spec["seeds"]):
                yield cell, seed


def make_plan(spec: dict[str, Any]) -> Plan:
    """Resolve every cell of ``spec`` (see :data:`SPEC_KEYS`)."""
    if spec["controller"] not in SWEEP_CONTROLLERS:
        raise ConfigError(_SRC, "--controller", f"{spec['controller']!r}: expected one of "
                          f"{', '.join(SWEEP_CONTROLLERS)}")
    if spec["seeds"] < 1:
        raise ConfigError(_SRC, "--seeds", "expected >= 1")
    sc = load_scenario(spec["scenario"])
    over = {"duration": float(spec["duration"])} if spec["duration"] is not None else {}
    base = resolve_run(sc, sim_overrides=over)
    keys = [resolve_key(k, spec["controller"], *run_keys(base)) for k, _ in spec["params"]]
    base_vals = dict(flatten(base.controller_params))
    for prefix, obj in (("airframe", base.airframe), ("sim", base.sim)):
        base_vals.update({f"{prefix}.{k}": v for k, v in flatten(dataclasses.asdict(obj)).items()})
    grid = [[_like(base_vals.get(k), v) for v in vals]
            for k, (_, vals) in zip(keys, spec["params"], strict=True)]
    if len(set(keys)) != len(keys):
        raise ConfigError(_SRC, "--param", f"a parameter is swept twice ({', '.join(keys)})")
    tspec = dict(sc.trajectory)
    traj = make_trajectory(str(tspec.pop("type")), tspec)
    faults = FaultSchedule.parse(spec.get("faults", [])) if spec.get("faults") else None
    cells: list[Cell] = []
    for index, values in enumerate(itertools.product(*grid)):
        air, simo, ctrl = dict(sc.airframe), dict(sc.sim), dict(base.controller_params)
        for k, v in zip(keys, values, strict=True):
            if k.startswith("sim."):
                simo = deep_merge(simo, {k[4:]: v})
            elif k.startswith("airframe."):
                air = deep_merge(air, {k[9:]: v})
            else:
                ctrl = deep_merge(ctrl, {k: v})
        try:
            run = resolve_run(dataclasses.replace(sc, airframe=air, sim=simo),
                              sim_overrides=over)
            cfg = controller_config(spec["controller"], ctrl, source=run.controller_source)
        except ConfigError as exc:
            cells.append(Cell(index, values, reason=f"parameter '{exc.key}': {exc.message}"))
            continue
        runs = tuple(BatchRun(run.airframe, cfg, traj, run.sim, seed, kind=spec["controller"],
                              faults=faults)
                     for seed in range(spec["seeds"]))
        try:
            check_run(runs[0], index)
        except NotImplementedError as exc:
            cells.append(Cell(index, values, runs, engine="sequential", fallback=str(exc)))
            continue
        cells.append(Cell(index, values, runs, engine="batch"))
    feasible = [c.runs[0] for c in cells if c.runs]
    metrics = dict(sc.metrics)
    ss = float(metrics.get("ss_start", 30.0))
    dur = float(feasible[0].sim.duration) if feasible else float(base.sim.duration)
    if dur <= ss:
        metrics["ss_start"] = dur / 2
    return Plan(spec, keys, cells, metrics, grid)


# -- workers -----------------------------------------------------------------------------------

def run_chunk(runs: Sequence[BatchRun], log_every: int, scenario_metrics: dict[str, Any],
              min_batch: int = 1) -> tuple[list[dict[str, Any]], float]:
    """Fly ``runs``; their metrics (with ``engine``, ``runtime_s``) and the chunk's wall time.

    Runs in a worker. The runs the batch covers go through :func:`simulate_batch` (one call per
    :func:`schedule_key` with at least ``min_batch`` runs: below about 5 runs a batch is slower
    than ``simulate()``), the others one by one through :func:`simulate_run`; both logs are
    thinned by ``log_every`` before the metrics.
    """
    t0 = time.perf_counter()
    out: list[dict[str, Any] | None] = [None] * len(runs)
    groups: dict[Any, list[int]] = {}
    for i, run in enumerate(runs):
        try:
            check_run(run, i)
        except NotImplementedError:
            continue
        groups.setdefault(schedule_key(run), []).append(i)
    for idx in groups.values():
        if len(idx) < min_batch:
            continue
        tb = time.perf_counter()
        logs = simulate_batch([runs[i] for i in idx], log_every=log_every, contiguous=False)
        each = (time.perf_counter() - tb) / len(idx)
        for i, log in zip(idx, logs, strict=True):
            engine = "sequential" if RERUN_KEY in log.meta else "batch"
            out[i] = _metrics_row(log, scenario_metrics, engine, each)
    for i, run in enumerate(runs):
        if out[i] is None:
            tb = time.perf_counter()
            log = simulate_run(run, log_every=log_every)
            out[i] = _metrics_row(log, scenario_metrics, "sequential", time.perf_counter() - tb)
    return [m for m in out if m is not None], time.perf_counter() - t0


def _metrics_row(log: SimLog, scenario_metrics: dict[str, Any], engine: str,
                 runtime: float) -> dict[str, Any]:
    from quadnn_core.metrics import metrics_of

    m = metrics_of(log, scenario_metrics)
    return {**{k: m.get(k) for k in (*METRIC_KEYS, "diverged")}, "engine": engine,
            "runtime_s": runtime}


# -- the table ---------------------------------------------------------------------------------

def columns(keys: Sequence[str]) -> list[str]:
    return ["cell", *keys, "seed", *METRIC_KEYS, *TAIL_KEYS]


def _cell_text(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, (bool, float)):
        return fmt(v)
    return str(v)


def _csv_text(rows: Sequence[dict[str, Any]], cols: Sequence[str], header: bool) -> bytes:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(cols), lineterminator="\n")
    if header:
        w.writeheader()
    for r in rows:
        w.writerow({c: _cell_text(r.get(c)) for c in cols})
    return buf.getvalue().encode()


def append_rows(path: Path, data: bytes) -> None:
    """Append ``data`` in one write with SIGINT blocked, then fsync."""
    blocked = hasattr(signal, "pthread_sigmask")
    if blocked:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        finally:
            os.close(fd)
    finally:
        if blocked:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


def read_results(path: Path, cols: Sequence[str]) -> list[dict[str, str]]:
    """The rows of ``results.csv``; a torn last line (a crash mid-write) is cut off the file."""
    if not path.exists():
        return []
    raw = path.read_bytes()
    if raw and not raw.endswith(b"\n"):
        raw = raw[: raw.rfind(b"\n") + 1]
        with open(path, "r+b") as f:
            f.truncate(len(raw))
            f.flush()
            os.fsync(f.fileno())
    reader = csv.DictReader(io.StringIO(raw.decode()))
    if reader.fieldnames is not None and list(reader.fieldnames) != list(cols):
        raise ConfigError(str(path), "<header>", "columns differ from this sweep's; use another "
                          "--out or delete the directory")
    return list(reader)


def _run_key(values: Sequence[str], seed: int | str) -> tuple[str, ...]:
    return (*values, str(seed))


# -- the sweep ---------------------------------------------------------------------------------

def _spec_of(args: argparse.Namespace) -> dict[str, Any]:
    preset = PRESETS[args.preset] if args.preset else {}
    params = args.param or preset.get("params") or []
    if not params:
        raise ConfigError(_SRC, "--param", "give at least one --param KEY=LO:HI:N (or --preset)")
    parsed = [parse_param(p) for p in params]
    duration = args.duration if args.duration is not None else preset.get("duration")
    scenario = args.scenario or preset.get("scenario", "clelia_wind")
    log_every = args.log_every if args.log_every is not None else default_log_every(scenario)
    if log_every < 1:
        raise ConfigError(_SRC, "--log-every", "expected >= 1")
    spec: dict[str, Any] = {
        "scenario": scenario,
        "controller": args.controller or preset.get("controller", "nn"),
        "duration": None if duration is None else float(duration),
        "seeds": args.seeds if args.seeds is not None else preset.get("seeds", 1),
        "params": [[k, v] for k, v in parsed],
        "log_every": log_every,
    }
    if args.fault:  # absent otherwise: a sweep.json written before faults still resumes
        FaultSchedule.parse(args.fault)
        spec["faults"] = list(args.fault)
    return spec


def default_log_every(scenario: str) -> int:
    """Thinning that keeps log rows at about 100 Hz: 10 at a 1 kHz controller, 1 at 45 Hz."""
    run = resolve_run(load_scenario(scenario))
    rate = run.sim.control_rate or run.airframe.integrator_rate
    return max(1, round(rate / 100.0))


def check_spec(path: Path, spec: dict[str, Any], keys: Sequence[str] = SPEC_KEYS,
               what: str = "sweep") -> None:
    """Write ``spec`` to ``path``, or check it equals the one there (a resumed ``what``)."""
    stored_text = json.dumps(spec, indent=2) + "\n"
    if path.exists():
        try:
            old = json.loads(path.read_text())
        except ValueError:
            raise ConfigError(str(path), "<file>", "not valid JSON") from None
        # JSON round trip of this spec, so tuples/lists and ints/floats compare alike
        if old != json.loads(stored_text):
            diff = [k for k in keys if old.get(k) != json.loads(stored_text).get(k)]
            raise ConfigError(str(path), ", ".join(diff) or "<file>",
                              f"this directory holds a different {what} (differs in: "
                              f"{', '.join(diff)}); rerun with the same arguments to resume, "
                              "or use another --out")
        return
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(stored_text)
    os.replace(tmp, path)


def _chunks(plan: Plan, batch: int, workers: int, done: set[tuple[str, ...]]
            ) -> list[list[tuple[Cell, int]]]:
    """Fixed chunks of the feasible runs (same on every restart), minus the finished runs.

    Batched runs are grouped by :func:`schedule_key` and cut into chunks of at most ``batch``
    (fewer when that spreads them over the workers); each sequential run is a chunk of its own.
    """
    groups: dict[Any, list[tuple[Cell, int]]] = {}
    sequential: list[list[tuple[Cell, int]]] = []
    for c, s in plan.run_ids():
        if c.engine == "batch":
            groups.setdefault(schedule_key(c.runs[s]), []).append((c, s))
        elif c.engine == "sequential":
            sequential.append([(c, s)])
    n_batched = sum(len(g) for g in groups.values())
    size = max(1, min(batch, math.ceil(n_batched / max(1, workers))))
    out = []
    for group in groups.values():
        for i in range(0, len(group), size):
            todo = [(c, s) for c, s in group[i:i + size]
                    if _run_key([fmt(v) for v in c.values], s) not in done]
            if todo:
                out.append(todo)
    out += [ch for ch in sequential
            if _run_key([fmt(v) for v in ch[0][0].values], ch[0][1]) not in done]
    return out


class _Best:
    """Best-so-far cell (mean ss_mean_err_m over its finished, non-diverged seeds)."""

    def __init__(self) -> None:
        self.sums: dict[int, list[float]] = {}
        self.bad: set[int] = set()

    def add(self, cell: int, row: dict[str, Any]) -> None:
        if str(row.get("diverged")) in ("true", "True"):
            self.bad.add(cell)
            return
        v = row.get("ss_mean_err_m")
        if v not in (None, ""):
            self.sums.setdefault(cell, []).append(float(v))

    def text(self, plan: Plan) -> str:
        cand = {c: sum(v) / len(v) for c, v in self.sums.items() if c not in self.bad}
        if not cand:
            return "-"
        c = min(cand, key=lambda k: cand[k])
        vals = ",".join(fmt(v) for v in plan.cells[c].values)
        return f"{100 * cand[c]:.2f} cm @ {vals}"


def _submit_local(chunks: list[list[tuple[Cell, int]]], plan: Plan, workers: int,
                  min_batch: int) -> Iterator[tuple[int, Any]]:
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ex = ProcessPoolExecutor(max_workers=max(1, workers))
    try:
        futs = {ex.submit(run_chunk, [c.runs[s] for c, s in ch], plan.spec["log_every"],
                          plan.metrics, min_batch): i for i, ch in enumerate(chunks)}
        for f in as_completed(futs):
            yield futs[f], f.result()
    finally:
        ex.shutdown(wait=False, cancel_futures=True)


def _submit_dask(chunks: list[list[tuple[Cell, int]]], plan: Plan, scheduler: str,
                 min_batch: int) -> Iterator[tuple[int, Any]]:
    try:
        from distributed import Client, as_completed
    except ImportError:  # pragma: no cover
        raise ConfigError(_SRC, "--scheduler", "needs dask.distributed (pip install -r "
                          "requirements.txt)") from None
    client = Client(scheduler)  # type: ignore[no-untyped-call]
    try:
        futs = [client.submit(run_chunk, [c.runs[s] for c, s in ch], plan.spec["log_every"],
                              plan.metrics, min_batch,
                              key=f"quadnn-sweep-chunk-{i}-{time.time_ns()}", pure=False)
                for i, ch in enumerate(chunks)]
        index = {f.key: i for i, f in enumerate(futs)}
        for f in as_completed(futs):  # type: ignore[no-untyped-call]
            yield index[f.key], f.result()
    finally:
        client.close()  # type: ignore[no-untyped-call]


def run_sweep(args: argparse.Namespace) -> int:
    if args.min_batch < 1:
        raise ConfigError(_SRC, "--min-batch", "expected >= 1")
    spec = _spec_of(args)
    plan = make_plan(spec)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    lock = lock_dir(out, "quadnn sweep")  # held until this process exits (or dies)
    try:
        return _sweep(args, spec, plan, out)
    finally:
        lock.close()


def lock_dir(out: Path, what: str) -> Any:
    """An exclusive lock on ``DIR/.lock``: one ``what`` per directory at a time."""
    import fcntl

    f = open(out / ".lock", "a")  # kept open while the sweep runs
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.close()
        raise ConfigError(str(out), "--out", f"another {what} is running in this "
                          "directory") from None
    return f


def _sweep(args: argparse.Namespace, spec: dict[str, Any], plan: Plan, out: Path) -> int:
    check_spec(out / "sweep.json", spec)
    cols = columns(plan.keys)
    csv_path = out / "results.csv"
    _add_engine_column(csv_path, cols)
    existing = read_results(csv_path, cols)
    if not existing and (not csv_path.exists() or csv_path.stat().st_size == 0):
        append_rows(csv_path, _csv_text([], cols, header=True))
    done = {_run_key([r[k] for k in plan.keys], r["seed"]) for r in existing}
    best = _Best()
    for r in existing:
        best.add(int(r["cell"]), r)
    # infeasible cells: one row per seed, written at once
    inf_rows = []
    for cell, seed in plan.run_ids():
        if cell.reason and _run_key([fmt(v) for v in cell.values], seed) not in done:
            inf_rows.append({"cell": cell.index, **dict(zip(plan.keys, cell.values, strict=True)),
                             "seed": seed, "diverged": False, "infeasible": True,
                             "reason": cell.reason, "runtime_s": 0.0})
    if inf_rows:
        append_rows(csv_path, _csv_text(inf_rows, cols, header=False))
    total = len(plan.cells) * spec["seeds"]
    n_done = len(done) + len(inf_rows)
    chunks = _chunks(plan, args.batch, args.workers, done)

    from quadnn_tools.progress import progress_bar

    t0 = time.perf_counter()
    bar = progress_bar(total, initial=n_done, unit="run", desc="sweep", quiet=args.quiet)
    bar.set_postfix_str(f"best {best.text(plan)}")
    jobs = (_submit_dask(chunks, plan, args.scheduler, args.min_batch) if args.scheduler
            else _submit_local(chunks, plan, args.workers, args.min_batch))
    try:
        for i, (metrics, _wall) in jobs:
            rows = []
            for (cell, seed), m in zip(chunks[i], metrics, strict=True):
                row = {"cell": cell.index, **dict(zip(plan.keys, cell.values, strict=True)),
                       "seed": seed, **m, "infeasible": False, "reason": ""}
                rows.append(row)
                best.add(cell.index, {k: _cell_text(v) for k, v in row.items()})
            append_rows(csv_path, _csv_text(rows, cols, header=False))
            bar.update(len(rows))
            bar.set_postfix_str(f"best {best.text(plan)}")
    except KeyboardInterrupt:
        bar.close()
        print(f"quadnn sweep: interrupted; {csv_path} is consistent, rerun the same command "
              "to resume", file=sys.stderr)
        return 130
    finally:
        close = getattr(jobs, "close", None)
        if close is not None:
            close()
    bar.close()
    wall = time.perf_counter() - t0
    rows_now = finalize(csv_path, plan)
    png = out / "heatmap.png"
    best_txt = plot_heatmap(rows_now, plan, png)
    n_inf = sum(r["infeasible"] == "true" for r in rows_now)
    n_div = sum(r["diverged"] == "true" for r in rows_now)
    n_seq = sum(r["engine"] == "sequential" for r in rows_now)
    print(f"quadnn sweep: {len(rows_now)} runs ({n_inf} infeasible, {n_div} diverged, "
          f"{n_seq} on the sequential simulate()), {len(chunks)} batches in {wall:.1f} s wall; "
          f"best {best_txt}; wrote {csv_path}, {png}")
    fallback = next((c.fallback for c in plan.cells if c.fallback), "")
    if fallback:
        print(f"quadnn sweep: sequential because {fallback}")
    elif n_seq:
        print("quadnn sweep: sequential because a chunk had fewer than --min-batch batchable "
              "runs (or a failsafe left NOMINAL)")
    return 0


def _add_engine_column(csv_path: Path, cols: Sequence[str]) -> None:
    """Give a ``results.csv`` written before the ``engine`` column existed (all batched) one.

    The file is rewritten atomically, so an older sweep directory resumes as it did.
    """
    if not csv_path.exists() or cols[-1] != "engine":
        return
    with open(csv_path, newline="") as f:
        header = f.readline().rstrip("\n").split(",")
    if header != list(cols[:-1]):
        return
    rows = read_results(csv_path, cols[:-1])
    for r in rows:
        r["engine"] = "" if r["infeasible"] == "true" else "batch"
    tmp = csv_path.with_suffix(".csv.tmp")
    with open(tmp, "wb") as f:
        f.write(_csv_text(rows, cols, header=True))
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, csv_path)


def finalize(csv_path: Path, plan: Plan) -> list[dict[str, str]]:
    """Rewrite ``results.csv`` atomically in (cell, seed) order, one row per run."""
    cols = columns(plan.keys)
    rows = read_results(csv_path, cols)
    by_key: dict[tuple[str, ...], dict[str, str]] = {}
    for r in rows:
        by_key.setdefault(_run_key([r[k] for k in plan.keys], r["seed"]), r)
    ordered = sorted(by_key.values(), key=lambda r: (int(r["cell"]), int(r["seed"])))
    tmp = csv_path.with_suffix(".csv.tmp")
    with open(tmp, "wb") as f:
        f.write(_csv_text(ordered, cols, header=True).replace(b"\r\n", b"\n"))
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, csv_path)
    return ordered


# -- the heatmap -------------------------------------------------------------------------------

def cell_table(rows: Sequence[dict[str, str]], plan: Plan) -> tuple[np.ndarray, np.ndarray,
                                                                     np.ndarray]:
    """(mean ss_mean_err_m, any diverged, all infeasible) over the first two swept parameters."""
    keys = plan.keys[:2]
    axes = [[fmt(v) for v in vals] for vals in plan.grid[:2]]
    shape = tuple(len(a) for a in axes) + (1,) * (2 - len(axes))
    acc: dict[tuple[int, int], list[float]] = {}
    div = np.zeros(shape, dtype=bool)
    feas = np.zeros(shape, dtype=bool)
    for r in rows:
        if any(r[k] not in axes[d] for d, k in enumerate(keys)):
            continue  # not of this grid
        ij = tuple(axes[d].index(r[k]) for d, k in enumerate(keys)) + (0,) * (2 - len(keys))
        if r["infeasible"] == "true":
            continue
        feas[ij] = True
        if r["diverged"] == "true":
            div[ij] = True
        elif r["ss_mean_err_m"]:
            acc.setdefault(ij, []).append(float(r["ss_mean_err_m"]))  # type: ignore[arg-type]
    mean = np.full(shape, np.nan)
    for ij, v in acc.items():
        mean[ij] = float(np.mean(v))
    return mean, div, ~feas


def plot_heatmap(rows: Sequence[dict[str, str]], plan: Plan, path: Path) -> str:
    """Fig. 3: the mean map in cm, infeasible (grey, 'inf') and diverged ('div') cells marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mean, div, inf = cell_table(rows, plan)
    params = plan.grid
    xs = [fmt(v) for v in params[0]]
    ys = [fmt(v) for v in params[1]] if len(params) > 1 else [""]
    show = np.where(div | inf, np.nan, mean) * 100.0  # cm, (len(xs), len(ys))
    fig, ax = plt.subplots(figsize=(max(7.0, 1.5 + 0.6 * len(xs)), max(4.5, 1.2 + 0.5 * len(ys))))
    cmap = matplotlib.colormaps["viridis"].with_extremes(bad="lightgrey")
    im = ax.imshow(np.ma.masked_invalid(show.T), origin="lower", cmap=cmap, aspect="auto")
    fig.colorbar(im, ax=ax, label="mean steady-state error (cm)")
    best_txt = "none"
    ok = np.isfinite(show)
    if ok.any():
        bi, bj = np.unravel_index(np.nanargmin(np.where(ok, show, np.inf)), show.shape)
        best_txt = f"{show[bi, bj]:.2f} cm at {plan.keys[0]}={xs[bi]}" + (
            f", {plan.keys[1]}={ys[bj]}" if len(params) > 1 else "")
        ax.add_patch(matplotlib.patches.Rectangle((bi - 0.5, bj - 0.5), 1, 1, fill=False,
                                                  edgecolor="red", linewidth=2.5))
    for i in range(len(xs)):
        for j in range(len(ys)):
            if inf[i, j]:
                txt = "inf"
            elif div[i, j]:
                txt = "div"
            elif np.isfinite(show[i, j]):
                txt = f"{show[i, j]:.2f}"
            else:
                txt = ""
            ax.text(i, j, txt, ha="center", va="center", fontsize=6,
                    color="black" if (inf[i, j] or div[i, j]) else "white")
    ax.set_xticks(range(len(xs)), xs, rotation=45)
    ax.set_yticks(range(len(ys)), ys)
    ax.set_xlabel(plan.keys[0])
    ax.set_ylabel(plan.keys[1] if len(params) > 1 else "")
    spec = plan.spec
    ax.set_title(f"{spec['scenario']} / {spec['controller']}: mean over {spec['seeds']} seeds"
                 f"\nbest {best_txt} (red); grey: inf = infeasible, div = diverged",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return best_txt


# -- CLI ---------------------------------------------------------------------------------------

SWEEP_DESCRIPTION = """\
Monte Carlo sweep: every combination of the --param values, times --seeds seeds, for one
scenario and controller. Cells that break a parameter check (e.g. a stability condition) are
recorded as infeasible with the reason; the rest fly on the batched simulator (the sequential
one for what it does not cover) in local worker processes or on a Dask cluster."""

SWEEP_EPILOG = """\
files in --out DIR:
  sweep.json    the sweep's definition (a rerun with the same DIR must define the same sweep;
                it then skips every run already done)
  results.csv   one row per run: cell, swept values, seed, metrics, diverged, infeasible,
                reason, runtime_s, engine (batch | sequential)
  heatmap.png   mean ss_mean_err_m over the first two swept parameters

The steady-state window starts at the scenario's ss_start (30 s), or at half the duration for
shorter runs. Example: quadnn sweep --preset fig3 --out out/fig3"""


def add_sweep_parser(sub: Any) -> None:
    """Register ``quadnn sweep`` on the ``quadnn`` subparsers."""
    s = sub.add_parser("sweep", help="Monte Carlo parameter sweep on the batched simulator "
                       "(Fig. 3; sequential simulate() for what it does not cover); "
                       "resumable, local processes or Dask",
                       description=SWEEP_DESCRIPTION, epilog=SWEEP_EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    s.add_argument("--param", action="append", default=[], metavar="KEY=LO:HI:N|KEY=v1,v2",
                   help="swept parameter (repeatable): a dotted controller key (network.h_p, "
                        "gains.beta, adaptation.K_theta; gains.k_R for gnn; a unique leaf like "
                        "h_p also works) or sim./airframe. scenario keys "
                        "(airframe.wind.enabled=true,false)")
    s.add_argument("--seeds", type=int, default=None, help="seeds 0..K-1 per cell (1)")
    s.add_argument("--scenario", default=None, help="scenario name or YAML (clelia_wind)")
    s.add_argument("--controller", default=None, choices=SWEEP_CONTROLLERS, help="(nn)")
    s.add_argument("--duration", type=float, default=None, help="s (scenario's)")
    s.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                   help="local worker processes (ignored with --scheduler)")
    s.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run the batches on this Dask distributed scheduler")
    s.add_argument("--batch", type=int, default=100,
                   help="max runs per simulate_batch call (memory ~370 B x runs x rows)")
    s.add_argument("--min-batch", type=int, default=5,
                   help="a chunk with fewer batchable runs flies them with the sequential "
                        "simulate(), which is faster below about 5 runs (5)")
    s.add_argument("--log-every", type=int, default=None,
                   help="keep every k-th log row for the metrics (default: rows at about "
                        "100 Hz: 10 at a 1 kHz controller, 1 at 45 Hz)")
    s.add_argument("--out", required=True, help="output directory (resumes if it exists)")
    s.add_argument("--preset", choices=sorted(PRESETS), default=None,
                   help="fig3: network.h_p, network.h_v = 0.5:5:10, 4 seeds, 60 s, "
                        "clelia_wind, nn (explicit options override)")
    s.add_argument("--quiet", action="store_true",
                   help="no progress bar (there is none when stderr is not a terminal)")
    s.add_argument("--fault", action="append", default=[], metavar="KIND:ARGS",
                   help="inject a fault into every run (quadnn sim --fault syntax; repeatable)")
    s.set_defaults(func=run_sweep)
