"""The ``quadnn`` command line: simulate, compare and inspect (no ROS needed for ``sim``).

Exit codes: 0 success; 2 bad input (a one-line message names the file, key and problem);
3 the run diverged or produced a non-finite value; 141 stdout closed early (``| head``: the
command stops quietly, as ``cat`` does).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from msg_bridge.bag import BagError
from quadnn_core.airframe import Airframe, AirframeParams
from quadnn_core.config import ConfigError, from_mapping
from quadnn_core.control.mission import Step, parse_mission
from quadnn_core.control.phases import PhaseParams
from quadnn_core.controllers.registry import CONTROLLERS, make_controller
from quadnn_core.faults import KINDS, FaultSchedule
from quadnn_core.metrics import metrics_of, phase_metrics
from quadnn_core.sim import ExitStatus, SimLog, simulate
from quadnn_core.sim.log import write_csv
from quadnn_core.trajectories import make_trajectory
from quadnn_tools.bag_cli import add_bag_parsers
from quadnn_tools.calibrate_cli import add_calibrate_parser
from quadnn_tools.params_files import (
    RunConfig,
    Scenario,
    deep_merge,
    load_scenario,
    profile_scenario,
    read_yaml,
    resolve_run,
    scenario_names,
)
from quadnn_tools.sweep import add_sweep_parser
from quadnn_tools.tune import add_tune_parser
from quadnn_tools.vehicle_cli import add_vehicle_parser

#: The distribution whose metadata holds the version (setup.py's name).
DISTRIBUTION = "quadnn_ros"


def version() -> str:
    """The installed version (package metadata)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as dist_version

    try:
        return dist_version(DISTRIBUTION)
    except PackageNotFoundError:
        return "unknown (not installed: run make venv)"


def load_mission(path: Path) -> tuple[list[Step], PhaseParams]:
    """A mission file's steps and phase limits (``params/missions/*.yaml``)."""
    raw = read_yaml(path)
    if not isinstance(raw, dict) or not isinstance(raw.get("steps"), list):
        raise ConfigError(str(path), "steps", "expected a mapping with a list of steps")
    unknown = set(raw) - {"steps", "phases", "airframe"}
    if unknown:
        raise ConfigError(str(path), sorted(unknown)[0],
                          "unknown key (expected steps, phases, airframe)")
    phases = from_mapping(PhaseParams, raw.get("phases") or {}, source=str(path))
    return parse_mission(raw["steps"], source=str(path)), phases


def mission_airframe(path: Path) -> dict[str, Any]:
    """A mission file's ``airframe`` block: the simulated floor it is flown over (merged over
    the scenario's or profile's airframe by ``quadnn sim --mission``; a real flight has none)."""
    raw = read_yaml(path)
    block = raw.get("airframe") if isinstance(raw, dict) else None
    if block is None:
        return {}
    if not isinstance(block, dict):
        raise ConfigError(str(path), "airframe", f"expected a mapping, got {block!r}")
    from_mapping(AirframeParams, block, source=str(path))  # its keys and values, checked here
    return block


def run_scenario(scenario: str | Scenario, controller: str, seed: int, *,
                 duration: float | None = None, controller_file: Path | None = None,
                 sim_file: Path | None = None, faults: list[str] | None = None,
                 mission: Path | None = None, ss_start: float | None = None,
                 progress: Any = None, sim_overrides: dict[str, Any] | None = None,
                 overlays: tuple[Path, ...] = ()) -> tuple[SimLog, RunConfig]:
    """Resolve a scenario from the params files and fly it once (with ``mission``: from the
    floor below the scenario's initial position, as the mission file commands; ``ss_start``
    overrides the scenario's steady-state window; ``progress(t, duration)`` is called as the
    run goes; ``sim_overrides``: ``sim.*`` values over the files')."""
    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    overrides: dict[str, Any] = dict(sim_overrides or {})
    if duration is not None:
        overrides["duration"] = float(duration)
    steps, phases = load_mission(mission) if mission is not None else (None, None)
    if mission is not None:
        sc = replace(sc, airframe=deep_merge(sc.airframe, mission_airframe(mission)))
    if steps is not None:
        x, y, _ = resolve_run(sc, controller_file=controller_file,
                              sim_file=sim_file).sim.initial_position
        overrides["initial_position"] = [x, y, 0.0]
        overrides["initial_velocity"] = [0.0, 0.0, 0.0]
    run = resolve_run(sc, controller_file=controller_file, sim_file=sim_file,
                      sim_overrides=overrides, overlays=overlays)
    if ss_start is not None:
        run = replace(run, scenario=replace(sc, metrics={**sc.metrics,
                                                         "ss_start": float(ss_start)}))
    ctrl = make_controller(controller, run.controller_params, source=run.controller_source)
    traj_spec = dict(sc.trajectory)
    traj = make_trajectory(str(traj_spec.pop("type")), traj_spec)
    log = simulate(Airframe(run.airframe), ctrl, traj, run.sim, np.random.default_rng(seed),
                   faults=FaultSchedule.parse(faults or []), mission=steps, phases=phases,
                   progress=None if progress is None else
                   lambda t: progress(t, run.sim.duration))
    log.meta.update(scenario=sc.name, seed=seed, controller=controller)
    return log, run


def _compare_job(job: tuple[str, str, int, float | None, float | None, tuple[Path, ...]]
                 ) -> dict[str, Any]:
    """One (scenario, controller, seed, duration, ss_start, overlays) run for ``quadnn
    compare`` (runs in a worker process)."""
    scenario, controller, seed, duration, ss_start, overlays = job
    t0 = time.perf_counter()
    log, run = run_scenario(scenario, controller, seed, duration=duration, ss_start=ss_start,
                            overlays=overlays)
    m = metrics_of(log, run.scenario.metrics)
    m["wall_time_s"] = time.perf_counter() - t0
    step = max(1, round(0.02 / float(np.median(np.diff(log.t))))) if len(log.t) > 1 else 1
    return {"metrics": m, "t": log.t[::step].tolist(), "err": log.error_norm[::step].tolist()}


def _mean_std(values: list[Any]) -> str:
    x = np.array([v for v in values if v is not None], dtype=float)
    if x.size == 0:
        return "n/a"
    return f"{100 * x.mean():.2f} ± {100 * x.std():.2f}"


def compare_table(results: dict[str, list[dict[str, Any]]]) -> str:
    """Markdown table of mean ± std over seeds (cm) per controller."""
    keys = ["ss_mean_err_m", "ss_mean_err_xy_m", "ss_std_err_m", "rmse_m", "max_err_m"]
    extra = sorted({k for runs in results.values() for m in runs for k in m
                    if k.endswith("_ss_mean_err_m") or k == "alt_bias_m"})
    cols = keys + extra
    head = "| controller | " + " | ".join(f"{k[:-2]} (cm)" for k in cols) + \
        " | diverged | saturation (s) | wall (s) |"
    lines = [head, "|" + "---|" * (len(cols) + 4)]
    for ctrl, runs in results.items():
        cells = [_mean_std([m.get(k) for m in runs]) for k in cols]
        div = sum(bool(m["diverged"]) for m in runs)
        sat = np.mean([m["saturation_time_s"] for m in runs])
        wall = np.mean([m["wall_time_s"] for m in runs])
        lines.append(f"| {ctrl} | " + " | ".join(cells) + f" | {div}/{len(runs)} | {sat:.2f} | "
                     f"{wall:.1f} |")
    return "\n".join(lines) + "\n"


def ss_source(sc: Any, ss_start: float | None) -> tuple[float, str]:
    """The steady-state window's start and where it comes from (for :func:`window_note`)."""
    if ss_start is not None:
        return float(ss_start), "--ss-start"
    if "ss_start" in sc.metrics:
        return float(sc.metrics["ss_start"]), f"scenario {sc.name}'s metrics.ss_start"
    return 30.0, "the default"


def cmd_compare(args: argparse.Namespace) -> int:
    from concurrent.futures import ProcessPoolExecutor

    from quadnn_tools.flight_bag import window_note
    from quadnn_tools.progress import progress_bar

    sc = load_scenario(args.scenario)  # fail early on a bad name
    controllers = args.controllers or list(CONTROLLERS)
    first = args.first_seed
    jobs = [(args.scenario, c, s, args.duration, args.ss_start, tuple(args.overlay))
            for c in controllers for s in range(first, first + args.seeds)]
    t0 = time.perf_counter()
    outs = []
    with ProcessPoolExecutor(args.workers) as ex, \
            progress_bar(len(jobs), desc="compare", unit="run", quiet=args.quiet) as bar:
        for out in ex.map(_compare_job, jobs):
            outs.append(out)
            bar.update(1)
    wall = time.perf_counter() - t0
    results: dict[str, list[dict[str, Any]]] = {c: [] for c in controllers}
    series: dict[str, list[tuple[list[float], list[float]]]] = {c: [] for c in controllers}
    for (_, c, *_), out in zip(jobs, outs, strict=True):
        results[c].append(out["metrics"])
        series[c].append((out["t"], out["err"]))
    table = compare_table(results)
    title = (f"{args.scenario}, seeds {first}-{first + args.seeds - 1}, {len(jobs)} runs in "
             f"{wall:.0f} s wall ({args.workers} workers); mean ± std over seeds")
    ss, source = ss_source(sc, args.ss_start)
    end = max((m["duration_s"] for runs in results.values() for m in runs), default=0.0)
    note = window_note(ss, end, source, what="the ss_* columns are n/a")
    # files first: a reader that closes stdout early (| head) must not cost them
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(f"{title}\n\n{table}" + (f"\n{note}\n" if note else ""))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    if args.plot:
        from quadnn_tools.plotting import plot_error_norms

        plot_error_norms(series, Path(args.plot), title=f"{args.scenario}: ||p_Q - p_d||")
    if note:
        print(note, file=sys.stderr)
    print(title)
    print(table)
    return 0 if all(not m["diverged"] for runs in results.values() for m in runs) else 3


def cmd_sim(args: argparse.Namespace) -> int:
    from quadnn_tools.flight_bag import window_note
    from quadnn_tools.progress import progress_bar

    def advance(t: float, duration: float) -> None:  # sim s, rounded to the bar's ms
        bar.total = round(duration, 3)
        bar.update(round(t, 3) - bar.n)

    t0 = time.perf_counter()
    scenario: str | Scenario = args.scenario
    cfile, sfile = args.controller_params, args.sim_params
    if args.profile is not None:
        if cfile is not None or sfile is not None:
            raise ConfigError(str(args.profile), "--profile",
                              "a profile is both params files: drop --controller-params and "
                              "--sim-params")
        scenario, cfile, sfile = profile_scenario(args.profile), args.profile, args.profile
    with progress_bar(None, desc="sim", unit="s", quiet=args.quiet) as bar:
        log, run = run_scenario(scenario, args.controller, args.seed, duration=args.duration,
                                controller_file=cfile, sim_file=sfile, faults=args.fault,
                                mission=args.mission, ss_start=args.ss_start,
                                progress=advance, overlays=tuple(args.overlay))
        advance(float(run.sim.duration), float(run.sim.duration))
    wall = time.perf_counter() - t0
    m = metrics_of(log, run.scenario.metrics)
    if args.mission is not None:
        m["mission"] = log.meta["mission"]
        m["floor_contacts"] = [{"t_s": tc, "v_z_m_s": vz}
                               for tc, vz in log.meta["floor_contacts"]]  # type: ignore[attr-defined]
        m["phases"] = phase_metrics(log)
        for name, pm in m["phases"].items():
            print(f"  {name:8s} {pm['duration_s']:6.2f} s  mean error "
                  f"{100 * pm['mean_err_m']:6.2f} cm  max {100 * pm['max_err_m']:6.2f} cm")
        for c in m["floor_contacts"]:
            print(f"  touchdown at {c['t_s']:.3f} s, {c['v_z_m_s']:.3f} m/s down")
    m["wall_time_s"] = wall
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(m, indent=2) + "\n")
    if args.log:
        Path(args.log).parent.mkdir(parents=True, exist_ok=True)
        write_csv(log, args.log)
    if args.mcap:
        from quadnn_tools.flight_bag import write_sim_bag

        every = max(1, round(len(log.t) / max(run.sim.duration, 1e-9) / 100.0))  # ~100 Hz rows
        write_sim_bag(log, args.mcap, every=every, run={
            "scenario": run.scenario.name, "controller": args.controller, "seed": args.seed,
            "duration": float(run.sim.duration), "metrics": dict(run.scenario.metrics),
            "divergence_error": float(run.sim.divergence_error), "source": "quadnn sim"})
    if args.plot:
        from quadnn_tools.plotting import plot_fig4

        plot_fig4(log, Path(args.plot), title=f"{args.scenario} / {args.controller} / seed "
                  f"{args.seed}")
    ss = m["ss_mean_err_m"]
    ss_txt = "n/a" if ss is None else f"{100.0 * ss:.2f} cm"
    if args.mission is not None:
        track = m["phases"].get("track")
        ss_txt = "n/a" if track is None else f"{100.0 * track['mean_err_m']:.2f} cm (track phase)"
        if m["mission"]["failed"]:
            print(f"mission failed: {m['mission']['failed']}", file=sys.stderr)
    print(f"{run.scenario.name} {args.controller} seed={args.seed}: {log.status.value}, "
          f"{'mean' if args.mission is not None else 'steady-state mean'} error {ss_txt}, "
          f"{log.t[-1] if len(log.t) else 0.0:.1f} s "
          f"simulated in {wall:.1f} s wall")
    if log.message:
        print(log.message, file=sys.stderr)
    start, source = ss_source(run.scenario, args.ss_start)
    note = window_note(start, float(m["duration_s"]), source, what="the ss_* metrics are null")
    if note and log.status is ExitStatus.COMPLETED:
        print(note, file=sys.stderr)
    return 0 if log.status is ExitStatus.COMPLETED else 3


OVERLAY_HELP = ("params file overlaid on the scenario, setting only its keys (a quadnn tune "
                "result, params/profiles/tuned_45hz.yaml); repeatable, applied in order")
SS_HELP = ("start of the steady-state window the ss_* metrics average over (s; default: the "
           "scenario's metrics.ss_start, else 30)")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="quadnn", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"%(prog)s {version()}")
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("sim", help="fly one scenario with one controller (no ROS)")
    s.add_argument("--scenario", default="clelia_wind",
                   help=f"scenario name or YAML path (shipped: {', '.join(scenario_names())})")
    s.add_argument("--profile", type=Path, default=None,
                   help="fly a vehicle profile (params/vehicles/*.yaml) as it is: its own "
                        "controller, sim and reference blocks, no scenario overlay")
    s.add_argument("--controller", default="nn", choices=CONTROLLERS)
    s.add_argument("--seed", type=int, default=0, help="wind seed")
    s.add_argument("--duration", type=float, default=None, help="override duration (s)")
    s.add_argument("--json", help="write metrics JSON here")
    s.add_argument("--log", help="write the per-update CSV log here (NED, SI)")
    s.add_argument("--plot", help="write the Fig. 4 plot (PNG) here")
    s.add_argument("--mcap", help="write the flight as a bag with the closed loop's topics "
                                  "(about 100 Hz rows; quadnn plot / metrics read it)")
    s.add_argument("--controller-params", type=Path, default=None,
                   help="controller params file (default params/controller.yaml)")
    s.add_argument("--sim-params", type=Path, default=None,
                   help="sim params file (default params/sim.yaml)")
    s.add_argument("--overlay", type=Path, action="append", default=[], metavar="FILE",
                   help=OVERLAY_HELP)
    s.add_argument("--mission", type=Path, default=None, metavar="FILE",
                   help="fly a mission file from the floor (params/missions/clelia.yaml): "
                        "metrics per flight phase")
    s.add_argument("--fault", action="append", default=[], metavar="KIND:ARGS",
                   help="inject a fault (repeatable): " + "; ".join(
                       f"{k}:{':'.join(v)}" for k, v in KINDS.items())
                   + ". E.g. drops:0.1, blackout:35:0.3, outliers:40:5:1.0, mass:30:1.2, "
                     "motor:20:2:0:0.5 (rotor 0 at 50 %% for 2 s), latency:0.02, jitter:0.003")
    s.add_argument("--ss-start", type=float, default=None, metavar="S", help=SS_HELP)
    s.add_argument("--quiet", action="store_true",
                   help="no progress bar (there is none when stderr is not a terminal)")
    s.set_defaults(func=cmd_sim)
    c = sub.add_parser("compare", help="every controller on the same seeds, in parallel")
    c.add_argument("--scenario", default="clelia_mass")
    c.add_argument("--seeds", type=int, default=5, help="K seeds, from --first-seed (0..K-1)")
    c.add_argument("--first-seed", type=int, default=0,
                   help="first seed (10 with --seeds 5: the held-out seeds 10-14 of quadnn tune)")
    c.add_argument("--overlay", type=Path, action="append", default=[], metavar="FILE",
                   help=OVERLAY_HELP)
    c.add_argument("--controllers", nargs="+", choices=CONTROLLERS, default=None,
                   help="default: all")
    c.add_argument("--duration", type=float, default=None, help="override duration (s)")
    c.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    c.add_argument("--out", help="write the markdown table here")
    c.add_argument("--json", help="write {controller: [metrics per seed]} here")
    c.add_argument("--plot", help="write the overlaid error norms (PNG) here")
    c.add_argument("--ss-start", type=float, default=None, metavar="S", help=SS_HELP)
    c.add_argument("--quiet", action="store_true",
                   help="no progress bar (there is none when stderr is not a terminal)")
    c.set_defaults(func=cmd_compare)
    add_sweep_parser(sub)
    add_tune_parser(sub)
    add_bag_parsers(sub)
    add_vehicle_parser(sub)
    add_calibrate_parser(sub)
    return p


def main(argv: list[str] | None = None, *, player: Any = None) -> int:
    """Run ``quadnn ARGS``; ``player`` publishes a bag over DDS (``quadnn replay BAG``): the ROS
    layer's :func:`quadnn_ros.playback.play_bag`, handed in by its console script."""
    try:
        args = build_parser().parse_args(argv)
        if player is not None:
            args.player = player
        code = int(args.func(args))
        sys.stdout.flush()  # here, not at exit: a closed pipe is handled below
        return code
    except BrokenPipeError:
        return _quiet_broken_pipe()
    except (ConfigError, BagError) as exc:
        print(f"quadnn: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("quadnn: interrupted", file=sys.stderr)
        return 130


def _quiet_broken_pipe() -> int:
    """stdout's reader went away: send the rest to /dev/null (so the interpreter's own flush
    at exit is quiet too) and end as a process killed by SIGPIPE would (128 + 13)."""
    with contextlib.suppress(OSError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    return 128 + int(signal.SIGPIPE)


if __name__ == "__main__":
    sys.exit(main())
