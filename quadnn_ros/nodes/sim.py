"""The ``quadnn_sim`` node: the vehicle side of the closed loop, and the ROS clock.

It steps the same :class:`~quadnn_core.sim.session.VehicleSession` (airframe + flight board +
mocap sensor) that :func:`quadnn_core.sim.simulate` drives, and publishes what the session
returns: mocap frames on ``/mocap/pose`` (``PoseStamped``, sensor-data QoS, stamped with the
capture time) at the times they become available, the true state on ``/sim/ground_truth``
(``nav_msgs/Odometry``) and the true lumped disturbance ``d`` of eq. (8) w.r.t. the
``nominal.*`` model on ``/sim/disturbance`` (``Vector3Stamped``, ENU) at the control ticks, and
``rosgraph_msgs/Clock`` on ``/clock``. It holds the latest ``/cmd/wrench``. Names, types and QoS
are those of :mod:`msg_bridge.interfaces`.

Modes (``mode``):

- ``lockstep`` (default): before ``t = 0`` the node waits for matched endpoints
  (``startup.*``) and lets discovery settle. Then, for each control tick
  ``t_k = k / sim.control_rate``, the session is advanced frame by frame to ``t_k`` (each
  available frame is published; the clock stays at ``t_{k-1}``: one ``/clock`` per tick is
  all a controller's timer needs, and each message wakes every peer), the ground truth is
  published and, ``frame_margin`` wall seconds after the last frame, ``/clock = t_k``; the
  node then waits on its command subscriptions alone (the wrench or the PX4 double's topics;
  at most ``command_timeout`` s of wall time, resending ``/clock = t_k`` every
  ``clock_republish`` s, then it fails; a full executor cycle serves its services once a
  second; a UDP double's inputs are served by the executor throughout) until a command
  stamped ``>= t_k - 1e-6`` arrives,
  holds it from ``t_k`` on and publishes ``d(t_k)``. The controller's first timer tick is
  ``t_1`` (an rclpy timer fires one period after its creation): until its first command the
  vehicle holds the hover thrust of the true airframe (zero thrust when it starts on the
  floor), and a tick it does not answer within
  ``startup.first_command_timeout`` is skipped (counted; more than
  ``startup.max_unanswered_ticks`` fail the run). The clock never steps by more than one
  control period. The node exits 0 after ``sim.duration``. Every output is a function of the
  seed and the commands, so the loop is deterministic when the controller's command is a
  function of the frames stamped up to ``t_k`` (see ``frame_margin`` for rclpy's executor).
- ``realtime``: paced by the wall clock (the sim is the clock source: the other nodes run
  with ``use_sim_time``). From event to event (frames, control ticks, at most
  ``realtime_chunk`` apart) it serves what arrives until the wall clock reaches the event,
  then advances to it and publishes its frames, truth and ``/clock``. A command is applied at
  the sim time of its arrival (the session is advanced to it first). When late the node does
  not wait but still takes what arrived at every event, and catches up. It measures its lag
  behind the wall clock and its real-time factor (``sim/status`` at 2 Hz, and the summary),
  and warns once per episode of lag beyond ``max_lag``. ``stall.*`` pauses it once on purpose
  (a test aid).

Vehicles: ``vehicles: ['']`` (default) flies one vehicle on the node's own topics;
``vehicles: [uav1, uav2]`` flies one per name on ``uav1/mocap/pose``, ``uav1/cmd/wrench``, ...
(each its own controller, under ``-r __ns:=/uav1``), on one ``/clock``; lockstep waits for
every vehicle's command. Each takes ``airframe.*``, ``sim.*``, ``nominal.*`` and ``faults``,
overridable per vehicle as ``uav1.sim.initial_position``, ``uav1.faults`` ...; vehicle ``k``
(0-based) draws its noise from ``seed + k``. ``sim.duration`` and ``sim.control_rate`` are
the node's. Every vehicle whose controller publishes a reference stops the run when its
position error exceeds ``sim.divergence_error`` (exit 3), in both modes.

Input (``input``): ``wrench`` (default) holds the latest ``/cmd/wrench``; ``px4`` runs the PX4
test double instead (:mod:`quadnn_ros.stack_doubles.px4`, parameters ``px4.*``, one vehicle):
PX4's ``/fmu/in`` offboard setpoints and commands over px4_msgs with PX4's QoS become the held
command and the board's rate loop, ``VehicleCommandAck`` and ``VehicleStatus`` answer
(docs/flying.md section 3). Lockstep matches a setpoint to its tick by its ``timestamp``; a
PX4 controller that stops streaming is waited for once (``command_timeout``), then the run goes
on without it and the double's offboard watchdog decides.

Exit codes: 0 completed, 1 protocol failure (nobody matched, or a command timed out), 2 bad
parameters (one stderr line naming the parameter), 3 non-finite state or command, or a
diverged vehicle, 130 interrupted. Frames: NED/FRD inside, ENU/FLU on the wire (:mod:`msg_bridge`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, Vector3Stamped, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rosgraph_msgs.msg import Clock

from msg_bridge.interfaces import (
    BODY,
    CLOCK,
    DISTURBANCE,
    GROUND_TRUTH,
    POSE,
    REFERENCE,
    SIM_NODE,
    SIM_STATUS,
    WORLD,
    WRENCH,
    params_key,
)
from msg_bridge.messages import (
    odometry_to_msg,
    pose_from_msg,
    pose_to_msg,
    time_msg,
    vector_to_msg,
    wrench_from_msg,
)
from quadnn_core.airframe import Airframe, AirframeParams
from quadnn_core.config import ConfigError, flatten, param, to_mapping
from quadnn_core.control.loop import fmt
from quadnn_core.controllers.nn_config import VehicleModel
from quadnn_core.faults import FaultSchedule
from quadnn_core.sensing import MocapSensor
from quadnn_core.sim import SimConfig, lumped_disturbance
from quadnn_core.sim.session import TIME_TOL, VehicleSession
from quadnn_core.types import Command
from quadnn_ros.qos import profile
from quadnn_ros.ros_params import (
    check_params_files,
    declare_config,
    read_config,
    unknown_overrides,
    usage_requested,
)
from quadnn_ros.stack_doubles.px4 import Px4Double, Px4DoubleParams
from quadnn_ros.waiting import SubscriptionWaiter, take

NODE_NAME = SIM_NODE
#: A command answers tick ``t_k`` when its stamp is at least ``t_k - STAMP_TOL`` (s): stamps
#: are whole nanoseconds and an rclpy timer's period is ``1 / rate`` truncated to a nanosecond.
STAMP_TOL = 1e-6

EXIT_OK, EXIT_PROTOCOL, EXIT_CONFIG, EXIT_NONFINITE, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
#: Wall period of ``sim/status``, s.
STATUS_PERIOD = 0.5
#: Lockstep: wall period of a full executor cycle (services); the commands are taken directly.
SPIN_PERIOD = 1.0
#: A name of ``vehicles``: a ROS name token.
VEHICLE_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*")


@dataclass(frozen=True)
class SimTopics:
    """Topic and frame names of the sim node."""

    pose: str = param(POSE.name, doc="PoseStamped out: mocap frames (sensor-data QoS)")
    command: str = param(WRENCH.name, doc="WrenchStamped in: the controller's command (FLU)")
    ground_truth: str = param(GROUND_TRUTH.name, doc="nav_msgs/Odometry out: true state")
    disturbance: str = param(DISTURBANCE.name,
                             doc="Vector3Stamped out: true lumped disturbance d (ENU)")
    reference: str = param(REFERENCE.name,
                           doc="PoseStamped in: the controller's reference (divergence check)")
    world_frame: str = param(WORLD, doc="frame_id of poses (ENU world)")
    body_frame: str = param(BODY, doc="child_frame_id of the ground truth (FLU body)")


@dataclass(frozen=True)
class StartupParams:
    """What the node waits for before the first tick (matched endpoints, not sleeps)."""

    timeout: float = param(30.0, unit="s", lo=0.0, lo_open=True,
                           doc="wall time allowed for the endpoints below to match")
    pose_subscribers: int = param(1, lo=0, doc=f"matched {POSE.name} subscriptions to wait for")
    clock_subscribers: int = param(1, lo=0, doc=f"matched {CLOCK.name} subscriptions to wait for")
    command_publishers: int = param(1, lo=0,
                                    doc=f"matched {WRENCH.name} publishers to wait for")
    truth_subscribers: int = param(
        0, lo=0, doc="matched subscriptions to wait for on each of ground_truth and disturbance "
                     "(a recorder)")
    settle: float = param(
        0.5, unit="s", lo=0.0,
        doc="keep spinning this long after every count matched: a match is seen from this "
            "side only, and the remote reader may match our writer a moment later (frames "
            "sent before that are dropped)")
    first_command_timeout: float = param(
        0.5, unit="s", lo=0.0, lo_open=True,
        doc="lockstep, before the first command: wall time to wait at a tick before going on "
            "with the hand-over hover thrust (a controller without a pose yet cannot answer)")
    max_unanswered_ticks: int = param(
        45, lo=0, doc="ticks without a first command before the run fails")


@dataclass(frozen=True)
class StallParams:
    """A test aid: pause the realtime loop once, as a machine that stalls would."""

    at: float = param(-1.0, unit="s", doc="sim time of the pause (< 0: never)")
    duration: float = param(0.0, unit="s, wall", lo=0.0, doc="length of the pause")


@dataclass(frozen=True)
class UdpDoubleParams:
    """The MAVLink / Crazyflie test double's parameters (``udp_double.*`` of the sim node)."""

    profile: str = param("", doc="vehicle profile (stack px4 for mavlink, crazyflie for "
                                 "crazyflie) whose law gives the rate-loop gains")
    host: str = param("127.0.0.1", doc="address the double listens on")
    port: int = param(14540, lo=1, hi=65535,
                      doc="UDP port the double listens on (the controller's mavlink.url / "
                          "crazyflie.uri points here)")


@dataclass(frozen=True)
class SimNodeConfig:
    """Node-level parameters of ``quadnn_sim`` (the physics are ``airframe.*`` and ``sim.*``)."""

    mode: str = param("lockstep", choices=("lockstep", "realtime"),
                      doc="lockstep: wait for the controller's answer at every control tick; "
                          "realtime: advance with the wall clock")
    seed: int = param(0, lo=0, doc="seed of the run's numpy Generator (wind, mocap noise)")
    command_timeout: float = param(
        2.0, unit="s", lo=0.0, lo_open=True,
        doc="lockstep: wall time to wait for the command of a tick before failing")
    clock_republish: float = param(
        0.25, unit="s", lo=0.0, lo_open=True,
        doc=f"lockstep: resend {CLOCK.name} = t_k at this wall period while waiting (a "
            "best-effort clock subscription may drop a sample; the same time again is not a "
            "jump)")
    frame_margin: float = param(
        0.002, unit="s", lo=0.0,
        doc="lockstep: wall time between the last frame of a tick and its /clock. rclpy's "
            "SingleThreadedExecutor takes one sample per subscription per wait and runs ready "
            "timers first, so a controller still holding two queued frames when the tick's "
            "clock lands computes without the last one; 0 is exact for a controller that "
            "drains its pose queue in the tick")
    realtime_chunk: float = param(0.01, unit="s", lo=0.0, lo_open=True,
                                  doc=f"realtime: longest sim-time step between two "
                                      f"{CLOCK.name} messages (frames and control ticks send "
                                      "one too)")
    max_lag: float = param(0.25, unit="s", lo=0.0, lo_open=True,
                           doc="realtime: warn (once per episode) when the sim is this far "
                               "behind the wall clock; the episode ends below half of it")
    vehicles: tuple[str, ...] = param(
        ("",), doc="one vehicle per name, on NAME/<topic> ('' = one vehicle on the node's own "
                   "topics); per-vehicle parameters NAME.airframe.*, NAME.sim.*, "
                   "NAME.nominal.*, NAME.faults")
    faults: tuple[str, ...] = param(
        ("",), doc="faults as quadnn sim --fault KIND:ARGS, e.g. blackout:10:2 ('' = none)")
    summary_path: str = param("", doc="write a JSON run summary here at exit ('' = none)")
    input: str = param("wrench", choices=("wrench", "px4", "mavlink", "crazyflie"),
                       doc="wrench: the controller's WrenchStamped (SI); px4: the PX4 test "
                           "double takes px4_msgs offboard setpoints (px4.*; one vehicle); "
                           "mavlink / crazyflie: the MAVLink autopilot / Crazyflie firmware "
                           "test double on UDP (udp_double.*; one vehicle, lockstep)")
    px4: Px4DoubleParams = dataclasses.field(default_factory=Px4DoubleParams)
    udp_double: UdpDoubleParams = dataclasses.field(default_factory=UdpDoubleParams)
    topics: SimTopics = dataclasses.field(default_factory=SimTopics)
    startup: StartupParams = dataclasses.field(default_factory=StartupParams)
    stall: StallParams = dataclasses.field(default_factory=StallParams)


@dataclass(frozen=True)
class VehicleSetup:
    """One vehicle's physics, sensing, believed model and faults."""

    name: str  # '' = the node's own topics
    airframe: AirframeParams
    sim: SimConfig
    nominal: VehicleModel
    faults: FaultSchedule


@dataclass(frozen=True)
class SimSetup:
    """Everything the node needs, validated."""

    node: SimNodeConfig
    airframe: AirframeParams
    sim: SimConfig
    nominal: VehicleModel
    vehicles: tuple[VehicleSetup, ...] = ()


class ProtocolError(RuntimeError):
    """The other side of the loop did not show up or did not answer in time."""


def validate(setup: SimSetup | VehicleSetup, source: str) -> None:
    """Refuse settings the ROS loop cannot run (the in-process simulator can)."""
    if setup.sim.sensing != "mocap":
        raise ConfigError(source, "sim.sensing",
                          f"'{setup.sim.sensing}' hands the true state to an in-process "
                          "controller; the ROS loop always runs the mocap path (set 'mocap')")
    rate = setup.sim.control_rate
    if rate == 0.0:
        raise ConfigError(source, "sim.control_rate",
                          "0 (every integrator step) has no ROS equivalent; give the rate of "
                          "the controller's timer in Hz")
    if 1.0 / rate < setup.airframe.dt * (1.0 - 1e-9):
        raise ConfigError(source, "sim.control_rate",
                          f"{rate} Hz is faster than the integrator "
                          f"({setup.airframe.integrator_rate} Hz)")


def vehicle_names(names: tuple[str, ...], source: str) -> tuple[str, ...]:
    """The ``vehicles`` parameter checked: ``('',)`` or distinct ROS name tokens."""
    if names == ("",):
        return names
    for n in names:
        if not VEHICLE_NAME.fullmatch(n):
            raise ConfigError(source, "vehicles", f"{n!r} is not a ROS name token (letters, "
                                                  "digits, '_'; a letter first)")
    if len(set(names)) != len(names):
        raise ConfigError(source, "vehicles", f"{list(names)} names a vehicle twice")
    return names


def parse_faults(texts: tuple[str, ...], source: str, key: str) -> FaultSchedule:
    try:
        return FaultSchedule.parse([t for t in texts if t])
    except ConfigError as exc:
        raise ConfigError(source, key, exc.message) from None


class Vehicle:
    """One simulated vehicle: its session and its topics (``name/...``, or the node's own)."""

    def __init__(self, node: Any, setup: VehicleSetup, topics: SimTopics, seed: int,
                 px4: Px4DoubleParams | None = None,
                 udp: tuple[str, UdpDoubleParams] | None = None) -> None:
        self.setup = setup
        self.name = setup.name
        sim = setup.sim
        self.airframe = Airframe(setup.airframe)
        self.session = VehicleSession(
            self.airframe,
            self.airframe.initial_state(np.array(sim.initial_position),
                                        v0=np.array(sim.initial_velocity)),
            np.random.default_rng(seed), MocapSensor(setup.faults.mocap_params(sim.mocap)),
            setup.faults)
        # Before the controller's first tick (t_1) the vehicle is handed over in hover, or at
        # rest with the rotors off when it starts on the floor (NED z >= 0: a commanded flight,
        # as simulate() starts one; hover thrust there would float it in ground effect).
        on_floor = float(sim.initial_position[2]) >= 0.0
        self.session.set_command(Command(0.0 if on_floor else setup.airframe.hover_thrust,
                                         np.zeros(3)))

        def rel(topic: str) -> str:
            return f"{self.name}/{topic}" if self.name and not topic.startswith("/") else topic

        self.pub_pose = node.create_publisher(PoseStamped, rel(topics.pose), profile(POSE))
        self.pub_truth = node.create_publisher(Odometry, rel(topics.ground_truth),
                                               profile(GROUND_TRUTH))
        self.pub_dist = node.create_publisher(Vector3Stamped, rel(topics.disturbance),
                                              profile(DISTURBANCE))
        #: the PX4 test double (input px4) and its ROS side, else None
        self.px4: Any = None
        if px4 is None:
            self.sub_cmd = node.create_subscription(WrenchStamped, rel(topics.command),
                                                    self._on_command, profile(WRENCH))
        else:  # imported here: px4_msgs is needed only by this input
            from quadnn_ros.stack_doubles.px4_link import Px4Link

            self.px4 = Px4Link(node, self, Px4Double(px4, setup.airframe.board))
            self.sub_cmd = self.px4.sub_mode
            if not self.px4.double.armed:  # on the floor, motors off
                self.session.set_command(Command(0.0, np.zeros(3)))
            self.session.set_board(self.px4.double.board())
        #: the MAVLink / Crazyflie test double (input mavlink / crazyflie), else None
        self.udp: UdpInput | None = None
        if udp is not None:
            self.udp = UdpInput(self, udp[0], udp[1])
            if not self.udp.double.armed:
                self.session.set_command(Command(0.0, np.zeros(3)))
            self.session.set_board(dataclasses.replace(
                setup.airframe.board, enabled=True,
                rate_damping=tuple(float(k) for k in self.udp.double.gain)))
        self.sub_ref = node.create_subscription(PoseStamped, rel(topics.reference),
                                                self._on_reference, profile(REFERENCE))
        #: realtime: the sim time now (by the wall clock, at most the next event), else None
        self.realtime: Callable[[], float] | None = None
        self.behind: Callable[[], bool] = lambda: False
        self.delays: list[float] = []  # realtime: sim s from a command's stamp to its use
        self.received_behind = 0  # realtime: commands taken while behind the wall clock
        self.latest: tuple[float, Command] | None = None
        self.reference: Any = None  # NED position of the newest reference
        self.commands_received = 0
        self.commands_used = 0
        self.unanswered_ticks = 0
        self.saturated_ticks = 0
        self.max_error = 0.0

    def subscriptions(self) -> list[Any]:
        """The vehicle's input subscriptions: its commands (the wrench, or every PX4 topic
        the double takes) and the reference."""
        cmds = [self.sub_cmd] if self.px4 is None else self.px4.subscriptions()
        return [*cmds, self.sub_ref]

    @property
    def label(self) -> str:
        return f"vehicle {self.name}" if self.name else "the vehicle"

    def _on_command(self, msg: Any) -> None:
        if self.udp is None:  # with a UDP double, cmd/wrench is the controller's record only
            self.take_command(*wrench_from_msg(msg))

    def take_command(self, stamp: float, cmd: Command) -> None:
        """A command stamped ``stamp`` (s): the newest for lockstep, applied now in realtime."""
        self.latest = (stamp, cmd)
        self.commands_received += 1
        if self.realtime is not None:  # applied from the sim time of its arrival
            s = self.session
            s.advance_to(max(s.t, min(self.realtime(), s.next_frame)))
            self.apply(cmd)
            self.delays.append(s.t - stamp)
            self.received_behind += int(self.behind())

    def apply(self, cmd: Command) -> None:
        """Hold ``cmd`` from now on (with the PX4 double's rate loop for its mode)."""
        if self.px4 is not None:
            self.session.set_board(self.px4.double.board())
        self.session.set_command(cmd)

    def now(self) -> float:
        """The sim time a message arriving now is taken at."""
        s = self.session
        return s.t if self.realtime is None else max(s.t, min(self.realtime(), s.next_frame))

    def _on_reference(self, msg: Any) -> None:
        self.reference = pose_from_msg(msg)[1]

    def command_age(self) -> float:
        """Sim time since the stamp of the newest command, s (NaN before the first)."""
        return math.nan if self.latest is None else self.session.t - self.latest[0]

    def book_saturation(self, first: bool) -> None:
        """Count the interval since the last tick as saturated if any rotor was clipped."""
        if not first:
            self.saturated_ticks += int(self.session.saturated)
        self.session.saturated = False

    def check(self, t: float, limit: float) -> None:
        """Non-finite state or command -> FloatingPointError; an error beyond ``limit`` from
        the newest reference -> DivergedError."""
        st, cmd = self.session.state, self.session.command
        if not (math.isfinite(cmd.T) and np.isfinite(cmd.tau).all()
                and np.isfinite(st.p).all() and np.isfinite(st.v).all()):
            raise FloatingPointError(f"non-finite command or state of {self.label} at "
                                     f"t={t:.3f}s")
        if self.reference is None:
            return
        err = float(np.linalg.norm(st.p - self.reference))
        self.max_error = max(self.max_error, err)
        if err > limit:
            raise DivergedError(f"{self.label} diverged: position error {err:.2f} m > "
                           f"sim.divergence_error = {limit:g} m at t = {t:.3f} s")

    def summary(self, ctrl_period: float) -> dict[str, Any]:
        d = np.array(self.delays) if self.delays else np.full(1, math.nan)
        return {"commands_received": self.commands_received,
                "command_delay_median_s": float(np.median(d)),
                "command_delay_max_s": float(d.max()),
                "commands_received_behind": self.received_behind,
                "commands_used": self.commands_used,
                "unanswered_startup_ticks": self.unanswered_ticks,
                "saturated_ticks": self.saturated_ticks,
                "saturation_time_s": self.saturated_ticks * ctrl_period,
                "max_error_m": self.max_error if self.reference is not None else None,
                **({"px4": self.px4.summary()} if self.px4 is not None else {}),
                **({"udp_double": self.udp.summary()} if self.udp is not None else {})}


class UdpInput:
    """The sim node's side of a UDP test double (MAVLink autopilot or Crazyflie firmware):
    polled in the lockstep wait; a setpoint taken while the node waits for tick ``t`` answers
    it (the controller sends one per tick, after that tick's ``/clock``)."""

    def __init__(self, vehicle: Vehicle, kind: str, params: UdpDoubleParams) -> None:
        from quadnn_ros.stack_doubles.loop import crazyflie_double, mavlink_double

        profile_path = Path(params.profile)
        if not params.profile or not profile_path.is_file():
            raise ConfigError(SIM_NODE, "udp_double.profile",
                              f"{params.profile!r}: input {kind} needs the vehicle profile")
        self.vehicle, self.kind = vehicle, kind
        # handed over in flight at t = 0, as after the arming handshake
        self.double: Any = (
            mavlink_double(profile_path, f"udpin:{params.host}:{params.port}", armed=True,
                           offboard=True) if kind == "mavlink"
            else crazyflie_double(profile_path, params.host, params.port, armed=True))
        self.stream_lost = False
        self.setpoints = 0

    def poll(self, t: float) -> None:
        """Take what arrived; a new setpoint becomes the command answering ``t``."""
        if self.double.serve(t):
            self.setpoints += 1
            self.stream_lost = False
            self.vehicle.take_command(t, self.double.command(t))

    def summary(self) -> dict[str, Any]:
        d = self.double
        return {"kind": self.kind, "setpoints": d.setpoints,
                "failsafe": bool(getattr(d, "failsafe", False)),
                "stops": len(getattr(d, "stops", []))}


class DivergedError(RuntimeError):
    """A vehicle's position error exceeded ``sim.divergence_error``."""


class Lag:
    """The realtime loop's lag behind the wall clock, with its behind-episodes."""

    def __init__(self, bound: float) -> None:
        self.bound = bound
        self.now = 0.0
        self.max = 0.0
        self.samples = 0
        self.total = 0.0
        self.episodes = 0
        self.behind = False
        self.behind_since = 0.0
        self.time_behind = 0.0

    def update(self, lag: float, t: float) -> str | None:
        """Record the lag (wall s) at sim time ``t``; the warning to log when an episode
        starts, an info line when it ends."""
        self.now = lag
        self.max = max(self.max, lag)
        self.samples += 1
        self.total += max(lag, 0.0)
        if not self.behind and lag > self.bound:
            self.behind, self.behind_since = True, t
            self.episodes += 1
            return (f"behind real time by {lag:.3f} s at t = {t:.3f} s (more than max_lag = "
                    f"{self.bound:g} s): still serving every command, catching up")
        if self.behind and lag < 0.5 * self.bound:
            self.behind = False
            self.time_behind += t - self.behind_since
            return f"caught up with real time at t = {t:.3f} s (largest lag {self.max:.3f} s)"
        return None


class SimNode:
    """The rclpy side: parameters, publishers, the lockstep/realtime loops."""

    def __init__(self) -> None:
        self.node = rclpy.create_node(NODE_NAME)
        n = self.node
        declare_config(n, SimNodeConfig)
        declare_config(n, AirframeParams, "airframe.")
        declare_config(n, SimConfig, "sim.")
        declare_config(n, VehicleModel, "nominal.")
        src = n.get_name()
        node_cfg = read_config(n, SimNodeConfig)
        base = SimSetup(node=node_cfg,
                        airframe=read_config(n, AirframeParams, "airframe."),
                        sim=read_config(n, SimConfig, "sim."),
                        nominal=read_config(n, VehicleModel, "nominal."))
        names = vehicle_names(node_cfg.vehicles, src)
        faults = parse_faults(node_cfg.faults, src, "faults")
        for name in names:
            self._declare_vehicle(name, base)
        unknown = unknown_overrides(n)
        if unknown:
            raise ConfigError(src, unknown[0], "unknown parameter")
        vehicles = [self._read_vehicle(name, base, faults) for name in names]
        self.setup = dataclasses.replace(base, vehicles=tuple(vehicles))
        validate(self.setup, src)
        for v in vehicles:
            validate(v, src)
        cfg, sim = self.setup.node, self.setup.sim
        self.ctrl_period = 1.0 / sim.control_rate
        if cfg.input == "px4" and len(vehicles) > 1:
            raise ConfigError(src, "input", "'px4': the PX4 test double flies one vehicle "
                                            "(PX4's topics are not namespaced here)")
        px4 = cfg.px4 if cfg.input == "px4" else None
        udp = (cfg.input, cfg.udp_double) if cfg.input in ("mavlink", "crazyflie") else None
        if udp is not None and (len(vehicles) > 1 or cfg.mode != "lockstep"):
            raise ConfigError(src, "input", f"'{cfg.input}': the UDP test double flies one "
                                            "vehicle in lockstep")
        self.vehicles = [Vehicle(n, v, cfg.topics, cfg.seed + k, px4, udp)
                         for k, v in enumerate(vehicles)]
        self.realtime = cfg.mode == "realtime"
        self._event_t = 0.0  # realtime: the sim time of the next event
        if self.realtime:
            for v in self.vehicles:
                v.realtime = self._sim_now
                v.behind = lambda: self.lag.behind
        self.pub_clock = n.create_publisher(Clock, CLOCK.name, profile(CLOCK))
        self.pub_status = n.create_publisher(DiagnosticArray, SIM_STATUS.name,
                                             profile(SIM_STATUS))
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(n)
        self.ticks = 0
        self.waits: list[float] = []
        self.clock_republishes = 0
        self.margin_wait = 0.0  # lockstep: wall s spent in frame_margin waits
        self._last_frame_wall = -math.inf
        self.lag = Lag(cfg.max_lag)
        self.start_wall: float | None = None
        self._next_status = -math.inf
        self._stalled = False
        # lockstep: the commands (wrench, or the PX4 double's topics) and references are
        # waited for on their subscriptions alone and taken directly (an executor cycle over
        # every entity of the node cost more than a tick's physics); a UDP double's socket is
        # no subscription: with one the executor serves every input as before
        self.waiter: SubscriptionWaiter | None = None
        if not self.realtime and all(v.udp is None for v in self.vehicles):
            self.waiter = SubscriptionWaiter(n.context, [s for v in self.vehicles
                                                         for s in v.subscriptions()])
        self._next_spin = -math.inf

    # -- parameters ----------------------------------------------------------------------------

    def _declare_vehicle(self, name: str, base: SimSetup) -> None:
        """Declare ``name.*`` with the node's values as defaults ('' declares nothing)."""
        if not name:
            return
        n = self.node
        for prefix, cls, obj in (("airframe.", AirframeParams, base.airframe),
                                 ("sim.", SimConfig, base.sim),
                                 ("nominal.", VehicleModel, base.nominal)):
            declare_config(n, cls, f"{name}.{prefix}", defaults=flatten(to_mapping(obj)))
        n.declare_parameter(f"{name}.faults", list(base.node.faults))

    def _read_vehicle(self, name: str, base: SimSetup, faults: FaultSchedule) -> VehicleSetup:
        if not name:
            return VehicleSetup("", base.airframe, base.sim, base.nominal, faults)
        n, src = self.node, self.node.get_name()
        sim = read_config(n, SimConfig, f"{name}.sim.", source=src)
        for key in ("duration", "control_rate"):
            if getattr(sim, key) != getattr(base.sim, key):
                raise ConfigError(src, f"{name}.sim.{key}", f"{getattr(sim, key)!r}: every "
                                  f"vehicle flies the node's sim.{key} "
                                  f"({getattr(base.sim, key)!r})")
        texts = tuple(n.get_parameter(f"{name}.faults").value)
        return VehicleSetup(name, read_config(n, AirframeParams, f"{name}.airframe.", source=src),
                            sim, read_config(n, VehicleModel, f"{name}.nominal.", source=src),
                            parse_faults(texts, src, f"{name}.faults"))

    # -- publishing ----------------------------------------------------------------------------

    @property
    def t(self) -> float:
        return float(self.vehicles[0].session.t)

    def _publish_clock(self, t: float) -> None:
        self.pub_clock.publish(Clock(clock=time_msg(t)))

    def _run_to(self, t_end: float) -> None:
        """Advance every session to ``t_end``, publishing each frame at the time it becomes
        available (realtime: then a ``/clock`` at its time; lockstep sends its clock only at
        the control ticks, which is all a controller's timer needs); a frame available at
        ``t_end`` is published, its clock is left to the caller."""
        world = self.setup.node.topics.world_frame
        while True:
            t_next = min(min(s.pending[0].available_at if s.pending else math.inf,
                             s.next_frame) for s in (v.session for v in self.vehicles))
            if t_next > t_end + TIME_TOL:
                break
            published = False
            for v in self.vehicles:
                s = v.session
                s.advance_to(max(t_next, s.t))
                for f in s.frames_available(t_next):
                    v.pub_pose.publish(pose_to_msg(f.stamp, f.p, f.R, frame_id=world))
                    self._last_frame_wall = time.monotonic()
                    published = True
            if published and self.realtime and t_next < t_end - TIME_TOL:
                self._publish_clock(t_next)
        for v in self.vehicles:
            v.session.advance_to(t_end)

    def _publish_truth(self, v: Vehicle, t: float) -> None:
        tp = self.setup.node.topics
        v.pub_truth.publish(odometry_to_msg(t, v.session.state.vehicle(),
                                            frame_id=tp.world_frame,
                                            child_frame_id=tp.body_frame))

    def _publish_disturbance(self, v: Vehicle, t: float) -> None:
        s = v.session
        d = lumped_disturbance(v.airframe, s.state, s.applied_command(), v.setup.nominal)
        v.pub_dist.publish(vector_to_msg(t, d, frame_id=self.setup.node.topics.world_frame))

    def _publish_status(self) -> None:
        """``sim/status`` at most every STATUS_PERIOD wall seconds."""
        wall = time.monotonic()
        if wall < self._next_status:
            return
        self._next_status = wall + STATUS_PERIOD
        elapsed = 0.0 if self.start_wall is None else wall - self.start_wall
        lag = self.lag
        values: dict[str, object] = {
            "mode": self.setup.node.mode, "sim_time_s": self.t, "wall_time_s": elapsed,
            "real_time_factor": self.t / elapsed if elapsed > 0 else math.nan,
            "lag_s": lag.now, "lag_max_s": lag.max, "max_lag_s": lag.bound,
            "behind": lag.behind, "behind_episodes": lag.episodes,
        }
        for v in self.vehicles:
            pre = f"{v.name}." if v.name else ""
            values[f"{pre}commands_received"] = v.commands_received
            values[f"{pre}command_age_s"] = v.command_age()
        level = DiagnosticStatus.WARN if lag.behind else DiagnosticStatus.OK
        text = (f"behind real time by {lag.now:.3f} s" if lag.behind
                else f"{self.setup.node.mode}, t = {self.t:.2f} s")
        msg = DiagnosticArray()
        msg.header.stamp = time_msg(self.t)
        msg.status = [DiagnosticStatus(level=level, name=self.node.get_fully_qualified_name(),
                                       message=text, hardware_id="quadnn",
                                       values=[KeyValue(key=k, value=fmt(x))
                                               for k, x in values.items()])]
        self.pub_status.publish(msg)

    # -- start-up ------------------------------------------------------------------------------

    def topic_lines(self) -> str:
        """The resolved topics, for the start-up log."""
        parts = [f"{v.label}: poses on {v.pub_pose.topic_name}, commands from "
                 f"{v.sub_cmd.topic_name}" for v in self.vehicles]
        return "; ".join([*parts, f"clock on {self.pub_clock.topic_name}, status on "
                                  f"{self.pub_status.topic_name}"])

    def wait_for_peers(self) -> None:
        """Spin until every endpoint in ``startup.*`` has its matched count (or time out)."""
        st = self.setup.node.startup
        want = [(f"{CLOCK.name} subscriptions", self.pub_clock.get_subscription_count,
                 st.clock_subscribers)]
        for v in self.vehicles:
            want += [
                (f"{v.pub_pose.topic_name} subscriptions", v.pub_pose.get_subscription_count,
                 st.pose_subscribers),
                (f"{v.sub_cmd.topic_name} publishers", v.sub_cmd.get_publisher_count,
                 st.command_publishers),
                (f"{v.pub_truth.topic_name} subscriptions", v.pub_truth.get_subscription_count,
                 st.truth_subscribers),
                (f"{v.pub_dist.topic_name} subscriptions", v.pub_dist.get_subscription_count,
                 st.truth_subscribers),
            ]
        deadline = time.monotonic() + st.timeout
        settled: float | None = None
        while True:
            short = [(name, f(), k) for name, f, k in want if f() < k]
            now = time.monotonic()
            if short:
                settled = None
                if now > deadline:
                    text = ", ".join(f"{name}: {have}/{k}" for name, have, k in short)
                    raise ProtocolError(f"peers not matched within {st.timeout} s ({text})")
            elif settled is None:
                settled = now + st.settle
            elif now >= settled:
                break
            self.executor.spin_once(timeout_sec=0.02)
        clocks = self.node.count_publishers(CLOCK.name)
        if clocks > 1:
            raise ProtocolError(f"{clocks - 1} other {CLOCK.name} publisher(s) on this ROS "
                                "domain (one sim flies every vehicle: set vehicles)")

    # -- the loops -----------------------------------------------------------------------------

    def _tick(self, k: int, t: float) -> None:
        """Control tick ``t_k``: truth and ``/clock``, the commands, then the disturbances.

        As in :func:`~quadnn_core.sim.simulate`: the state is the one at ``t_k``, ``d`` is
        evaluated with the command held from ``t_k`` on.
        """
        self._run_to(t)
        for v in self.vehicles:
            v.book_saturation(self.ticks == 0)
            self._publish_truth(v, t)
        if not self.realtime:
            self._frame_margin()
        self._publish_clock(t)
        for v in self.vehicles:
            if v.px4 is not None:
                v.px4.update(t)
            if v.udp is not None:
                v.udp.poll(t)
        if not self.realtime and k >= 1:
            for v, cmd in self._wait_commands(t):
                v.apply(cmd)
        limit = self.setup.sim.divergence_error
        for v in self.vehicles:
            self._publish_disturbance(v, t)
            v.check(t, limit)
        self.ticks += 1
        self._publish_status()

    def _frame_margin(self) -> None:
        """Spin until ``frame_margin`` wall seconds have passed since the last frame."""
        wake = self._last_frame_wall + self.setup.node.frame_margin
        if (now := time.monotonic()) < wake:
            self.margin_wait += wake - now
        while (now := time.monotonic()) < wake:
            if self.waiter is None:
                self.executor.spin_once(timeout_sec=wake - now)
            else:
                self.waiter.wait(wake - now)
                self._take_inputs(self.waiter.ready("subscription"))

    def _wait_commands(self, t: float) -> list[tuple[Vehicle, Command]]:
        """Spin until every vehicle has a command stamped ``>= t - STAMP_TOL``; returns them.

        A vehicle whose controller never answered yet is given up after
        ``startup.first_command_timeout`` (it holds the hand-over thrust); otherwise the run
        fails after ``command_timeout``.
        """
        cfg = self.setup.node

        def missing() -> list[Vehicle]:
            return [v for v in self.vehicles
                    if (v.latest is None or v.latest[0] < t - STAMP_TOL)
                    and not (v.px4 is not None and v.px4.stream_lost)
                    and not (v.udp is not None and v.udp.stream_lost)]

        t0 = time.monotonic()
        resend = t0 + cfg.clock_republish
        udp = [v for v in self.vehicles if v.udp is not None]
        for v in udp:
            v.udp.poll(t)  # type: ignore[union-attr]
        if self.waiter is not None:
            if t0 >= self._next_spin:  # the node's services, once a second
                self._next_spin = t0 + SPIN_PERIOD
                self.executor.spin_once(timeout_sec=0.0)
            self._take_inputs(self.waiter.subs)
        while waiting := missing():
            first = all(v.commands_used == 0 for v in waiting)
            deadline = t0 + (cfg.startup.first_command_timeout if first
                             else cfg.command_timeout)
            now = time.monotonic()
            if now > deadline:
                late = [v for v in waiting if v.commands_used > 0]
                for v in [v for v in late if v.px4 is not None]:
                    # a PX4 controller that stops streaming is the double's watchdog's case
                    v.px4.stream_lost = True
                    self.node.get_logger().warning(
                        f"no PX4 setpoint for t = {t:.6f} s within {cfg.command_timeout} s: "
                        "going on without (the offboard watchdog decides)")
                for v in [v for v in late if v.udp is not None]:
                    v.udp.stream_lost = True  # type: ignore[union-attr]
                    self.node.get_logger().warning(
                        f"no {v.udp.kind} setpoint for t = {t:.6f} s within "  # type: ignore
                        f"{cfg.command_timeout} s: going on without (the double's watchdog "
                        "decides)")
                late = [v for v in late if v.px4 is None and v.udp is None]
                if late:
                    v = late[0]
                    last = "none" if v.latest is None else f"{v.latest[0]:.6f} s"
                    raise ProtocolError(
                        f"no {v.sub_cmd.topic_name} stamped >= {t:.6f} s within "
                        f"{cfg.command_timeout} s (last stamp: {last})")
                for v in [v for v in waiting if v.commands_used == 0]:
                    v.unanswered_ticks += 1
                    if v.unanswered_ticks > cfg.startup.max_unanswered_ticks:
                        raise ProtocolError(
                            f"no command on {v.sub_cmd.topic_name} for the first "
                            f"{v.unanswered_ticks} ticks (up to t = {t:.3f} s)")
                    self.node.get_logger().warning(
                        f"no command for {v.label} at t = {t:.6f} s yet: holding the "
                        "hand-over thrust")
                break
            if now > resend:
                self._publish_clock(t)
                self.clock_republishes += 1
                resend = now + cfg.clock_republish
            wait = max(0.0, min(resend, deadline) - now)
            if self.waiter is not None:
                self.waiter.wait(wait)
                self._take_inputs(self.waiter.ready("subscription"))
                continue
            # a UDP double is no waitable of the executor: poll it every 2 ms
            self.executor.spin_once(timeout_sec=min(wait, 0.002) if udp else wait)
            for v in udp:
                v.udp.poll(t)  # type: ignore[union-attr]
        self.waits.append(time.monotonic() - t0)
        out = []
        for v in self.vehicles:
            if v.latest is not None and v.latest[0] >= t - STAMP_TOL:
                v.commands_used += 1
                out.append((v, v.latest[1]))
            elif v.udp is not None and v.udp.stream_lost:  # the double's watchdog's command
                out.append((v, v.udp.double.command(t)))
        return out

    def _take_inputs(self, subs: list[Any]) -> None:
        """Take what is queued on ``subs``, running their callbacks."""
        for sub in subs:
            while (msg := take(sub)) is not None:
                sub.callback(msg)

    def run_lockstep(self) -> None:
        duration = self.setup.sim.duration
        self.start_wall = time.monotonic()
        k = 0
        while (t := k * self.ctrl_period) < duration - TIME_TOL:
            self._tick(k, t)
            k += 1
        self._run_to(duration)
        for v in self.vehicles:
            v.book_saturation(False)
        self._frame_margin()
        self._publish_clock(duration)

    def _sim_now(self) -> float:
        """Realtime: the sim time the wall clock says, never past the next event."""
        if self.start_wall is None:
            return 0.0
        return min(time.monotonic() - self.start_wall, self._event_t)

    def _serve(self, wake: float) -> None:
        """Take what arrived: spin until ``wake`` (wall), or, when already late, take what is
        ready without waiting (the commands are served either way)."""
        self.executor.spin_once(timeout_sec=0.0)
        while (now := time.monotonic()) < wake:
            self.executor.spin_once(timeout_sec=wake - now)

    def _stall(self, t: float) -> None:
        st = self.setup.node.stall
        if not self._stalled and 0.0 <= st.at <= t and st.duration > 0.0:
            self._stalled = True
            self.node.get_logger().info(f"stall: pausing {st.duration:g} s wall at t = "
                                        f"{t:.3f} s (stall.*)")
            time.sleep(st.duration)

    def _next_event(self, t_tick: float) -> float:
        """The next frame, control tick or clock step, whichever comes first."""
        t_frame = min(min(s.pending[0].available_at if s.pending else math.inf, s.next_frame)
                      for s in (v.session for v in self.vehicles))
        return min(t_frame, t_tick, self._event_t + self.setup.node.realtime_chunk,
                   self.setup.sim.duration)

    def run_realtime(self) -> None:
        duration = self.setup.sim.duration
        log = self.node.get_logger()
        start = self.start_wall = time.monotonic()
        k = 0
        while True:
            t_tick = k * self.ctrl_period if k * self.ctrl_period < duration - TIME_TOL \
                else math.inf
            t = self._event_t = self._next_event(t_tick)
            self._serve(start + t)
            self._stall(t)
            if t >= t_tick - TIME_TOL:
                self._tick(k, t_tick)
                k += 1
            else:
                self._run_to(t)
                self._publish_clock(t)
                self._publish_status()
            note = self.lag.update(time.monotonic() - start - t, t)
            if note is not None:
                if self.lag.behind:
                    log.warning(note)
                else:
                    log.info(note)
            if t >= duration - TIME_TOL:
                break
        if self.lag.behind:
            self.lag.time_behind += duration - self.lag.behind_since
        for v in self.vehicles:
            v.book_saturation(False)

    def summary(self, status: str, wall: float) -> dict[str, Any]:
        w = np.array(self.waits) if self.waits else np.zeros(1)
        sim_t = self.t
        per = {v.name or "": v.summary(self.ctrl_period) for v in self.vehicles}
        total = {k: sum(p[k] for p in per.values())
                 for k in ("commands_received", "commands_used", "unanswered_startup_ticks",
                           "saturated_ticks")}
        lag = self.lag
        out: dict[str, Any] = {
            "status": status, "mode": self.setup.node.mode, "seed": self.setup.node.seed,
            "sim_time_s": sim_t, "wall_time_s": wall,
            "real_time_factor": sim_t / wall if wall > 0 else None,
            "ticks": self.ticks, "saturated_ticks": total["saturated_ticks"],
            "saturation_time_s": total["saturated_ticks"] * self.ctrl_period,
            "command_wait_median_s": float(np.median(w)), "command_wait_max_s": float(w.max()),
            "clock_republishes": self.clock_republishes,
            "frame_margin_wait_s": self.margin_wait,
            "commands_received": total["commands_received"],
            "commands_used": total["commands_used"],
            "unanswered_startup_ticks": total["unanswered_startup_ticks"],
        }
        if self.realtime:
            out.update(lag_max_s=lag.max,
                       lag_mean_s=lag.total / lag.samples if lag.samples else None,
                       max_lag_s=lag.bound, behind_episodes=lag.episodes,
                       time_behind_s=lag.time_behind)
        if self.realtime:
            for key in ("command_delay_median_s", "command_delay_max_s",
                        "commands_received_behind"):
                vals = [p[key] for p in per.values()]
                out[key] = sum(vals) if key == "commands_received_behind" else max(vals)
        if len(self.vehicles) > 1 or self.vehicles[0].name:
            out["vehicles"] = per
        elif self.vehicles[0].px4 is not None:
            out["px4"] = per[""]["px4"]
        elif self.vehicles[0].udp is not None:
            out["udp_double"] = per[""]["udp_double"]
        return out


USAGE = f"""usage: sim [-h] --ros-args [--params-file FILE] [-p NAME:=VALUE] [-r __ns:=/NS]

The {NODE_NAME} node: the vehicle(s) and {CLOCK.name}. Publishes {POSE.name}, {GROUND_TRUTH.name},
{DISTURBANCE.name}, {SIM_STATUS.name}; takes {WRENCH.name}. mode:=lockstep (default: waits for each
tick's command) or mode:=realtime (wall-paced; run the other nodes with use_sim_time:=true).
vehicles:=[uav1,uav2] flies one vehicle per name on uav1/..., uav2/... . A params file keyed
'{params_key(NODE_NAME)}:' applies under any namespace.
  -h, --help   show this help and exit (the node is not started)
Example: sim --ros-args --params-file params/sim.yaml -p mode:=realtime"""


def main(argv: list[str] | None = None) -> int:
    """Console script ``sim``: ``sim --ros-args --params-file sim.yaml [-p mode:=realtime]``."""
    args = sys.argv if argv is None else argv
    if usage_requested(args):
        print(USAGE)
        return EXIT_OK
    # A child started with SIGINT ignored (a background job) would never see Ctrl-C.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        rclpy.init(args=args)
    except Exception as exc:  # rcl's command-line / params-file parser
        print(f"{NODE_NAME}: cannot start: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_CONFIG
    sim: SimNode | None = None
    status, code = "completed", EXIT_OK
    t0 = time.monotonic()
    try:
        try:
            sim = SimNode()
            check_params_files(args, sim.node.get_fully_qualified_name())
        except ConfigError as exc:
            print(f"{NODE_NAME}: error: {exc}", file=sys.stderr)
            return EXIT_CONFIG
        except ParameterException as exc:
            print(f"{NODE_NAME}: error: {exc}", file=sys.stderr)
            return EXIT_CONFIG
        log = sim.node.get_logger()
        try:
            sim.wait_for_peers()
            t0 = time.monotonic()
            log.info(f"{sim.setup.node.mode}: {sim.setup.sim.duration} s, seed "
                     f"{sim.setup.node.seed}, ticks at {sim.setup.sim.control_rate} Hz; "
                     f"{sim.topic_lines()}")
            if sim.realtime:
                sim.run_realtime()
            else:
                sim.run_lockstep()
        except ProtocolError as exc:
            print(f"{NODE_NAME}: error: {exc}", file=sys.stderr)
            status, code = "protocol_error", EXIT_PROTOCOL
        except FloatingPointError as exc:
            print(f"{NODE_NAME}: error: {exc}", file=sys.stderr)
            status, code = "nonfinite", EXIT_NONFINITE
        except DivergedError as exc:
            print(f"{NODE_NAME}: error: {exc}", file=sys.stderr)
            status, code = "diverged", EXIT_NONFINITE
        except (KeyboardInterrupt, ExternalShutdownException):
            status, code = "interrupted", EXIT_INTERRUPTED
        wall = time.monotonic() - t0
        summ = sim.summary(status, wall)
        if status == "completed":
            lag = (f"; lag behind the wall clock at most {summ['lag_max_s']:.3f} s, "
                   f"{summ['behind_episodes']} episode(s) beyond {summ['max_lag_s']:g} s"
                   if sim.realtime else "")
            log.info(f"done: {summ['sim_time_s']:.2f} s simulated in {wall:.2f} s wall "
                     f"(x{summ['real_time_factor']:.2f} real time{lag})")
        if sim.setup.node.summary_path:
            path = Path(sim.setup.node.summary_path)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(summ, indent=2) + "\n")
        return code
    finally:
        if sim is not None:
            if sim.waiter is not None:
                sim.waiter.close()
            sim.executor.shutdown(timeout_sec=0.0)
            sim.node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
