"""The ROS closed loop: controller, sim and recorder as separate processes, then the metrics.

``python -m quadnn_ros.closed_loop --scenario clelia_mass --duration 60 --out DIR`` resolves the
scenario with :mod:`quadnn_tools.params_files` into one params file per node (written into
``DIR``), starts ``controller``, ``recorder`` and ``sim`` (the installed console scripts; ``python
-m quadnn_ros.nodes.X`` without them) on a random ``ROS_DOMAIN_ID`` in 100-200 with localhost
discovery, waits for the sim (lockstep: it ends the run by itself), stops the recorder and the
controller with SIGINT (then SIGTERM, then SIGKILL), reads the bag back and writes:

- ``DIR/flight.mcap``: every quadnn topic (rosbag2-compatible);
- ``DIR/metrics.json``: the keys of ``quadnn sim --json`` computed by :mod:`quadnn_core.metrics`
  from the recorded ground truth and reference, plus ``closed_loop`` (wall time, real-time
  factor, domain, the sim's summary);
- ``DIR/flight.png``: the paper's Fig. 5 (``quadnn plot``) of the recorded flight;
- ``DIR/controller.yaml``, ``sim.yaml``, ``recorder.yaml`` and ``logs/*.log``.

``--mission FILE`` (``make run``: ``params/missions/clelia.yaml``) flies a commanded flight
instead: the vehicle starts at rest on the floor below the scenario's start, the controller
runs its flight phases (``flight: commanded``, the file's ``phases`` as ``phases.*``), and the
mission runner node (:mod:`quadnn_ros.nodes.mission`) sends the steps through the controller's
services over DDS; ``metrics.json`` then holds ``phases`` (per flight phase) and ``mission``
(its outcome), and ``flight.png`` shades the phases.

Ctrl-C (or SIGTERM) at any point stops every child (each runs in its own process group, and
dies with this process via ``PR_SET_PDEATHSIG``); the recorder closes the bag on SIGINT.
Exit codes: 0 completed, 1 the loop failed (a node died or timed out), 2 bad input, 3 the run
diverged or went non-finite, 130 interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import json
import math
import os
import random
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from msg_bridge.interfaces import (
    CONTROLLER_NODE,
    CONTROLLER_OUTPUTS,
    MISSION_NODE,
    RECORDER_NODE,
    SIM_NODE,
    params_key,
)
from quadnn_core.config import ConfigError, specs, to_mapping
from quadnn_core.controllers.nn_config import VehicleModel
from quadnn_core.controllers.registry import CONTROLLERS, make_controller
from quadnn_core.sim import ExitStatus, SimLog
from quadnn_core.trajectories import TRAJECTORIES
from quadnn_tools.params_files import (
    RunConfig,
    deep_merge,
    load_scenario,
    profile_scenario,
    resolve_run,
)

CONTROLLER_TOPICS = tuple(t.name for t in CONTROLLER_OUTPUTS)
NODES = ("controller", "recorder", "sim", "mission")
#: Exit codes of the sim node (quadnn_ros.nodes.sim).
SIM_OK, SIM_NONFINITE = 0, 3
_PR_SET_PDEATHSIG = 1
#: Environment variable: a folder; each node then runs under cProfile and writes NAME.prof there.
PROFILE_ENV = "QUADNN_PROFILE"
#: ``python -c`` running a module under cProfile on CPU time (a loaded machine's wall time
#: would charge the waits for a core to whatever ran when the process lost it).
_PROFILED = """import cProfile, runpy, sys, time
out, mod = sys.argv[1], sys.argv[2]
sys.argv = [mod, *sys.argv[3:]]
prof = cProfile.Profile(time.process_time)
try:
    prof.runcall(runpy.run_module, mod, run_name="__main__")
except SystemExit:
    pass
finally:
    prof.dump_stats(out)
"""


class LoopError(RuntimeError):
    """A node died, refused its parameters or the run timed out."""


# -- params files ------------------------------------------------------------------------------

def _ros_value(spec_kind: str, value: Any) -> Any:
    """A scenario value in rclpy's strict typing (YAML ints where a double is declared)."""
    if spec_kind == "double" and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if spec_kind == "double_array":
        return [float(v) for v in value]
    return value


def reference_params(trajectory: dict[str, Any]) -> dict[str, Any]:
    """The controller's ``reference.*`` block from a scenario's ``trajectory`` block."""
    block = dict(trajectory)
    kind = str(block.pop("type"))
    if kind not in TRAJECTORIES:
        raise ConfigError("trajectory", "type", f"unknown trajectory {kind!r}")
    kinds = {s.key: s.kind for s in specs(TRAJECTORIES[kind])}
    out: dict[str, Any] = {"type": kind}
    for k, v in block.items():
        if k not in kinds:
            raise ConfigError(f"trajectory '{kind}'", k, "unknown parameter")
        out[k] = _ros_value(kinds[k], v)
    return out


def nominal_model(run: RunConfig, controller: str) -> VehicleModel:
    """The controller's believed model (what :func:`simulate` logs ``d`` against)."""
    return make_controller(controller, run.controller_params,
                           source=run.controller_source).model


@dataclass(frozen=True)
class LoopFiles:
    """Where one closed-loop run writes."""

    out: Path
    controller_yaml: Path = field(init=False)
    sim_yaml: Path = field(init=False)
    recorder_yaml: Path = field(init=False)
    bag: Path = field(init=False)
    metrics: Path = field(init=False)
    plot: Path = field(init=False)
    sim_summary: Path = field(init=False)
    logs: Path = field(init=False)

    def __post_init__(self) -> None:
        for name, rel in (("controller_yaml", "controller.yaml"), ("sim_yaml", "sim.yaml"),
                          ("recorder_yaml", "recorder.yaml"), ("bag", "flight.mcap"),
                          ("metrics", "metrics.json"), ("plot", "flight.png"),
                          ("sim_summary", "sim_summary.json"), ("logs", "logs")):
            object.__setattr__(self, name, self.out / rel)


def node_params(run: RunConfig, *, controller: str, seed: int,
                startup: dict[str, Any] | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """The controller's and the sim's parameters for a scenario (merged from params/ and the
    scenario): what flies it, with the controller on the sim's clock."""
    sc = run.scenario
    ctrl = dict(run.controller_params)
    ctrl.update(controller=controller, control_rate=float(run.sim.control_rate),
                use_sim_time=True, reference=reference_params(sc.trajectory),
                # the core runs the estimator with the sim's settings; so must the node
                estimator=to_mapping(run.sim.estimator))
    nominal = nominal_model(run, controller)
    sim = {
        "airframe": to_mapping(run.airframe), "sim": to_mapping(run.sim),
        "mode": "lockstep", "seed": int(seed), "nominal": to_mapping(nominal),
        # the controller and the recorder on /mocap/pose and /clock, the recorder on the truth
        "startup": startup or {"pose_subscribers": 2, "clock_subscribers": 2,
                               "command_publishers": 1, "truth_subscribers": 1},
    }
    return ctrl, sim


def dump_params(path: Path, node: str, params: dict[str, Any], header: str = "") -> None:
    """One ``--params-file``, keyed for ``node`` under any namespace."""
    path.write_text(header + yaml.safe_dump({params_key(node): {"ros__parameters": params}},
                                            sort_keys=False))


def vehicle_names(n: int) -> list[str]:
    """``['']`` for one vehicle (the root namespace), else ``uav1 ... uavN``."""
    if n < 1:
        raise ConfigError("--vehicles", "vehicles", f"{n}: expected at least 1")
    return [""] if n == 1 else [f"uav{k + 1}" for k in range(n)]


def write_params_files(run: RunConfig, files: LoopFiles, *, controller: str, seed: int,
                       frame_margin: float | None = None, mode: str = "lockstep",
                       sim_extra: dict[str, Any] | None = None,
                       vehicles: list[tuple[str, LoopFiles]] | None = None,
                       controller_extra: dict[str, Any] | None = None) -> None:
    """The ``--params-file`` files of the run (merged from params/ and the scenario): the
    sim's in ``files``, a controller's and a recorder's per vehicle (``vehicles``: name and
    folder; default one vehicle in ``files``)."""
    sc = run.scenario
    vehicles = vehicles or [("", files)]
    n = len(vehicles)
    ctrl, sim = node_params(run, controller=controller, seed=seed, startup={
        "pose_subscribers": 2, "clock_subscribers": 2 * n, "command_publishers": 1,
        "truth_subscribers": 1, "timeout": 60.0})
    ctrl = deep_merge(ctrl, controller_extra or {})
    sim["summary_path"] = str(files.sim_summary)
    sim["mode"] = mode
    if n > 1:  # vehicle k draws its noise from seed + k (the sim node's rule)
        sim["vehicles"] = [name for name, _ in vehicles]
    sim.update(sim_extra or {})
    if frame_margin is not None:
        sim["frame_margin"] = float(frame_margin)
    dump_params(files.sim_yaml, SIM_NODE, sim)
    for k, (name, vf) in enumerate(vehicles):
        vf.out.mkdir(parents=True, exist_ok=True)
        # the recorder subscribes to the sim's topics only once the controller's are matched,
        # so the sim, which waits for the recorder's subscriptions, starts with everything
        # recorded ... and once the controller's parameters are in the bag (replay --check)
        run_meta = {"scenario": sc.name, "controller": controller, "seed": int(seed) + k,
                    "duration": float(run.sim.duration), "metrics": dict(sc.metrics),
                    "divergence_error": float(run.sim.divergence_error)}
        if name:
            run_meta["vehicle"] = name
        rec = {"output": str(vf.bag), "wait_for_publishers": list(CONTROLLER_TOPICS),
               "wait_for_parameters": True,
               "metadata": yaml.safe_dump(run_meta, sort_keys=False),
               # receive times on the sim clock, like `ros2 bag record --use-sim-time`: a
               # replay then plays the flight at its own pace, stamps and log times on one base
               "use_sim_time": True}
        dump_params(vf.controller_yaml, CONTROLLER_NODE, ctrl)
        dump_params(vf.recorder_yaml, RECORDER_NODE, rec)


def write_scenario_params(scenario: str, out: Path, *, controller: str = "nn",
                          seed: int = 0, overlays: tuple[Path, ...] = ()) -> list[Path]:
    """``out/controller.yaml`` and ``out/sim.yaml``: complete params files that fly
    ``scenario`` (with ``overlays`` over it) with the nodes started by hand (the README's
    commands)."""
    run = resolve_run(load_scenario(scenario), overlays=overlays)
    ctrl, sim = node_params(run, controller=controller, seed=seed)
    out.mkdir(parents=True, exist_ok=True)
    merged = "".join(f", {p}" for p in overlays)
    flags = "".join(f" --overlay {p}" for p in overlays)
    head = (f"# {scenario}, controller {controller}, seed {seed}: {run.scenario.description}\n"
            f"# (params/ merged with params/scenarios/{scenario}.yaml{merged}), written by\n"
            f"#   python -m quadnn_ros.closed_loop --scenario {scenario}{flags} "
            f"--write-params DIR\n")
    paths = [out / "controller.yaml", out / "sim.yaml"]
    dump_params(paths[0], CONTROLLER_NODE, ctrl,
                head + "# use_sim_time: the sim (lockstep or realtime) publishes /clock.\n")
    dump_params(paths[1], SIM_NODE, sim, head + "# startup: waits for the controller and a "
                "recorder (2 pose and clock subscriptions, 1 ground-truth).\n")
    return paths


# -- processes ---------------------------------------------------------------------------------

def node_command(name: str, params_file: Path, namespace: str = "") -> list[str]:
    """The installed console script next to this interpreter, else ``python -m``; under
    ``namespace`` (``''``: the root)."""
    exe = Path(sys.executable).parent / name
    head = [str(exe)] if exe.is_file() and os.access(exe, os.X_OK) else \
        [sys.executable, "-m", f"quadnn_ros.nodes.{name}"]
    prof = os.environ.get(PROFILE_ENV)
    if prof:  # each node under cProfile (bench/bench_lockstep.py --profile)
        out = Path(prof) / f"{name}{'_' + namespace if namespace else ''}.prof"
        head = [sys.executable, "-c", _PROFILED, str(out), f"quadnn_ros.nodes.{name}"]
    ns = ["-r", f"__ns:=/{namespace}"] if namespace else []
    return [*head, "--ros-args", *ns, "--params-file", str(params_file)]


def ros_env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    return env


def _child_setup() -> None:
    """In the child before exec: own process group, default SIGINT, die with the parent."""
    os.setpgid(0, 0)
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


class Children:
    """The node processes of one run; :meth:`stop_all` leaves none behind."""

    def __init__(self, env: dict[str, str], logs: Path) -> None:
        self.env, self.logs = env, logs
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self._logs: list[Any] = []

    def start(self, name: str, params_file: Path, namespace: str = "") -> subprocess.Popen[bytes]:
        """Start node ``name`` (under ``namespace``); known as ``name`` or ``name_NS``."""
        self.logs.mkdir(parents=True, exist_ok=True)
        key = f"{name}_{namespace}" if namespace else name
        log = (self.logs / f"{key}.log").open("wb")
        self._logs.append(log)
        proc = subprocess.Popen(node_command(name, params_file, namespace), env=self.env,
                                stdout=log,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                preexec_fn=_child_setup)  # no threads in this process
        self.procs[key] = proc
        return proc

    def stop(self, names: tuple[str, ...], *, grace: float = 10.0) -> None:
        """SIGINT, then SIGTERM, then SIGKILL (to the whole process group), with timeouts."""
        for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, 3.0),
                          (signal.SIGKILL, 3.0)):
            alive = [n for n in names if n in self.procs and self.procs[n].poll() is None]
            if not alive:
                break
            for n in alive:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(self.procs[n].pid, sig)
            deadline = time.monotonic() + wait
            for n in alive:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    self.procs[n].wait(timeout=max(0.0, deadline - time.monotonic()))

    def stop_all(self) -> None:
        # sim first (no new data), controllers next, recorders last (they drain their queues)
        self.stop(tuple(n for n in self.procs if not n.startswith("recorder")), grace=5.0)
        self.stop(tuple(n for n in self.procs if n.startswith("recorder")), grace=10.0)
        for p in self.procs.values():  # sweep the groups for anything a node left behind
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(p.pid, signal.SIGKILL)
        for f in self._logs:
            f.close()
        self._logs.clear()

    def log_tail(self, name: str, n: int = 5) -> str:
        p = self.logs / f"{name}.log"
        lines = p.read_text(errors="replace").strip().splitlines() if p.exists() else []
        return " | ".join(lines[-n:])


@contextlib.contextmanager
def _terminate_as_interrupt() -> Iterator[None]:
    """SIGTERM to this process -> KeyboardInterrupt, so the same cleanup runs."""
    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


# -- reading the bag back ----------------------------------------------------------------------

def read_flight(bag: Path) -> tuple[SimLog, dict[str, int]]:
    """The run as a :class:`SimLog` (NED) from the recorded bag, and the message count per
    topic (:func:`quadnn_tools.flight_bag.read_flight`: one row per command with ground truth)."""
    from quadnn_tools.flight_bag import read_flight as read

    return read(bag)


def plot_flight(log: SimLog, path: Path, *, title: str = "", ss_start: float = 30.0) -> None:
    """The paper's Fig. 5 of the run (:func:`quadnn_tools.flight_bag.plot_fig5`)."""
    from quadnn_tools.flight_bag import plot_fig5

    plot_fig5(log, path, title=title, ss_start=ss_start)


# -- the run -----------------------------------------------------------------------------------

def flight_metrics(log: SimLog, run: RunConfig, sim_summary: dict[str, Any], *,
                   ss_start: float | None = None) -> dict[str, Any]:
    """``quadnn sim --json``'s metrics of a recorded flight."""
    from quadnn_core.metrics import metrics_of

    sm = dict(run.scenario.metrics)
    if ss_start is not None:
        sm["ss_start"] = float(ss_start)
    if sim_summary.get("status") == "nonfinite":
        log.status = ExitStatus.NONFINITE
    elif len(log.t) and float(log.error_norm.max()) > run.sim.divergence_error:
        log.status = ExitStatus.DIVERGED
    m = metrics_of(log, sm)
    # the sim counts the ticks after which a rotor was clipped
    m["saturation_time_s"] = float(sim_summary.get("saturation_time_s", math.nan))
    return m


def free_udp_port() -> int:
    """A UDP port on loopback that nothing holds now (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def run_closed_loop(scenario: str, out_dir: Path | str, *, duration: float | None = None,
                    seed: int = 0, controller: str = "nn", ss_start: float | None = None,
                    timeout: float | None = None, domain: int | None = None,
                    frame_margin: float | None = None, mode: str = "lockstep",
                    sim_extra: dict[str, Any] | None = None,
                    vehicles: int = 1, profile: Path | None = None,
                    output: str = "wrench",
                    controller_extra: dict[str, Any] | None = None,
                    mission: Path | None = None,
                    overlays: tuple[Path, ...] = ()) -> dict[str, Any]:
    """Fly ``scenario`` through the ROS nodes; returns the metrics (also written).

    ``mode``: the sim's (``lockstep`` | ``realtime``); ``sim_extra``: more sim parameters
    (nested, e.g. ``{"stall": {"at": 10.0, "duration": 1.0}}``, ``{"uav1": {"faults":
    [...]}}``). ``vehicles`` > 1: one sim flies ``uav1 ... uavN`` (seed + k), each with its
    controller and recorder under ``/uavK``; each vehicle's files go to ``out_dir/uavK`` and
    the result is ``{"vehicles": {name: metrics}, "closed_loop": ...}``.

    ``profile``: fly a vehicle profile (params/vehicles/*.yaml) as it is (``scenario`` is then
    ignored). ``output``: the controller's output (:data:`quadnn_ros.outputs.OUTPUTS`); a PX4
    output flies against the sim's PX4 test double (``input: px4``, handed over armed in
    offboard), which needs ``profile``. ``controller_extra``: more controller parameters
    (nested, applied last). ``overlays``: params files over the scenario or profile, as
    ``quadnn sim --overlay`` applies them (:func:`quadnn_tools.params_files.resolve_run`).

    Raises :class:`ConfigError` for bad input, :class:`LoopError` when the loop fails, and
    lets ``KeyboardInterrupt`` through after every child is gone.
    """
    if controller not in CONTROLLERS:
        raise ConfigError("", "controller", f"unknown controller {controller!r}")
    overrides: dict[str, Any] = {} if duration is None else {"duration": float(duration)}
    if profile is not None:
        sc = profile_scenario(Path(profile))
        base = resolve_run(sc, controller_file=Path(profile), sim_file=Path(profile),
                           overlays=overlays)
    else:
        sc = load_scenario(scenario)
        base = resolve_run(sc, overlays=overlays)
    if mission is not None:  # at rest on the floor below the scenario's start
        x, y, _z = base.sim.initial_position
        overrides.update(initial_position=[x, y, 0.0], initial_velocity=[0.0, 0.0, 0.0])
    if profile is not None:
        run = resolve_run(sc, controller_file=Path(profile), sim_file=Path(profile),
                          sim_overrides=overrides, overlays=overlays)
    else:
        run = resolve_run(sc, sim_overrides=overrides, overlays=overlays)
    sim_extra, controller_extra = dict(sim_extra or {}), dict(controller_extra or {})
    if output != "wrench":
        if profile is None:
            raise ConfigError("", "profile", f"output {output!r} needs a vehicle profile")
        controller_extra = {"output": output, "vehicle_profile": str(Path(profile).resolve()),
                            **controller_extra}
        if output.startswith("px4_"):
            sim_extra = {"input": "px4", "px4": {"profile": str(Path(profile).resolve())},
                         **sim_extra}
        elif output in ("mavlink_rates", "crazyflie_rates"):
            # the UDP test double listens on a free loopback port, the output sends there
            port = free_udp_port()
            kind = output.removesuffix("_rates")
            sim_extra = {"input": kind, "udp_double": {"profile": str(Path(profile).resolve()),
                                                       "port": port}, **sim_extra}
            link = ({"mavlink": {"url": f"udpout:127.0.0.1:{port}"}} if kind == "mavlink"
                    else {"crazyflie": {"uri": f"udp://127.0.0.1:{port}"}})
            controller_extra = {**link, **controller_extra}
    files = LoopFiles(Path(out_dir))
    fleet = [(name, LoopFiles(files.out / name) if name else files)
             for name in vehicle_names(vehicles)]
    files.out.mkdir(parents=True, exist_ok=True)
    for _name, vf in fleet:
        for p in (vf.bag, vf.metrics, vf.plot):
            p.unlink(missing_ok=True)
    files.sim_summary.unlink(missing_ok=True)
    write_params_files(run, files, controller=controller, seed=seed, frame_margin=frame_margin,
                       mode=mode, sim_extra=sim_extra, vehicles=fleet,
                       controller_extra=controller_extra)
    if mission is not None:
        _mission_params(files, fleet, mission)
    domain = random.SystemRandom().randint(100, 200) if domain is None else domain
    limit = timeout if timeout is not None else 120.0 + 2.0 * run.sim.duration * len(fleet)
    kids = Children(ros_env(domain), files.logs)
    t0 = time.monotonic()
    with _terminate_as_interrupt():
        try:
            for name, vf in fleet:
                kids.start("controller", vf.controller_yaml, name)
                kids.start("recorder", vf.recorder_yaml, name)
                if mission is not None:
                    kids.start("mission", vf.out / MISSION_YAML, name)
            sim = kids.start("sim", files.sim_yaml)
            peers = [n for n in kids.procs if n != "sim"]
            deadline = t0 + limit
            while sim.poll() is None:
                for name in peers:
                    if name.startswith("mission") and kids.procs[name].poll() in (0, 1):
                        continue  # done or failed: its summary says which
                    if kids.procs[name].poll() is not None:
                        raise LoopError(f"{name} exited with {kids.procs[name].returncode}: "
                                        f"{kids.log_tail(name)}")
                if time.monotonic() > deadline:
                    raise LoopError(f"the run did not finish within {limit:.0f} s wall")
                with contextlib.suppress(subprocess.TimeoutExpired):
                    sim.wait(timeout=0.1)
            wall = time.monotonic() - t0
            rc = sim.returncode
        finally:
            kids.stop_all()
    if rc not in (SIM_OK, SIM_NONFINITE):
        raise LoopError(f"sim exited with {rc}: {kids.log_tail('sim')}")
    for name in kids.procs:
        if name.startswith("recorder") and kids.procs[name].returncode != 0:
            raise LoopError(f"{name} exited with {kids.procs[name].returncode}: "
                            f"{kids.log_tail(name)}")
    summary = json.loads(files.sim_summary.read_text()) if files.sim_summary.exists() else {}
    loop = {"domain_id": domain, "wall_time_s": wall,
            "real_time_factor": run.sim.duration / wall,
            "sim_loop_wall_time_s": float(summary.get("wall_time_s", math.nan)),
            "sim_loop_real_time_factor": summary.get("real_time_factor"), "sim": summary}
    out: dict[str, Any] = {}
    for k, (name, vf) in enumerate(fleet):
        log, counts = read_flight(vf.bag)
        log.controller = controller
        log.meta.update(scenario=sc.name, seed=seed + k, controller=controller)
        m = flight_metrics(log, run, {**summary, **summary.get("vehicles", {}).get(name, {})},
                           ss_start=ss_start)
        m["wall_time_s"] = wall
        if mission is not None:
            m.update(_mission_metrics(log, vf))
        m["closed_loop"] = {**loop, "rows": len(log.t), "message_counts": counts}
        vf.metrics.write_text(json.dumps(m, indent=2) + "\n")
        who = f"{name}, " if name else ""
        plot_flight(log, vf.plot, ss_start=float(m["ss_start_s"]),
                    title=f"{sc.name} / {controller} / {who}seed {seed + k}: ROS closed loop "
                          f"({run.sim.duration:g} s in {wall:.1f} s wall)")
        out[name] = m
    if len(fleet) == 1:
        return out[""]
    return {"vehicles": out, "closed_loop": loop}


MISSION_YAML, MISSION_SUMMARY = "mission.yaml", "mission_summary.json"


def _mission_params(files: LoopFiles, fleet: list[tuple[str, LoopFiles]], mission: Path) -> None:
    """A commanded flight: the controllers' flight phases (the mission file's ``phases`` as
    ``phases.*``), one more ``/clock`` reader for the sim to wait for per vehicle, and the
    mission runners' params files."""
    from quadnn_core.config import to_mapping
    from quadnn_tools.cli import load_mission

    _steps, phases = load_mission(mission)  # checked here: a bad file stops before any node
    for _name, vf in fleet:
        doc = yaml.safe_load(vf.controller_yaml.read_text())
        params = doc[params_key(CONTROLLER_NODE)]["ros__parameters"]
        params.update(flight="commanded", phases={k: _ros_value("double_array" if isinstance(
            v, list | tuple) else "double", v) for k, v in to_mapping(phases).items()})
        dump_params(vf.controller_yaml, CONTROLLER_NODE, params)
        (vf.out / MISSION_SUMMARY).unlink(missing_ok=True)
        dump_params(vf.out / MISSION_YAML, MISSION_NODE, {
            "mission": str(Path(mission).resolve()), "use_sim_time": True,
            "summary_path": str(vf.out / MISSION_SUMMARY)})
    doc = yaml.safe_load(files.sim_yaml.read_text())
    sim = doc[params_key(SIM_NODE)]["ros__parameters"]
    sim["startup"]["clock_subscribers"] += len(fleet)
    dump_params(files.sim_yaml, SIM_NODE, sim)


def _mission_metrics(log: SimLog, vf: LoopFiles) -> dict[str, Any]:
    """The metrics per flight phase and the mission runner's outcome."""
    from quadnn_core.metrics import phase_metrics

    path = vf.out / MISSION_SUMMARY
    outcome = json.loads(path.read_text()) if path.exists() else {
        "done": False, "failed": "the mission runner left no summary", "log": []}
    return {"phases": phase_metrics(log), "mission": outcome}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m quadnn_ros.closed_loop",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="clelia_mass", help="scenario name or YAML path")
    p.add_argument("--controller", default="nn", choices=CONTROLLERS)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=None, help="override duration (s)")
    p.add_argument("--out", type=Path, default=Path("out/closed_loop"), help="output folder")
    p.add_argument("--ss-start", type=float, default=None,
                   help="start of the steady-state window (s; default: the scenario's, or 30)")
    p.add_argument("--timeout", type=float, default=None, help="wall-time limit (s)")
    p.add_argument("--frame-margin", type=float, default=None,
                   help="sim frame_margin (wall s between a tick's last frame and its clock)")
    p.add_argument("--domain", type=int, default=None,
                   help="ROS_DOMAIN_ID (default: random in 100-200)")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                   help="the sim's mode (realtime: paced by the wall clock)")
    p.add_argument("--profile", type=Path, default=None,
                   help="fly a vehicle profile (params/vehicles/*.yaml) instead of --scenario")
    p.add_argument("--output", default="wrench",
                   help="the controller's output (wrench, px4_rates, px4_thrust_torque, "
                        "mavlink_rates, crazyflie_rates; a stack output flies against the "
                        "sim's test double of that stack and needs --profile)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a controller parameter (dotted key, YAML value), e.g. "
                        "control_rate=100.0; repeatable")
    p.add_argument("--overlay", type=Path, action="append", default=[], metavar="FILE",
                   help="params file overlaid on the scenario or profile, setting only its keys "
                        "(params/profiles/*.yaml); repeatable, applied in order")
    p.add_argument("--vehicles", type=int, default=1,
                   help="fly this many vehicles (uav1 ... uavN, seed + k) with one sim, each "
                        "with its own controller and recorder under /uavK")
    p.add_argument("--mission", type=Path, default=None, metavar="FILE",
                   help="fly a mission file from the floor through the controller's services "
                        "(params/missions/clelia.yaml): metrics per flight phase")
    p.add_argument("--write-params", type=Path, default=None, metavar="DIR",
                   help="only write DIR/controller.yaml and DIR/sim.yaml for the scenario "
                        "(complete params files for nodes started by hand) and exit")
    return p


def parse_sets(items: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` items (dotted keys, YAML values) -> a nested mapping."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ConfigError("--set", item, "expected KEY=VALUE")
        node = out
        *head, last = key.split(".")
        for part in head:
            node = node.setdefault(part, {})
        node[last] = yaml.safe_load(text)
    return out


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.write_params is not None:
        try:
            for path in write_scenario_params(args.scenario, args.write_params,
                                              controller=args.controller, seed=args.seed,
                                              overlays=tuple(args.overlay)):
                print(path)
        except ConfigError as exc:
            print(f"closed_loop: error: {exc}", file=sys.stderr)
            return 2
        return 0
    try:
        m = run_closed_loop(args.scenario, args.out, duration=args.duration, seed=args.seed,
                            controller=args.controller, ss_start=args.ss_start,
                            timeout=args.timeout, domain=args.domain,
                            frame_margin=args.frame_margin, mode=args.mode,
                            vehicles=args.vehicles, profile=args.profile, output=args.output,
                            controller_extra=parse_sets(args.set), mission=args.mission,
                            overlays=tuple(args.overlay))
    except ConfigError as exc:
        print(f"closed_loop: error: {exc}", file=sys.stderr)
        return 2
    except LoopError as exc:
        print(f"closed_loop: failed: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("closed_loop: interrupted; every node stopped", file=sys.stderr)
        return 130
    fleet = m["vehicles"] if "vehicles" in m else {"": m}
    cl = m["closed_loop"]
    if len(fleet) == 1:
        print(json.dumps({k: v for k, v in m.items() if k != "closed_loop"}, indent=2))
    for k, (name, vm) in enumerate(fleet.items()):
        ss = vm["ss_mean_err_m"]
        who = f" {name}" if name else ""
        flown = args.profile.stem if args.profile is not None else args.scenario
        if "mission" not in vm:
            print(f"{flown} {args.controller}{who} seed={args.seed + k}: "
                  f"{vm['status']}, steady-state mean error "
                  f"{'n/a' if ss is None else f'{100.0 * ss:.2f} cm'} "
                  f"(t >= {vm['ss_start_s']:g} s)")
        else:  # the landing's error is by design and the floor's is none: the track phase's
            track = vm["phases"].get("track")
            err = "n/a" if track is None else f"{100.0 * track['mean_err_m']:.2f} cm"
            print(f"{flown} {args.controller}{who} seed={args.seed + k}: "
                  f"{vm['status']}, mean error {err} (track phase)")
            ms = vm["mission"]
            print(f"mission {'done' if ms['done'] else 'FAILED: ' + str(ms['failed'])}; "
                  + ", ".join(f"{ph} {pm['duration_s']:.1f} s mean {100 * pm['mean_err_m']:.2f}"
                              f" cm" for ph, pm in vm["phases"].items()))
        files = LoopFiles(args.out / name) if name else LoopFiles(args.out)
        for p in (files.metrics, files.bag, files.plot):
            print(p)
    print(f"{next(iter(fleet.values()))['duration_s'] + 0.0:.1f} s flown in "
          f"{cl['wall_time_s']:.1f} s wall, x{cl['real_time_factor']:.2f} real time (sim loop "
          f"alone x{cl['sim_loop_real_time_factor'] or math.nan:.2f})")
    done = all(vm["status"] == ExitStatus.COMPLETED.value
               and vm.get("mission", {"done": True})["done"] for vm in fleet.values())
    return 0 if done else 3


if __name__ == "__main__":
    sys.exit(main())
