"""The controller node in the test process, on a clock the test steps: no subprocess, no wall time.

rclpy is initialised in this process with the node's own command line (``--params-file FILE
-p use_sim_time:=true``) on a random domain with discovery off
(``ROS_AUTOMATIC_DISCOVERY_RANGE=OFF``: nothing outside this process is seen), the
:class:`~quadnn_ros.nodes.controller.ControllerNode` is built as its ``main()`` builds it, and a
peer node in the same context is the rest of the world: it publishes ``/clock`` and the mocap
poses, records what the controller publishes and calls its services and parameter services.
One SingleThreadedExecutor spins both in the test's own thread until no callback is ready,
after every clock step (Fast DDS delivers between endpoints of one process inside
``publish()``). So what the node does is a function of the sim time and of what was
published, not of the machine's speed or load: every time a test asserts is sim time, and a
test waits for sim time to pass, never for the wall clock.

Each ``/clock`` message advances sim time by ``clock_step``; the pose stream is published every
``1 / pose_rate`` of sim time, stamped with it, once the node has taken that clock: a tick due
then is ready before the poses, the order that is worst for the node (see
:meth:`InProcessRig.step`). :class:`ros_helpers_controller.Rig` does the same over DDS with
``sim_clock``; the subprocess tests keep it for what only a separate process shows.
"""

from __future__ import annotations

import os
import random
from collections import deque
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ros_helpers_controller import NODE, status_values, write_params

from msg_bridge import interfaces as ifc


@dataclass
class Recorded:
    """Messages with the sim time (ns) at which they arrived."""

    items: list[tuple[int, Any]] = field(default_factory=list)

    def add(self, t_ns: int, msg: Any) -> None:
        self.items.append((t_ns, msg))

    def count(self) -> int:
        return len(self.items)

    def since(self, n: int) -> list[tuple[int, Any]]:
        return list(self.items[n:])

    def last(self) -> Any:
        return self.items[-1][1] if self.items else None


class InProcessRig:
    """The controller node and its peer in one process, on a stepped sim clock.

    ``pose_enu`` (ENU, m) and ``pose_q`` (ENU/FLU ``[x, y, z, w]``) are what the stream
    publishes while ``publish_poses``; :meth:`inject` queues one extra pose for the next
    stream instant; :meth:`jump_clock` sets the clock at the next step. ``node`` is the
    controller itself (read-only use: the tests assert on what it publishes).
    """

    def __init__(self, params: Path, *, extra_args: tuple[str, ...] = (),
                 clock_step: float = 0.002, pose_rate: float = 100.0,
                 start_ns: int = 1_000_000_000) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped, Vector3Stamped, WrenchStamped
        from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient
        from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import TimeReference
        from std_srvs.srv import SetBool, Trigger

        from quadnn_ros.nodes.controller import ControllerNode

        self._rclpy = rclpy
        # discovery off for this context only (read at init; other tests' peers need theirs)
        saved = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE")
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"
        try:
            rclpy.init(args=["controller", "--ros-args", "--params-file", str(params),
                             "-p", "use_sim_time:=true", *extra_args],
                       domain_id=random.SystemRandom().randint(100, 200))
        finally:
            if saved is None:
                del os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]
            else:
                os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = saved
        self.node: Any = None
        try:
            self.node = ControllerNode()
        except BaseException:
            rclpy.try_shutdown()
            raise
        # no parameter services, no default QoS-event handlers: each is one more waitable in
        # every wait of the executor
        # (and on the wall clock: the peer is the clock; -p use_sim_time applies to every node)
        self.peer = rclpy.create_node(
            "controller_test_peer", start_parameter_services=False,
            parameter_overrides=[Parameter("use_sim_time", value=False)])
        self.sim_time_ns = start_ns
        self.clock_step_ns = round(clock_step * 1e9)
        self._pose_period_ns = round(1e9 / pose_rate)
        self.clock_running = True
        self._jump_to: int | None = None
        self.pose_enu: tuple[float, ...] = (0.0, 0.0, 1.0)
        self.pose_q: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0)
        self.publish_poses = False
        self.pose_frame = ifc.WORLD  # header.frame_id of the poses
        self.poses_sent = 0
        #: poses published in the latest step (after its timers: a status then does not count
        #: them yet)
        self.poses_this_step = 0
        self.last_pose_stamp_ns: int | None = None
        self.stream_stamps_ns: deque[int] = deque(maxlen=100_000)
        self._injected: list[tuple[int | None, float, tuple[float, ...] | None,
                                   tuple[float, ...] | None]] = []
        self.wrench, self.status, self.reference, self.disturbance, self.tick = (
            Recorded(), Recorded(), Recorded(), Recorded(), Recorded())
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        p = self.peer
        quiet_sub = SubscriptionEventCallbacks(use_default_callbacks=False)
        quiet_pub = PublisherEventCallbacks(use_default_callbacks=False)
        self._PoseStamped, self._Clock = PoseStamped, Clock
        self.pose_pub = p.create_publisher(PoseStamped, ifc.POSE.name, qos_profile_sensor_data,
                                           event_callbacks=quiet_pub)
        self.clock_pub = p.create_publisher(Clock, ifc.CLOCK.name, 10, event_callbacks=quiet_pub)
        for msg_type, topic, rec in (
                (WrenchStamped, ifc.WRENCH.name, self.wrench),
                (DiagnosticArray, ifc.STATUS.name, self.status),
                (PoseStamped, ifc.REFERENCE.name, self.reference),
                (Vector3Stamped, ifc.DISTURBANCE_ESTIMATE.name, self.disturbance),
                (TimeReference, ifc.TICK.name, self.tick)):
            p.create_subscription(msg_type, topic, self._recorder(rec), reliable,
                                  event_callbacks=quiet_sub)
        self.reset_client = p.create_client(Trigger, f"/{NODE}/reset")
        self.adapt_client = p.create_client(SetBool, f"/{NODE}/set_adaptation")
        self.params = AsyncParameterClient(p, f"/{NODE}")
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.executor.add_node(p)
        self._publish_clock()  # the node's clock reads start_ns from here on

    def _recorder(self, rec: Recorded) -> Callable[[Any], None]:
        return lambda msg: rec.add(self.sim_time_ns, msg)

    # -- running ----------------------------------------------------------------------------
    def spin_idle(self, limit: int = 100_000) -> int:
        """Run ready callbacks until none is ready (the clock does not move); their number."""
        from rclpy.executors import TimeoutException

        # rclpy's generator raises TimeoutException once after handing out the last ready
        # callback of a wait, without waiting again: idle is a fresh wait that finds nothing
        # (an async callback awaiting a future is handed out at every wait: resuming it is
        # not progress)
        n, empty = 0, 0
        while empty < 2:
            try:
                handler, _, _ = self.executor.wait_for_ready_callbacks(timeout_sec=0.0)
            except TimeoutException:
                empty += 1
                continue
            handler()
            if handler.exception() is not None:
                raise handler.exception()
            if not handler.done():  # a coroutine callback still awaiting: not progress
                empty += 1
                continue
            empty = 0
            n += 1
            if n >= limit:
                raise AssertionError(f"still busy after {limit} callbacks")
        return n

    def _publish_clock(self) -> None:
        from builtin_interfaces.msg import Time

        t = self.sim_time_ns
        self.clock_pub.publish(self._Clock(clock=Time(sec=t // 1_000_000_000,
                                                      nanosec=t % 1_000_000_000)))

    def step(self) -> None:
        """One clock message, the stream's poses due at it, then every callback.

        The poses are published once the node's clock has taken the new time, so a tick due at
        it is ready before they are: rclpy's executor runs a ready timer before a ready
        subscription of the same wait, and the tick must take the queued poses itself to
        compute on the newest one (the interleaving that is worst for the node, every step).
        """
        if self._jump_to is not None:
            self.sim_time_ns, self._jump_to = self._jump_to, None
        elif self.clock_running:
            self.sim_time_ns += self.clock_step_ns
        else:
            self.spin_idle()
            return
        self._publish_clock()
        t = self.sim_time_ns
        self._run_until_clock(t)
        before = self.poses_sent
        if t % self._pose_period_ns < self.clock_step_ns:
            self._publish_stream(t)
        self.poses_this_step = self.poses_sent - before
        self.spin_idle()

    def _run_until_clock(self, t_ns: int, limit: int = 100) -> None:
        """Run ready callbacks one by one until the node's clock reads ``t_ns``."""
        from rclpy.executors import TimeoutException

        clock = self.node.get_clock()
        for _ in range(limit):
            if clock.now().nanoseconds == t_ns:
                return
            try:
                handler, _, _ = self.executor.wait_for_ready_callbacks(timeout_sec=0.0)
            except TimeoutException:
                continue
            handler()
            if handler.exception() is not None:
                raise handler.exception()
        raise AssertionError(f"the node's clock never took {ifc.CLOCK.name} = {t_ns} ns")

    def advance(self, seconds: float) -> None:
        """Let ``seconds`` of sim time pass."""
        end = self.sim_time_ns + round(seconds * 1e9)
        while self.sim_time_ns < end:
            self.step()

    def until(self, cond: Callable[[], Any], seconds: float, what: str) -> Any:
        """Step the clock until ``cond()`` is truthy (returned); fail after ``seconds`` of sim
        time, naming ``what``."""
        end = self.sim_time_ns + round(seconds * 1e9)
        while True:
            got = cond()
            if got:
                return got
            if self.sim_time_ns >= end:
                raise AssertionError(f"no {what} within {seconds} s of sim time")
            self.step()

    def call(self, future: Any, what: str) -> Any:
        """Spin (the clock stands still) until ``future`` is done; its result."""
        for _ in range(1000):
            if future.done():
                return future.result()
            self.spin_idle()
        raise AssertionError(f"{what}: no answer")

    # -- the stream ---------------------------------------------------------------------------
    def jump_clock(self, t_ns: int) -> None:
        """Set sim time to ``t_ns`` at the next step (backwards allowed)."""
        self._jump_to = t_ns

    def inject(self, *, offset: float = 0.0, stamp_ns: int | None = None,
               pos: tuple[float, ...] | None = None, q: tuple[float, ...] | None = None) -> None:
        """Queue one pose for the next stream instant: stamped ``stamp_ns`` (default: now plus
        ``offset`` s), at ``pos`` / ``q`` (default: the stream's)."""
        self._injected.append((stamp_ns, offset, pos, q))

    def _publish_stream(self, t_ns: int) -> None:
        injected, self._injected = self._injected, []
        if self.publish_poses:
            self.publish_pose(t_ns, self.pose_enu, self.pose_q)
            self.last_pose_stamp_ns = t_ns
            self.stream_stamps_ns.append(t_ns)
        for stamp_ns, offset, pos, q in injected:
            stamp = stamp_ns if stamp_ns is not None else t_ns + round(offset * 1e9)
            self.publish_pose(stamp, pos or self.pose_enu, q or self.pose_q)

    def publish_pose(self, t_ns: int, pos: tuple[float, ...] = (0.0, 0.0, 1.0),
                     q: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0)) -> None:
        """Publish one pose stamped ``t_ns`` now (no callback runs until the next spin)."""
        from builtin_interfaces.msg import Time

        msg = self._PoseStamped()
        msg.header.stamp = Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)
        msg.header.frame_id = self.pose_frame
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(c) for c in pos)
        o = msg.pose.orientation
        o.x, o.y, o.z, o.w = (float(c) for c in q)
        self.pose_pub.publish(msg)
        self.poses_sent += 1

    # -- what the node says -------------------------------------------------------------------
    def status_where(self, seconds: float = 2.0, **want: str) -> dict[str, str]:
        """The first status published from now on whose values match ``want`` (within
        ``seconds`` of sim time; keys with dots: pass them as ``**{...}``)."""
        n = self.status.count()

        def match() -> dict[str, str] | None:
            for _, msg in self.status.since(n):
                v = status_values(msg)
                if all(v.get(k) == x for k, x in want.items()):
                    return v
            return None

        return self.until(match, seconds, f"status with {want}")

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=0.0)
        self.peer.destroy_node()
        if self.node is not None:
            self.node.destroy_node()
        self._rclpy.try_shutdown()


@contextmanager
def inprocess_node(tmp_path: Path, overrides: Mapping[str, Any] | None = None, *,
                   node_params: bool = True, **kwargs: Any) -> Iterator[InProcessRig]:
    """The node on the example params file (plus ``overrides``), with its peer."""
    params = write_params(tmp_path / "controller.yaml", overrides, node_params=node_params)
    r = InProcessRig(params, **kwargs)
    try:
        yield r
    finally:
        r.close()


def stamp_s(msg: Any) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
