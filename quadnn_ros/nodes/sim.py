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
  available frame is published, then a ``/clock`` at its time), the ground truth is
  published and, ``frame_margin`` wall seconds after the last frame, ``/clock = t_k``; the
  node then spins (at most ``command_timeout`` s of wall time, resending ``/clock = t_k`` every
  ``clock_republish`` s, then it fails) until a command stamped ``>= t_k - 1e-6`` arrives,
  holds it from ``t_k`` on and publishes ``d(t_k)``. The controller's first timer tick is
  ``t_1`` (an rclpy timer fires one period after its creation): until its first command the
  vehicle holds the hover thrust of the true airframe, and a tick it does not answer within
  ``startup.first_command_timeout`` is skipped (counted; more than
  ``startup.max_unanswered_ticks`` fail the run). The clock never steps by more than one
  control period. The node exits 0 after ``sim.duration``. Every output is a function of the
  seed and the commands, so the loop is deterministic when the controller's command is a
  function of the frames stamped up to ``t_k`` (see ``frame_margin`` for rclpy's executor).
- ``realtime``: the session advances in ``realtime_chunk`` steps paced by the wall clock (the
  sim is the clock source), publishing frames at their times and ``/clock`` after each chunk;
  commands are held from whenever they arrive.

Exit codes: 0 completed, 1 protocol failure (nobody matched, or a command timed out), 2 bad
parameters (one stderr line naming the parameter), 3 non-finite state or command,
130 interrupted. Frames: NED/FRD inside, ENU/FLU on the wire (:mod:`msg_bridge`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped, Vector3Stamped, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rosgraph_msgs.msg import Clock

from msg_bridge.interfaces import CLOCK, DISTURBANCE, GROUND_TRUTH, POSE, SIM_NODE, WRENCH
from msg_bridge.messages import (
    odometry_to_msg,
    pose_to_msg,
    time_msg,
    vector_to_msg,
    wrench_from_msg,
)
from quadnn_core.airframe import Airframe, AirframeParams
from quadnn_core.config import ConfigError, param
from quadnn_core.controllers.nn_config import VehicleModel
from quadnn_core.sensing import MocapSensor
from quadnn_core.sim import SimConfig, lumped_disturbance
from quadnn_core.sim.session import TIME_TOL, VehicleSession
from quadnn_core.types import Command
from quadnn_ros.qos import profile
from quadnn_ros.ros_params import declare_config, read_config, unknown_overrides

NODE_NAME = SIM_NODE
#: A command answers tick ``t_k`` when its stamp is at least ``t_k - STAMP_TOL`` (s): stamps
#: are whole nanoseconds and an rclpy timer's period is ``1 / rate`` truncated to a nanosecond.
STAMP_TOL = 1e-6

EXIT_OK, EXIT_PROTOCOL, EXIT_CONFIG, EXIT_NONFINITE, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


@dataclass(frozen=True)
class SimTopics:
    """Topic and frame names of the sim node."""

    pose: str = param(POSE.name, doc="PoseStamped out: mocap frames (sensor-data QoS)")
    command: str = param(WRENCH.name, doc="WrenchStamped in: the controller's command (FLU)")
    ground_truth: str = param(GROUND_TRUTH.name, doc="nav_msgs/Odometry out: true state")
    disturbance: str = param(DISTURBANCE.name,
                             doc="Vector3Stamped out: true lumped disturbance d (ENU)")
    world_frame: str = param("world", doc="frame_id of poses (ENU world)")
    body_frame: str = param("base_link", doc="child_frame_id of the ground truth (FLU body)")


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
    realtime_chunk: float = param(0.002, unit="s", lo=0.0, lo_open=True,
                                  doc="realtime: sim time advanced per wall-paced step")
    summary_path: str = param("", doc="write a JSON run summary here at exit ('' = none)")
    topics: SimTopics = dataclasses.field(default_factory=SimTopics)
    startup: StartupParams = dataclasses.field(default_factory=StartupParams)


@dataclass(frozen=True)
class SimSetup:
    """Everything the node needs, validated."""

    node: SimNodeConfig
    airframe: AirframeParams
    sim: SimConfig
    nominal: VehicleModel


class ProtocolError(RuntimeError):
    """The other side of the loop did not show up or did not answer in time."""


def validate(setup: SimSetup, source: str) -> None:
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
        unknown = unknown_overrides(n)
        if unknown:
            raise ConfigError(src, unknown[0], "unknown parameter")
        self.setup = SimSetup(
            node=read_config(n, SimNodeConfig),
            airframe=read_config(n, AirframeParams, "airframe."),
            sim=read_config(n, SimConfig, "sim."),
            nominal=read_config(n, VehicleModel, "nominal."),
        )
        validate(self.setup, src)
        cfg, sim = self.setup.node, self.setup.sim
        self.airframe = Airframe(self.setup.airframe)
        self.session = VehicleSession(
            self.airframe,
            self.airframe.initial_state(np.array(sim.initial_position),
                                        v0=np.array(sim.initial_velocity)),
            np.random.default_rng(cfg.seed), MocapSensor(sim.mocap))
        # Before the controller's first tick (t_1) the vehicle is handed over in hover.
        self.session.set_command(Command(self.setup.airframe.hover_thrust, np.zeros(3)))
        self.ctrl_period = 1.0 / sim.control_rate
        t = cfg.topics
        self.pub_pose = n.create_publisher(PoseStamped, t.pose, profile(POSE))
        self.pub_truth = n.create_publisher(Odometry, t.ground_truth, profile(GROUND_TRUTH))
        self.pub_dist = n.create_publisher(Vector3Stamped, t.disturbance, profile(DISTURBANCE))
        self.pub_clock = n.create_publisher(Clock, CLOCK.name, profile(CLOCK))
        self.sub_cmd = n.create_subscription(WrenchStamped, t.command, self._on_command,
                                             profile(WRENCH))
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(n)
        self.latest: tuple[float, Command] | None = None
        self.realtime = cfg.mode == "realtime"
        self.ticks = 0
        self.saturated_ticks = 0
        self.waits: list[float] = []
        self.clock_republishes = 0
        self.commands_used = 0
        self.commands_received = 0
        self._last_frame_wall = -math.inf
        self.unanswered_ticks = 0

    # -- callbacks -----------------------------------------------------------------------------

    def _on_command(self, msg: Any) -> None:
        stamp, cmd = wrench_from_msg(msg)
        self.latest = (stamp, cmd)
        self.commands_received += 1
        if self.realtime:
            self.session.set_command(cmd)

    # -- publishing ----------------------------------------------------------------------------

    def _publish_clock(self, t: float) -> None:
        self.pub_clock.publish(Clock(clock=time_msg(t)))

    def _run_to(self, t_end: float) -> None:
        """Advance the session to ``t_end``, publishing each frame (then a ``/clock``) at the
        time it becomes available; a frame available at ``t_end`` is published, its clock is
        left to the caller."""
        s, world = self.session, self.setup.node.topics.world_frame
        while True:
            t_next = min(s.pending[0].available_at if s.pending else math.inf, s.next_frame)
            if t_next > t_end + TIME_TOL:
                break
            s.advance_to(max(t_next, s.t))
            frames = s.frames_available(t_next)
            for f in frames:
                self.pub_pose.publish(pose_to_msg(f.stamp, f.p, f.R, frame_id=world))
                self._last_frame_wall = time.monotonic()
            if frames and t_next < t_end - TIME_TOL:
                self._publish_clock(t_next)
        s.advance_to(t_end)

    def _publish_truth(self, t: float) -> None:
        tp = self.setup.node.topics
        self.pub_truth.publish(odometry_to_msg(t, self.session.state.vehicle(),
                                               frame_id=tp.world_frame,
                                               child_frame_id=tp.body_frame))

    def _publish_disturbance(self, t: float) -> None:
        s = self.session
        d = lumped_disturbance(self.airframe, s.state, s.applied_command(), self.setup.nominal)
        self.pub_dist.publish(vector_to_msg(t, d, frame_id=self.setup.node.topics.world_frame))

    def _check_finite(self, t: float) -> None:
        st, cmd = self.session.state, self.session.command
        if not (math.isfinite(cmd.T) and np.isfinite(cmd.tau).all()
                and np.isfinite(st.p).all() and np.isfinite(st.v).all()):
            raise FloatingPointError(f"non-finite command or state at t={t:.3f}s")

    # -- start-up ------------------------------------------------------------------------------

    def wait_for_peers(self) -> None:
        """Spin until every endpoint in ``startup.*`` has its matched count (or time out)."""
        st = self.setup.node.startup
        tp = self.setup.node.topics
        want = [
            (f"{tp.pose} subscriptions", self.pub_pose.get_subscription_count,
             st.pose_subscribers),
            (f"{CLOCK.name} subscriptions", self.pub_clock.get_subscription_count,
             st.clock_subscribers),
            (f"{tp.command} publishers", self.sub_cmd.get_publisher_count,
             st.command_publishers),
            ("ground-truth subscriptions", self.pub_truth.get_subscription_count,
             st.truth_subscribers),
            ("disturbance subscriptions", self.pub_dist.get_subscription_count,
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
                                "domain")

    # -- the loops -----------------------------------------------------------------------------

    def _tick(self, k: int, t: float) -> None:
        """Control tick ``t_k``: truth and ``/clock``, the command, then the disturbance.

        As in :func:`~quadnn_core.sim.simulate`: the state is the one at ``t_k``, ``d`` is
        evaluated with the command held from ``t_k`` on.
        """
        self._run_to(t)
        self._book_saturation()
        self._publish_truth(t)
        if not self.realtime:
            self._frame_margin()
        self._publish_clock(t)
        if not self.realtime and k >= 1:
            cmd = self._wait_command(t)
            if cmd is not None:
                self.session.set_command(cmd)
        self._publish_disturbance(t)
        self._check_finite(t)
        self.ticks += 1

    def _frame_margin(self) -> None:
        """Spin until ``frame_margin`` wall seconds have passed since the last frame."""
        wake = self._last_frame_wall + self.setup.node.frame_margin
        while (now := time.monotonic()) < wake:
            self.executor.spin_once(timeout_sec=wake - now)

    def _book_saturation(self) -> None:
        """Count the interval since the last tick as saturated if any rotor was clipped."""
        if self.ticks:
            self.saturated_ticks += int(self.session.saturated)
        self.session.saturated = False

    def _wait_command(self, t: float) -> Command | None:
        """Spin until a command stamped ``>= t - STAMP_TOL`` arrives and return it.

        Before the first command ever, give up after ``startup.first_command_timeout`` and
        return ``None`` (hold); afterwards, fail after ``command_timeout``.
        """
        cfg = self.setup.node
        first = self.commands_used == 0
        t0 = time.monotonic()
        deadline = t0 + (cfg.startup.first_command_timeout if first else cfg.command_timeout)
        resend = t0 + cfg.clock_republish
        while self.latest is None or self.latest[0] < t - STAMP_TOL:
            now = time.monotonic()
            if now > deadline:
                if first:
                    self.unanswered_ticks += 1
                    if self.unanswered_ticks > cfg.startup.max_unanswered_ticks:
                        raise ProtocolError(
                            f"no command on {cfg.topics.command} for the first "
                            f"{self.unanswered_ticks} ticks (up to t = {t:.3f} s)")
                    self.node.get_logger().warning(
                        f"no command for t = {t:.6f} s yet: holding the hand-over thrust")
                    return None
                last = "none" if self.latest is None else f"{self.latest[0]:.6f} s"
                raise ProtocolError(
                    f"no {cfg.topics.command} stamped >= {t:.6f} s within "
                    f"{cfg.command_timeout} s (last stamp: {last})")
            if now > resend:
                self._publish_clock(t)
                self.clock_republishes += 1
                resend = now + cfg.clock_republish
            self.executor.spin_once(timeout_sec=max(0.0, min(resend, deadline) - now))
        self.waits.append(time.monotonic() - t0)
        self.commands_used += 1
        return self.latest[1]

    def run_lockstep(self) -> None:
        duration = self.setup.sim.duration
        k = 0
        while (t := k * self.ctrl_period) < duration - TIME_TOL:
            self._tick(k, t)
            k += 1
        self._run_to(duration)
        self._book_saturation()
        self._frame_margin()
        self._publish_clock(duration)


    def run_realtime(self) -> None:
        cfg, duration = self.setup.node, self.setup.sim.duration
        start = time.monotonic()
        k, i = 0, 0
        while True:
            i += 1
            target = min(duration, i * cfg.realtime_chunk)
            while (t := k * self.ctrl_period) <= target + TIME_TOL and t < duration - TIME_TOL:
                self._tick(k, t)
                k += 1
            self._run_to(target)
            self._publish_clock(target)
            if target >= duration - TIME_TOL:
                break
            wake = start + target
            while (now := time.monotonic()) < wake:
                self.executor.spin_once(timeout_sec=wake - now)
        self._book_saturation()

    def summary(self, status: str, wall: float) -> dict[str, Any]:
        w = np.array(self.waits) if self.waits else np.zeros(1)
        sim_t = float(self.session.t)
        return {
            "status": status, "mode": self.setup.node.mode, "seed": self.setup.node.seed,
            "sim_time_s": sim_t, "wall_time_s": wall,
            "real_time_factor": sim_t / wall if wall > 0 else None,
            "ticks": self.ticks, "saturated_ticks": self.saturated_ticks,
            "saturation_time_s": self.saturated_ticks * self.ctrl_period,
            "command_wait_median_s": float(np.median(w)), "command_wait_max_s": float(w.max()),
            "clock_republishes": self.clock_republishes,
            "commands_received": self.commands_received,
            "commands_used": self.commands_used,
            "unanswered_startup_ticks": self.unanswered_ticks,
        }


def main(argv: list[str] | None = None) -> int:
    """Console script ``sim``: ``sim --ros-args --params-file sim.yaml [-p mode:=realtime]``."""
    # A child started with SIGINT ignored (a background job) would never see Ctrl-C.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    rclpy.init(args=sys.argv if argv is None else argv)
    sim: SimNode | None = None
    status, code = "completed", EXIT_OK
    t0 = time.monotonic()
    try:
        try:
            sim = SimNode()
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
                     f"{sim.setup.node.seed}, ticks at {sim.setup.sim.control_rate} Hz")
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
        except (KeyboardInterrupt, ExternalShutdownException):
            status, code = "interrupted", EXIT_INTERRUPTED
        wall = time.monotonic() - t0
        summ = sim.summary(status, wall)
        if status == "completed":
            log.info(f"done: {summ['sim_time_s']:.2f} s simulated in {wall:.2f} s wall "
                     f"(x{summ['real_time_factor']:.2f} real time)")
        if sim.setup.node.summary_path:
            path = Path(sim.setup.node.summary_path)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(summ, indent=2) + "\n")
        return code
    finally:
        if sim is not None:
            sim.executor.shutdown(timeout_sec=0.0)
            sim.node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
