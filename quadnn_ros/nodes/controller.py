"""The controller node ``quadnn_controller``: mocap poses in, wrench commands out.

A thin wrapper (STYLE.md): it reads and validates parameters
(:mod:`quadnn_core.control.settings`), converts messages with :mod:`msg_bridge`, schedules
:class:`quadnn_core.control.loop.ControlLoop` (the estimator, failsafe, guarded law and
reference: the code ``quadnn replay --check`` reruns over a bag) on the node clock and
publishes. The maths lives in
:mod:`quadnn_core` (:class:`~quadnn_core.estimation.PoseEstimator`, the controllers of
:func:`~quadnn_core.controllers.registry.make_controller`, the trajectories of
:func:`~quadnn_core.trajectories.make_trajectory`).

Frames: the topics speak REP-103 (world ENU, body FLU; ``mocap_is_ned`` says the mocap already
streams NED/FRD poses); everything inside is the core's NED/FRD.

Parameters (all declared with descriptors; a ``--params-file`` value of the wrong type, out of
range, an unknown key or gains that break a stability condition stop the process with one line on
stderr and exit code 2):

- the controller block of ``params/controller.yaml``: :class:`NNControllerConfig` at ``""``
  (``model.*``, ``gains.*``, ``network.*``, ``adaptation.*``), :class:`IAConfig` at ``ia.``, the
  geometric NN's own sections at ``gnn.`` (``gnn.gains.*``, ``gnn.force_network.*``, ...; it
  shares ``model.*``);
- :class:`NodeConfig` (``controller``, ``control_rate``, ``mocap_is_ned``, ``max_stamp_offset``,
  ``trigger``, ``pose_wait``; ``stale_timeout`` is a deprecated alias of
  ``failsafe.stale_timeout``, see below),
  :class:`~msg_bridge.interfaces.TopicNames` at ``topics.`` (read-only; the topics' types and
  QoS are those of :mod:`msg_bridge.interfaces`), :class:`EstimatorParams` at ``estimator.``,
  :class:`~quadnn_core.failsafe.FailsafeParams` at ``failsafe.`` (``disarm_timeout`` must exceed
  ``stale_timeout``) and :class:`~quadnn_core.guards.OutputLimits` at ``limits.``
  (``thrust_max``, ``torque_max``);
- the reference: ``reference.type`` (``clelia | hover | figure8 | descend_climb``) and, flat
  under ``reference.``, the union of every trajectory's fields with their defaults
  (``reference.position`` for hover, ``reference.r``/``z_c``/``speed``/... for clelia,
  ``reference.A``/``B``/``period``/``centre`` for figure8, ``reference.h_low``/... for
  descend_climb). Only the selected type's fields are used; the names do not collide (checked
  at start-up), so one flat set stays readable in a params file.

Live changes are validated as a whole (the resulting config must build) before they are
accepted; a rejected change leaves the node flying on the old config. Structural changes (those
the core marks ``read_only``: ``network.*``, ``model.delta``, the GNN's hidden sizes and seed;
and ``controller``) reset the adaptive state; other changes keep it.

Output (``output``, read-only; :mod:`quadnn_ros.outputs`, docs/flying.md): ``wrench`` (the SI
``WrenchStamped``), ``px4_rates`` or ``px4_thrust_torque`` (PX4 offboard over px4_msgs, with
the vehicle profile of ``vehicle_profile``), published from the tick that computed the command;
a PX4 output stops its stream and heartbeat on a DISARMED tick and with the node. The wrench is
published with every output (the command record). ``~/arm`` asks the output's flight stack
first (PX4: offboard + arm, confirmed by ``VehicleStatus``; a refusal is answered with PX4's
reason), then the commander; ``~/disarm`` the reverse.

Scheduling (``trigger``). ``timer`` (default): the law runs at each tick of a
``control_rate`` timer on the node clock with the newest pose received; deterministic, and what
the lockstep sim expects. ``pose``: when a tick is due the node computes on the *next pose* that
arrives (so the command leaves within the callback's compute time of the pose that produced
it, instead of up to one frame period later), or on a ``pose_wait`` fallback timer if no pose
arrives; the command is stamped with the node clock at that moment. Use it on a real vehicle
with ``mocap rate > control_rate``; ``bench/bench_realtime_latency.py`` measures both.

Input validation. Each pose is first checked against the node clock: a stamp more than
``max_stamp_offset`` (default 0.5 s) from ``now`` is rejected as ``"stamp_offset"`` (not checked
while a ``use_sim_time`` clock still reads 0). The estimator then applies its own checks
(:mod:`quadnn_core.estimation`: ``nonfinite``, ``quat_norm``, ``duplicate``, ``out_of_order``,
``time_jump_back``, ``gap``, ``outlier_position``, ``outlier_attitude``). Every rejection is
counted in the status (``rejected.*``, ``resets.*``) and logged once per reason per
``REJECT_LOG_PERIOD`` with the offending value. A backwards jump of the node clock (a sim reset,
a bag loop) resets the estimator (counts kept) and the reference origin, and is logged
(``resets.clock_jump_back``).

Failsafe (:class:`quadnn_core.failsafe.Failsafe`, run exactly as
:func:`quadnn_core.sim.simulate` runs it): at every tick it is updated with the tick time, the
stamp of the newest accepted pose and the number of poses accepted since the previous tick.
NOMINAL: the law is stepped and its thrust low-passed into the hover thrust (as simulate() does,
except that a non-finite or clamped thrust is not observed: it says nothing of hover), and the
estimate's attitude and the torque sent are recorded for the level hold. HOLD (pose older than
``failsafe.stale_timeout``): the law is not stepped (adaptation frozen) and the failsafe's
descent command is sent: level attitude by dead reckoning from the last estimate
(``failsafe.hold_attitude: level``; ``rate_damp``: zero torque) and ``1 - descent_fraction`` of
the hover thrust. DISARMED (older than ``disarm_timeout``): zero
thrust and torque until ``~/reset``, even if poses come back. HOLD ends after
``recover_frames`` fresh poses. After a clock jump back the staleness runs from the jump, so a
stream that does not come back still ends in HOLD and DISARMED. Before the first pose (and after
``~/reset``) nothing is commanded. State, transitions (time, from, to, reason) and the time of
the last one are in the status (``failsafe.*``) and each transition is logged.

Commanded flight (``flight: commanded``; default ``fixed``: the reference flies from the first
pose). The control stack runs its flight phases (:mod:`quadnn_core.control.phases`, limits at
``phases.*``, live): services ``~/arm``, ``~/takeoff``, ``~/land``, ``~/disarm`` and one
``~/start/<name>`` per trajectory type of ``reference.*`` (``std_srvs/Trigger``; ``success``
false with the reason of a refusal), go-to goals on ``topics.goal`` (``PoseStamped``, ENU; a
zero quaternion keeps the yaw) and trajectories on ``topics.trajectory``
(``MultiDOFJointTrajectory``, :mod:`msg_bridge.commands`). Each request is applied at once at
the node clock, on the newest poses, and recorded on ``topics.requests`` with its answer and
the stamp of the newest pose taken; ``quadnn/tick`` counts the requests and names the phase,
so ``quadnn replay --check`` re-applies them where the node did. With ``flight: fixed`` the
services answer with the refusal.

Output guards (:func:`quadnn_core.guards.guard_command`): every command, the law's or the
failsafe's, is clamped to ``T in [0, limits.thrust_max]`` and ``|tau_i| <= limits.torque_max[i]``
(saturations counted, ``saturation.*``). Anti-windup: the update a tick with a clamped law command
computed is discarded, never integrated (as ``~/set_adaptation false`` does), counted in
``saturation.adaptation_skipped``. A NaN or inf command never leaves the node: it is replaced by
the failsafe's HOLD descent (by zero if no hover thrust is known yet), its update is discarded,
and the reason goes to the log and the status
(``guard.substituted_commands``, ``guard.last_substitution``); a law that raises (the
geometric law's singular set, an arithmetic error on a state near the float limit) is handled
the same way instead of stopping the node. A non-finite disturbance estimate is not published
(``guard.nonfinite_disturbance``).

Spinning: with the ``wrench`` output ``main`` spins the node with
:func:`quadnn_ros.waiting.spin_lean` (one rcl wait set of its subscriptions, timers and
services; each wake takes what is queued): rclpy's executor rebuilds its wait set in Python
over every entity and hands out one callback per call, which was half the node's CPU in the
lockstep loop (``bench/bench_lockstep.py --profile``). A stack output spins on rclpy's
executor (its arming handshake awaits the stack's futures).

Load: the pose subscription is best-effort keep-last ``POSE_QUEUE_DEPTH`` (10), so a flood or a
burst only ever queues 10 poses, and one callback takes what is queued (a cycle of rclpy's
executor costs more than a pose). Each tick also takes the queued poses first, so it computes
with the newest frame even when the executor runs the timer before the subscription. Publishers
and the subscription carry no default QoS-event handlers (one waitable each per executor cycle);
the statistics windows and the transition record are bounded. ``bench/bench_controller_load.py``
measures it: with the SingleThreadedExecutor a 1 kHz stream plus 10,000-pose bursts keeps the
loop at 45 Hz and the memory flat. rclpy's EventsExecutor was measured too and not taken: it
queues one event per message, so a burst stalled the loop for 0.39 s (and its ``spin()``
busy-loops in this rclpy).
"""
from __future__ import annotations

import difflib
import itertools
import math
import sys
import time
from collections import deque
from collections.abc import Mapping, Sequence
from functools import partial
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.timer import Timer
from sensor_msgs.msg import TimeReference
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from msg_bridge.commands import (
    RequestRecord,
    goal_from_msg,
    request_to_msg,
    trajectory_from_msg,
)
from msg_bridge.interfaces import (
    ARM_SERVICE,
    CLOCK,
    CONTROLLER_NODE,
    DISARM_SERVICE,
    DISTURBANCE_ESTIMATE,
    GOAL,
    LAND_SERVICE,
    POSE,
    REFERENCE,
    REQUESTS,
    START_SERVICE_PREFIX,
    STATUS,
    TAKEOFF_SERVICE,
    TICK,
    TOPICS_PREFIX,
    TRAJECTORY,
    VEHICLE_BLOCK,
    WRENCH,
    TopicNames,
    params_key,
    tick_source,
)
from msg_bridge.messages import (
    pose_from_msg,
    reference_to_msg,
    vector_to_msg,
)
from quadnn_core.config import ConfigError, ParamSpec, coerce, flatten, specs
from quadnn_core.control.loop import ControlLoop, Event, TickOutput, fmt
from quadnn_core.control.phases import PhaseParams, Reply
from quadnn_core.control.settings import (
    ESTIMATOR_PREFIX,
    FAILSAFE_PREFIX,
    LIMITS_PREFIX,
    NODE_NAME,
    PHASES_PREFIX,
    REFERENCE_PREFIX,
    STALE_DEFAULT,
    NodeConfig,
    ReferenceSelect,
    Settings,
    block_classes,
    block_names,
    build_settings,
    estimator_names,
    plain,
    reference_specs,
    structural_names,
)
from quadnn_core.estimation import EstimatorParams
from quadnn_core.failsafe import FailsafeParams
from quadnn_core.guards import OutputLimits
from quadnn_ros.outputs import Output, OutputContext, OutputParams, make_output
from quadnn_ros.outputs.wrench import WrenchOutput
from quadnn_ros.qos import profile
from quadnn_ros.ros_params import (
    check_params_files,
    declare_config,
    descriptor,
    read_config,
    unknown_overrides,
    usage_requested,
)
from quadnn_ros.waiting import spin_lean
from quadnn_tools.params_files import read_yaml

EXIT_BAD_CONFIG = 2
#: Window of the status statistics (mocap rate, loop period, compute time), s.
STATS_WINDOW = 1.0
STATUS_PERIOD = 0.5  # s, 2 Hz on the node clock
#: Minimum wall time between two log lines for the same pose-rejection reason, s.
REJECT_LOG_PERIOD = 3.0
#: Most samples a statistics window keeps (bounds memory when the clock stands still).
WINDOW_MAXLEN = 5000
#: Depth of the pose subscription's keep-last queue (a flood queues at most this many).
POSE_QUEUE_DEPTH = POSE.qos.depth


def one_line(text: object) -> str:
    """Collapse whitespace (a stderr line or a SetParametersResult reason)."""
    return " ".join(str(text).split())


class Window:
    """Values stamped by the node clock, kept for the last ``span`` seconds."""

    def __init__(self, span: float = STATS_WINDOW, maxlen: int = WINDOW_MAXLEN) -> None:
        self.span = span
        self._items: deque[tuple[float, float]] = deque(maxlen=maxlen)

    def add(self, t: float, value: float = 0.0) -> None:
        self._items.append((t, value))
        self.prune(t)

    def prune(self, now: float) -> None:
        """Drop samples older than ``span`` (and any from the future: a clock jumped back)."""
        q = self._items
        while q and q[0][0] < now - self.span:
            q.popleft()
        while q and q[-1][0] > now:
            q.pop()

    def count(self) -> int:
        return len(self._items)

    def mean(self) -> float:
        return sum(v for _, v in self._items) / len(self._items) if self._items else math.nan

    def max(self) -> float:
        return max(v for _, v in self._items) if self._items else math.nan

    def quantile(self, q: float) -> float:
        """The ``q`` quantile (nearest rank) of the window's values; NaN if empty."""
        if not self._items:
            return math.nan
        vals = sorted(v for _, v in self._items)
        return vals[min(len(vals) - 1, max(0, math.ceil(q * len(vals)) - 1))]


class ControllerNode(Node):
    """``quadnn_controller``; raises :class:`ConfigError` from the constructor on a bad config."""

    def __init__(self, argv: Sequence[str] | None = None) -> None:
        """``argv``: the command line whose ``--params-file`` files must set something for
        this node (:func:`~quadnn_ros.ros_params.check_params_files`); None skips the check."""
        super().__init__(CONTROLLER_NODE, automatically_declare_parameters_from_overrides=False)
        try:
            if argv is not None:
                check_params_files(argv, self.get_fully_qualified_name())
            self._declare_all()
            unknown = unknown_overrides(self)
            if unknown:
                raise self._unknown_error(unknown[0])
            self._settings = self.load_settings()
            self._topics = self._read_topics()
            self._output_params = read_config(self, OutputParams, source=NODE_NAME)
            self._vehicle_profile = vehicle_profile(self._output_params.vehicle_profile, argv)
        except ConfigError:
            self.destroy_node()
            raise
        s = self._settings
        self._loop = ControlLoop.from_settings(s)
        self._due: float | None = None  # trigger pose: the node-clock time a tick fell due
        self._pose_rx = Window()
        self._periods = Window()
        self._compute = Window()
        # pose-in -> wrench-out inside the node: from taking the newest pose a command used to
        # the return of its publish (wall s; includes the wait for the tick with trigger timer)
        self._pose_to_cmd = Window()
        self._newest_pose_wall: float | None = None
        self._pose_since_tick = False
        self._last_log: dict[str, tuple[float, int]] = {}
        if s.node.stale_timeout != STALE_DEFAULT:
            self.get_logger().warning("stale_timeout is deprecated: set failsafe.stale_timeout "
                                      f"(using {s.failsafe.stale_timeout:g} s)")

        t = self._topics
        # No default QoS-event handlers: each is one more waitable in every executor cycle
        # (profiled under a 1 kHz flood, the wait-set work cost more than the estimator), and a
        # best-effort, volatile subscriber is compatible with every publisher anyway.
        quiet_pub = PublisherEventCallbacks(use_default_callbacks=False)
        self._sub = self.create_subscription(
            PoseStamped, t.pose, self._on_pose, profile(POSE),
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
        # the command channel (parameter output); cmd/wrench is published with every output
        ctx = OutputContext(self, t, self._vehicle_profile, s.node.control_rate,
                            self._loop.controller.board_damping)
        self._si_record = WrenchOutput(ctx)
        try:
            name = self._output_params.output
            self._output: Output = self._si_record if name == "wrench" \
                else make_output(name, ctx)
        except ConfigError:
            self.destroy_node()
            raise
        self._pub_ref = self.create_publisher(PoseStamped, t.reference, profile(REFERENCE),
                                              event_callbacks=quiet_pub)
        self._pub_dist = self.create_publisher(Vector3Stamped, t.disturbance,
                                               profile(DISTURBANCE_ESTIMATE),
                                               event_callbacks=quiet_pub)
        self._pub_status = self.create_publisher(DiagnosticArray, t.status, profile(STATUS),
                                                 event_callbacks=quiet_pub)
        self._pub_tick = self.create_publisher(TimeReference, t.tick, profile(TICK),
                                               event_callbacks=quiet_pub)
        # source = "<node> config <k>": k accepted live changes so far (replay --check applies
        # the recorded /parameter_events by it)
        self._config_version = 0
        self._n_requests = 0  # requests applied to the flight phases (counted on quadnn/tick)
        self._tick_phase = ""  # the phase the tick source names
        self._n_refused_inputs = 0  # malformed goals and trajectories
        self._tick_msg = TimeReference()
        self._n_poses = 0  # poses taken from the subscription (counted on quadnn/tick)
        self._wrench_out = 0.0  # wall time the last wrench publish returned
        self._newest_pose_stamp: Any = None  # header.stamp (Time) of the newest accepted pose
        self._srv_reset = self.create_service(Trigger, "~/reset", self._on_reset)
        self._srv_adapt = self.create_service(SetBool, "~/set_adaptation", self._on_set_adaptation)
        self._create_flight_interface(t, quiet_pub)
        self._timer = self.create_timer(1.0 / s.node.control_rate, self._on_timer)
        # trigger pose: fires pose_wait after a tick fell due if no pose came (else cancelled);
        # it exists only with that trigger (a cancelled timer is still in every wait set)
        self._fallback: Timer | None = None
        if s.node.trigger == "pose":
            self._fallback = self._make_fallback(s.node.pose_wait)
        self._status_timer = self.create_timer(STATUS_PERIOD, self._on_status)
        # Registered after every declaration, so they see only live changes.
        self.add_on_set_parameters_callback(self._validate_change)
        self.add_post_set_parameters_callback(self._apply_change)
        self.get_logger().info(
            f"controller {s.node.controller} at {s.node.control_rate:g} Hz ({s.node.trigger} "
            f"trigger), reference {s.trajectory.name}, poses on {self._sub.topic_name} "
            f"({'NED' if s.node.mocap_is_ned else 'ENU'}, frame "
            f"{s.node.frame_id or 'any'!r}), output {self._output.name} (commands recorded on "
            f"{self._si_record.topic_name}), status on {self._pub_status.topic_name}, clock "
            f"{CLOCK.name + ' (use_sim_time)' if self._sim_time() else 'wall'}")

    def destroy_node(self) -> None:
        """Stop the output's stream and heartbeat first (the law stops with the node)."""
        output = getattr(self, "_output", None)
        if output is not None:
            output.stop("node shutdown")
        super().destroy_node()

    @property
    def lean_spin(self) -> bool:
        """Whether :func:`~quadnn_ros.waiting.spin_lean` can spin this node: with the
        ``wrench`` output (no flight stack behind it). A stack output's link and arming
        handshake run on rclpy's executor (its futures, its callback groups)."""
        return self._output is self._si_record

    def _make_fallback(self, pose_wait: float) -> Timer:
        timer = self.create_timer(max(pose_wait, 1e-4), self._on_fallback)
        timer.cancel()
        return timer

    def _sim_time(self) -> bool:
        return bool(self.get_parameter("use_sim_time").value)

    # -- parameters ----------------------------------------------------------------------------
    def _declare_all(self) -> None:
        """Declare every parameter; a rejected ``--params-file`` value -> ConfigError."""
        for prefix, cls in block_classes():
            self._declare(cls, prefix)
        self._declare(NodeConfig, "")
        self._declare(OutputParams, "", read_only=True)
        self._declare(TopicNames, TOPICS_PREFIX, read_only=True)
        self._declare(EstimatorParams, ESTIMATOR_PREFIX)
        self._declare(FailsafeParams, FAILSAFE_PREFIX)
        self._declare(OutputLimits, LIMITS_PREFIX)
        self._declare(ReferenceSelect, REFERENCE_PREFIX)
        self._declare(PhaseParams, PHASES_PREFIX)
        for key, (spec, users) in reference_specs().items():
            name = f"{REFERENCE_PREFIX}{key}"
            d = descriptor(spec, name)
            d.description = f"{d.description} (reference.type: {', '.join(users)})"
            default = list(spec.default) if spec.kind == "double_array" else spec.default
            try:
                self.declare_parameter(name, default, d)
            except ParameterException as exc:
                raise self._override_error(name, spec) or ConfigError(
                    NODE_NAME, name, one_line(exc)) from None
        self._block_names = set(block_names())
        self._structural = structural_names()
        self._estimator_names = set(estimator_names())

    def _read_topics(self) -> TopicNames:
        """The ``topics.*`` parameters (read-only, so read once at start-up)."""
        try:
            return read_config(self, TopicNames, TOPICS_PREFIX, source=NODE_NAME)
        except ConfigError as exc:
            raise ConfigError(NODE_NAME, f"{TOPICS_PREFIX}{exc.key}", exc.message) from None

    def _declare(self, cls: type, prefix: str, *, read_only: bool = False) -> list[str]:
        try:
            return declare_config(self, cls, prefix, read_only=read_only)
        except ParameterException as exc:
            raise self._declare_error(cls, prefix, exc) from None

    def _override_value(self, name: str) -> Any:
        overrides: dict[str, Parameter] = getattr(self, "_parameter_overrides", {}) or {}
        return plain(overrides[name].value) if name in overrides else None

    def _override_error(self, name: str, spec: ParamSpec) -> ConfigError | None:
        """The core's message for the params-file value rclpy refused (None if it passes)."""
        value = self._override_value(name)
        if value is None:
            return None
        try:
            coerce(spec, value, NODE_NAME)
        except ConfigError as exc:
            return ConfigError(NODE_NAME, name, exc.message)
        return None

    def _declare_error(self, cls: type, prefix: str, exc: Exception) -> ConfigError:
        for spec in specs(cls):
            found = self._override_error(f"{prefix}{spec.key}", spec)
            if found is not None:
                return found
        return ConfigError(NODE_NAME, "<params file>", one_line(exc))

    def _unknown_error(self, name: str) -> ConfigError:
        declared = list(self.list_parameters([], 0).names)
        near = difflib.get_close_matches(name, declared, n=1)
        hint = f"; did you mean '{near[0]}'?" if near else ""
        return ConfigError(NODE_NAME, name, f"unknown parameter (not declared by {NODE_NAME})"
                                            f"{hint}")

    def load_settings(self, pending: Mapping[str, Any] | None = None) -> Settings:
        """Validate and build the whole configuration from the current parameter values with
        ``pending`` (name -> value) applied on top. Raises :class:`ConfigError` naming the
        parameter."""
        ov = dict(pending or {})
        return build_settings(lambda name: ov[name] if name in ov
                              else self.get_parameter(name).value)

    def _validate_change(self, params: list[Parameter]) -> SetParametersResult:
        if any(p.name == "flight" for p in params):
            reason = "flight is fixed at start-up (restart the node to change it)"
            self.get_logger().warning(f"parameter change refused: {reason}")
            return SetParametersResult(successful=False, reason=reason)
        try:
            self.load_settings({p.name: p.value for p in params})
        except ConfigError as exc:
            reason = one_line(exc)
            self.get_logger().warning(f"parameter change refused: {reason}")
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _apply_change(self, params: list[Parameter]) -> None:
        names = {p.name for p in params}
        old, new = self._settings, self.load_settings()
        self._settings = new
        self._config_version += 1
        self._loop.reconfigure(new, names, block_names=self._block_names,
                               structural=self._structural,
                               estimator_names=self._estimator_names)
        self._log_events()
        if new.node.control_rate != old.node.control_rate:
            self._timer.timer_period_ns = round(1e9 / new.node.control_rate)
        if new.node.pose_wait != old.node.pose_wait and self._fallback is not None:
            self._fallback.timer_period_ns = round(1e9 * max(new.node.pose_wait, 1e-4))
        if new.node.trigger != old.node.trigger:
            self._due = None
            if self._fallback is not None:
                self.destroy_timer(self._fallback)
                self._fallback = None
            if new.node.trigger == "pose":
                self._fallback = self._make_fallback(new.node.pose_wait)
        self.get_logger().info(f"parameters changed: {', '.join(sorted(names))}")

    # -- callbacks -----------------------------------------------------------------------------
    def _now(self) -> tuple[Any, float]:
        now = self.get_clock().now()
        return now, now.nanoseconds * 1e-9

    def _on_pose(self, msg: PoseStamped) -> None:
        """One pose, then the ones already queued behind it: a wait cycle of the executor costs
        more than a pose, so a flood is taken in batches. With ``trigger: pose`` a due tick
        runs right after the newest of them."""
        self._take_pose(msg)
        self._drain_poses(POSE_QUEUE_DEPTH - 1)
        if self._due is not None:
            if self._fallback is not None:
                self._fallback.cancel()
            self._due = None
            self._run_tick(drain=False)  # the queue was just taken

    def _drain_poses(self, limit: int) -> None:
        """Take up to ``limit`` queued poses now (also at each tick: the executor may run a
        ready timer before a ready subscription, and the tick must see the newest frame)."""
        for _ in range(limit):
            with self._sub.handle:
                taken = self._sub.handle.take_message(PoseStamped, False)
            if taken is None:
                return
            self._take_pose(taken[0])

    def _take_pose(self, msg: PoseStamped) -> None:
        wall = time.perf_counter()
        self._n_poses += 1
        now = self._now()[1]
        stamp, p, q = pose_from_msg(msg, ned=self._settings.node.mocap_is_ned)
        outcome = self._loop.on_pose(now, stamp, p, q, msg.header.frame_id)
        if outcome.accepted:
            self._pose_rx.add(now)
            self._newest_pose_stamp = msg.header.stamp
            self._newest_pose_wall = wall
            self._pose_since_tick = True
        self._log_events()

    def _log_events(self) -> None:
        for ev in self._loop.take_events():
            if ev.key is None:
                self._log(ev)
            else:
                self._log_throttled(ev)

    def _log(self, ev: Event, more: str = "") -> None:
        # one call site per severity: rclpy refuses a severity change between calls from a line
        log = self.get_logger()
        if ev.level == "error":
            log.error(f"{ev.text}{more}")
        elif ev.level == "warning":
            log.warning(f"{ev.text}{more}")
        else:
            log.info(f"{ev.text}{more}")

    def _log_throttled(self, ev: Event) -> None:
        """One line per ``ev.key`` per REJECT_LOG_PERIOD (wall time: logging only)."""
        key = str(ev.key)
        wall = time.monotonic()
        last, suppressed = self._last_log.get(key, (-math.inf, 0))
        if wall - last < REJECT_LOG_PERIOD:
            self._last_log[key] = (last, suppressed + 1)
            return
        self._last_log[key] = (wall, 0)
        self._log(ev, f" ({suppressed} more since the last report)" if suppressed else "")

    def _on_timer(self) -> None:
        if self._settings.node.trigger == "pose":
            if self._due is None:
                self._due = self._now()[1]
                if self._fallback is not None:
                    self._fallback.reset()
            return
        self._run_tick()

    def _on_fallback(self) -> None:
        if self._fallback is not None:
            self._fallback.cancel()
        if self._due is not None:
            self._due = None
            self._run_tick()

    def _run_tick(self, *, drain: bool = True) -> None:
        wall0 = time.perf_counter()
        if drain:
            self._drain_poses(POSE_QUEUE_DEPTH)
        now, t = self._now()
        out = self._loop.tick(t)
        if out is not None:  # the command first, the bookkeeping after
            self._publish(now.to_msg(), out)
            if self._pose_since_tick and self._newest_pose_wall is not None:  # a fresh pose
                self._pose_to_cmd.add(t, self._wrench_out - self._newest_pose_wall)
        self._pose_since_tick = False
        if self._loop.last_dt is not None:
            self._periods.add(t, self._loop.last_dt)
        self._log_events()
        self._compute.add(t, time.perf_counter() - wall0)

    def _publish(self, stamp: Any, out: TickOutput) -> None:
        # the stack's channel first (the command's latency), then the SI record
        if self._output is not self._si_record:
            self._output.send(stamp, out)
        self._si_record.send(stamp, out)
        self._wrench_out = time.perf_counter()
        if out.reference is not None:
            msg = reference_to_msg(out.t, out.reference)
            msg.header.stamp = stamp
            self._pub_ref.publish(msg)
        if out.d_hat is not None:
            msg = vector_to_msg(out.t, out.d_hat)
            msg.header.stamp = stamp
            self._pub_dist.publish(msg)
        if out.phase is not None:
            self._tick_phase = out.phase.value
        if self._newest_pose_stamp is not None:
            tick = self._tick_msg
            tick.header.stamp = stamp
            tick.time_ref = self._newest_pose_stamp
            tick.source = tick_source(NODE_NAME, self._config_version, self._n_requests,
                                      self._tick_phase, self._n_poses)
            self._pub_tick.publish(tick)

    def _on_status(self) -> None:
        now, t = self._now()
        msg = DiagnosticArray()
        msg.header.stamp = now.to_msg()
        msg.status = [self._status(t)]
        self._pub_status.publish(msg)

    def _status(self, t: float) -> DiagnosticStatus:
        """The stack's status plus what only the node measures (rates and wall times)."""
        for w in (self._pose_rx, self._periods, self._compute, self._pose_to_cmd):
            w.prune(t)
        st = self._loop.status(t)
        values: dict[str, object] = {
            "controller": self._settings.node.controller,
            "reference": self._settings.trajectory.name,
            "trigger": self._settings.node.trigger,
            "output": self._output.name,
            **st.values,
            "mocap_rate_hz": self._pose_rx.count() / STATS_WINDOW,
            "loop_period_mean_s": self._periods.mean(),
            "loop_period_max_s": self._periods.max(),
            "compute_time_mean_s": self._compute.mean(),
            "compute_time_max_s": self._compute.max(),
            "pose_to_command_median_s": self._pose_to_cmd.quantile(0.5),
            "pose_to_command_p99_s": self._pose_to_cmd.quantile(0.99),
        }
        stack = self._output.stack_status()
        if stack is not None:
            values.update({"stack.armed": stack.armed, "stack.offboard": stack.offboard,
                           "stack.last_heard_s": math.nan if stack.last_heard is None
                           else stack.last_heard, "stack.detail": stack.detail})
        level = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN,
                 "error": DiagnosticStatus.ERROR}[st.level]
        return DiagnosticStatus(level=level, name=NODE_NAME, message=st.message,
                                hardware_id="quadnn",
                                values=[KeyValue(key=k, value=fmt(v)) for k, v in values.items()])

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        was = self._loop.reset()
        self._log_events()
        response.success = True
        response.message = (f"controller, estimator and failsafe reset (failsafe was "
                            f"{was.value})")
        self.get_logger().info(f"reset: {response.message}")
        return response

    def _on_set_adaptation(self, request: SetBool.Request,
                           response: SetBool.Response) -> SetBool.Response:
        self._loop.frozen = not request.data
        response.success = True
        response.message = "adaptation frozen" if self._loop.frozen else "adaptation running"
        self.get_logger().info(response.message)
        return response

    # -- commanded flight ------------------------------------------------------------------------
    def _create_flight_interface(self, t: TopicNames, quiet_pub: PublisherEventCallbacks) -> None:
        """The services, goal and trajectory topics of a commanded flight and the request
        record (with ``flight: fixed`` they answer with the refusal)."""
        self._pub_requests = self.create_publisher(DiagnosticStatus, t.requests,
                                                   profile(REQUESTS), event_callbacks=quiet_pub)
        # ~/arm and ~/disarm await the flight stack's answer: in their own callback group, so
        # that the ticks (the heartbeat) and the stack's status run while they wait
        stack_group = MutuallyExclusiveCallbackGroup()
        self._srv_arm = self.create_service(Trigger, ARM_SERVICE, self._on_arm,
                                            callback_group=stack_group)
        self._srv_takeoff = self.create_service(Trigger, TAKEOFF_SERVICE, self._on_takeoff)
        self._srv_land = self.create_service(Trigger, LAND_SERVICE, self._on_land)
        self._srv_disarm = self.create_service(Trigger, DISARM_SERVICE, self._on_disarm,
                                               callback_group=stack_group)
        self._srv_start = [self.create_service(Trigger, f"{START_SERVICE_PREFIX}{name}",
                                               partial(self._on_start, name))
                           for name in self._settings.trajectories]
        self._sub_goal = self.create_subscription(PoseStamped, t.goal, self._on_goal,
                                                  profile(GOAL))
        self._sub_trajectory = self.create_subscription(
            MultiDOFJointTrajectory, t.trajectory, self._on_trajectory, profile(TRAJECTORY))

    def request(self, action: str, **args: Any) -> Reply:
        """Apply a request now, at the node clock, on the newest poses (taken first), and
        record it with the stamp of the newest pose taken: ``quadnn replay --check`` feeds the
        poses up to that stamp, then re-applies it at the same time."""
        self._drain_poses(POSE_QUEUE_DEPTH)
        t = self._now()[1]
        reply = self._loop.request(t, action, **args)
        commanded = self._loop.commander is not None
        self._record(self._n_requests if commanded else None, t, action, args, reply)
        if commanded:
            self._n_requests += 1
        self._log_events()
        return reply

    def _record(self, index: int | None, t: float, action: str, args: Mapping[str, Any],
                reply: Reply) -> None:
        st = self._newest_pose_stamp
        pose_ns = None if st is None else int(st.sec) * 1_000_000_000 + int(st.nanosec)
        self._pub_requests.publish(request_to_msg(
            RequestRecord(index, t, action, dict(args), reply.ok, reply.message, pose_ns)))

    def _answer(self, response: Trigger.Response, action: str, **args: Any) -> Trigger.Response:
        reply = self.request(action, **args)
        response.success, response.message = reply.ok, reply.message
        return response

    async def _on_arm(self, request: Trigger.Request,
                      response: Trigger.Response) -> Trigger.Response:
        """``~/arm``: the flight stack's arming handshake first (the output asks the stack to
        arm and enter offboard and waits for its status; a refusal is answered with the
        stack's reason), then the commander's arm; if the commander refuses, the stack is
        asked to disarm again."""
        stack = await self._output.request_arm()
        if not stack.ok:
            response.success, response.message = False, f"flight stack: {stack.message}"
            self.get_logger().warning(f"arm refused: {response.message}")
            return response
        self._answer(response, "arm")
        if self._output is not self._si_record:
            if response.success:
                response.message = f"{response.message}; flight stack: {stack.message}"
            else:
                self._output.request_disarm()
                response.message = (f"{response.message}; flight stack armed ({stack.message})"
                                    ", disarm requested")
        return response

    def _on_takeoff(self, request: Trigger.Request,
                    response: Trigger.Response) -> Trigger.Response:
        """``~/takeoff`` to ``phases.takeoff_height``."""
        return self._answer(response, "takeoff")

    def _on_land(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        return self._answer(response, "land")

    async def _on_disarm(self, request: Trigger.Request,
                         response: Trigger.Response) -> Trigger.Response:
        """``~/disarm``: the commander's disarm (the law stops commanding thrust), then the
        flight stack's (its status confirms it)."""
        self._answer(response, "disarm")
        if self._output is not self._si_record:
            stack = await self._output.request_disarm()
            response.success = response.success and stack.ok
            response.message = f"{response.message}; flight stack: {stack.message}"
        return response

    def _on_start(self, name: str, request: Trigger.Request,
                  response: Trigger.Response) -> Trigger.Response:
        """``~/start/<name>``: the named trajectory of ``reference.*`` for
        ``phases.track_duration`` s (0: until the next request)."""
        duration = self._settings.phases.track_duration
        return self._answer(response, "track", trajectory=name,
                            duration=duration if duration > 0.0 else None)

    def _refuse_input(self, action: str, why: str) -> None:
        """A malformed goal or trajectory: refused before the flight phases see it."""
        t = self._now()[1]
        self.get_logger().warning(f"{action} refused: {why}")
        self._record(None, t, action, {}, Reply(False, f"{action} refused: {why}"))
        self._n_refused_inputs += 1

    def _frame_ok(self, action: str, frame_id: str) -> bool:
        want = self._settings.node.frame_id
        if not want or frame_id == want:
            return True
        self._refuse_input(action, f"header.frame_id {frame_id!r}, expected {want!r}")
        return False

    def _on_goal(self, msg: PoseStamped) -> None:
        if not self._frame_ok("goto", msg.header.frame_id):
            return
        try:
            goal, yaw = goal_from_msg(msg)
        except ValueError as exc:
            self._refuse_input("goto", str(exc))
            return
        self.request("goto", goal=goal, yaw=yaw)

    def _on_trajectory(self, msg: MultiDOFJointTrajectory) -> None:
        if not self._frame_ok("track", msg.header.frame_id):
            return
        try:
            path = trajectory_from_msg(msg)
        except ValueError as exc:
            self._refuse_input("track", str(exc))
            return
        self.request("track", trajectory=path)


def vehicle_profile(value: str, argv: Sequence[str] | None) -> Path | None:
    """The vehicle profile of parameter ``vehicle_profile``; '' = the last ``--params-file``
    of ``argv`` that has a ``quadnn_vehicle`` block (None if there is none)."""
    if value:
        path = Path(value)
        if not path.is_file():
            raise ConfigError(NODE_NAME, "vehicle_profile", f"{value!r}: no such file")
        return path
    found = None
    for flag, arg in itertools.pairwise(argv or ()):
        if flag == "--params-file":
            doc = read_yaml(Path(arg))
            if isinstance(doc, Mapping) and VEHICLE_BLOCK in doc:
                found = Path(arg)
    return found


def precheck_params_files(argv: list[str]) -> None:
    """Refuse, as one ConfigError, what rcl's own params-file parser would refuse with a
    multi-line log (an unreadable file, invalid YAML, a list mixing ints and doubles)."""
    for flag, path in itertools.pairwise(argv):
        if flag != "--params-file":
            continue
        doc = read_yaml(Path(path))
        blocks = doc.values() if isinstance(doc, Mapping) else ()
        for block in blocks:
            params = block.get("ros__parameters") if isinstance(block, Mapping) else None
            for key, value in flatten(params if isinstance(params, Mapping) else {}).items():
                if isinstance(value, list) and len({type(v) for v in value}) > 1:
                    raise ConfigError(path, key, f"list {value!r} mixes types (write every "
                                      "item as a double, e.g. 3.0)")


USAGE = f"""usage: controller [-h] --ros-args [--params-file FILE] [-p NAME:=VALUE] [-r __ns:=/NS]

The {NODE_NAME} node: {POSE.name} (PoseStamped, ENU) in, {WRENCH.name} (WrenchStamped, FLU) out
at control_rate on the node clock; -p output:=px4_rates|px4_thrust_torque flies PX4 offboard
(px4_msgs, with the vehicle profile: docs/flying.md). Topic names are relative:
-r __ns:=/uav1 moves them under /uav1. A params file keyed '{params_key(NODE_NAME)}:' applies
under any namespace.
With -p flight:=commanded it waits on the floor for ~/arm, ~/takeoff, ~/start/<name>, goals
on {GOAL.name}, trajectories on {TRAJECTORY.name}, ~/land and ~/disarm (Trigger services).
  -h, --help   show this help and exit (the node is not started)
Example: controller --ros-args --params-file params/controller.yaml -p use_sim_time:=true"""


def main(args: list[str] | None = None) -> int:
    """Entry point of ``controller``: 0 on a clean shutdown, 2 on a bad configuration."""
    argv = sys.argv if args is None else args
    if usage_requested(argv):
        print(USAGE)
        return 0
    try:
        precheck_params_files(argv)
    except ConfigError as exc:
        print(one_line(exc), file=sys.stderr)
        return EXIT_BAD_CONFIG
    try:
        rclpy.init(args=args)
    except Exception as exc:  # rcl's command-line / params-file parser
        print(f"{NODE_NAME}: cannot start: {one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_CONFIG
    node: ControllerNode | None = None
    try:
        node = ControllerNode(argv)
        if node.lean_spin:
            spin_lean(node)
        else:
            rclpy.spin(node)
    except ConfigError as exc:
        print(one_line(exc), file=sys.stderr)
        return EXIT_BAD_CONFIG
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


__all__ = ["ControllerNode", "NodeConfig", "ReferenceSelect", "Settings", "main"]


if __name__ == "__main__":
    sys.exit(main())
