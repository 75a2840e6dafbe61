"""Test rig for the controller node: a params file, the node as a subprocess, a DDS peer.

The node runs as ``.venv/bin/controller --ros-args --params-file FILE`` in its own process on
a random ``ROS_DOMAIN_ID`` in 100-200 (localhost discovery only). The test side is an rclpy node
in its own context on the same domain, spun by a background executor thread: it publishes mocap
poses and records what the controller publishes. Every wait polls a condition against a deadline
(DDS discovery takes 45 ms to 3 s here, docs/design.md section 8): no fixed sleeps.

With ``sim_clock`` the rig is the clock: each ``/clock`` message advances sim time by
``clock_step`` and the poses are published from the same callback, right after the clock, every
``1 / pose_rate`` of sim time and stamped with it, so what the node sees is a deterministic
function of sim time (wall pacing only sets how fast it runs).
``NODE_PARAMS_YAML`` holds the node's own parameters (to add to ``params/controller.yaml`` once
the CLI's reader knows the node keys ``failsafe``, ``limits``, ``max_stamp_offset``; the
top-level ``stale_timeout`` there is a deprecated alias of ``failsafe.stale_timeout``).
"""

from __future__ import annotations

import copy
import os
import random
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from msg_bridge import interfaces as ifc

REPO = Path(__file__).resolve().parents[1]
CONTROLLER_EXE = Path(sys.executable).parent / "controller"
NODE = ifc.CONTROLLER_NODE

#: The node parameters to add to params/controller.yaml (under quadnn_controller:
#: ros__parameters:); the values are the node's defaults.
NODE_PARAMS_YAML = """\
control_rate: 45.0                # Hz, command timer on the node clock (use_sim_time aware)
mocap_is_ned: false               # true: the mocap streams NED/FRD poses, not ENU/FLU
max_stamp_offset: 0.5             # s, |pose stamp - node clock| beyond this -> rejected
failsafe:                         # quadnn_core.failsafe.FailsafeParams (NOMINAL/HOLD/DISARMED)
  stale_timeout: 0.1              # s, newest accepted pose older than this -> HOLD
  disarm_timeout: 2.0             # s, older than this -> DISARMED (zero thrust until ~/reset)
  descent_fraction: 0.03          # HOLD thrust = (1 - this) x recent hover thrust
  hover_time_constant: 1.0        # s, low-pass of the law's thrust used in HOLD
  recover_frames: 3               # fresh poses in a row that end HOLD
limits:                           # quadnn_core.guards.OutputLimits (X layout, 1.363 N rotors)
  thrust_max: 5.4519075           # N, T clamped to [0, thrust_max]
  torque_max: [0.19275403818258985, 0.19275403818258985, 0.04361526]  # N m, |tau_i| <= this
reference:                        # t_ref = node clock - stamp of the first accepted pose
  type: hover                     # clelia | hover | figure8 | descend_climb
  # Flat union of every trajectory's fields; only those of `type` are used. NED, SI.
  position: [0.0, 0.0, -1.0]      # hover: m (z = -height)
  r: 1.3                          # clelia: m, sphere radius
  z_c: -2.2                       # clelia: m, NED z of the sphere centre
  speed: 1.0                      # clelia: m/s
  rho0: 0.0                       # clelia: rad
  freq_ratio: 0.25                # clelia: k
  A: 1.0                          # figure8: m, half-width along x
  B: 1.0                          # figure8: m, full width along y
  period: 8.0                     # figure8: s
  centre: [0.0, 0.0, -1.5]        # figure8: m
  x0: 0.0                         # descend_climb: m
  y0: 0.0                         # descend_climb: m
  h_high: 1.0                     # descend_climb: m
  h_low: 0.05                     # descend_climb: m
  t_hold0: 5.0                    # descend_climb: s
  t_down: 8.0                     # descend_climb: s
  t_low: 6.0                      # descend_climb: s
  t_up: 8.0                       # descend_climb: s
estimator:                        # quadnn_core.estimation.EstimatorParams
  max_dt: 0.1                     # s, larger stamp gap resets the differencing
  min_dt: 1.0e-4                  # s, smaller stamp step is a duplicate
  max_speed: 20.0                 # m/s, position outlier gate
  max_rate: 35.0                  # rad/s, attitude outlier gate
  max_quat_norm_error: 0.01       # | |q| - 1 | beyond this is rejected
  velocity_filter: 1.0            # low-pass alpha on v and Omega (1 = raw difference)
"""


def deep_merge(base: dict[str, Any], extra: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``extra`` merged in, recursively (copies; inputs untouched)."""
    out = copy.deepcopy(base)
    for k, v in extra.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def write_params(path: Path, overrides: Mapping[str, Any] | None = None, *,
                 node_params: bool = True) -> Path:
    """A params file: the shipped controller.yaml (+ the node block) with ``overrides`` merged
    into ``ros__parameters``."""
    shipped = yaml.safe_load((REPO / "params" / "controller.yaml").read_text())
    params = shipped[ifc.params_key(NODE)]["ros__parameters"]
    if node_params:
        params = deep_merge(params, yaml.safe_load(NODE_PARAMS_YAML))
    params = deep_merge(params, overrides or {})
    path.write_text(yaml.safe_dump({ifc.params_key(NODE): {"ros__parameters": params}},
                               sort_keys=False))
    return path


def random_domain() -> int:
    """A random ``ROS_DOMAIN_ID`` in 100-200, from this pytest-xdist worker's own share of that
    range (``make test`` runs several workers): two tests running at once never meet."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw")
    k = int(worker) if worker.isdigit() else 0
    n = max(1, int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))
    lo, hi = 100 + k * 101 // n, 100 + (k + 1) * 101 // n - 1
    return random.SystemRandom().randint(lo, max(lo, hi))


def ros_env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    return env


def run_controller_to_exit(params: Path, timeout: float = 20.0) -> subprocess.CompletedProcess:
    """Run the node on a bad params file and wait for it to exit (killed on timeout)."""
    cmd = [str(CONTROLLER_EXE), "--ros-args", "--params-file", str(params)]
    proc = subprocess.Popen(cmd, env=ros_env(random_domain()), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


@contextmanager
def controller_process(params: Path, domain: int,
                       extra_args: tuple[str, ...] = ()) -> Iterator[subprocess.Popen]:
    """The node running on ``params``; SIGINT then SIGKILL on exit, always."""
    cmd = [str(CONTROLLER_EXE), "--ros-args", "--params-file", str(params), *extra_args]
    log = params.with_suffix(".log").open("w")
    proc = subprocess.Popen(cmd, env=ros_env(domain), stdout=log, stderr=subprocess.STDOUT)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        log.close()


def wait_until(cond: Callable[[], Any], timeout: float, what: str,
               proc: subprocess.Popen | None = None) -> Any:
    """Poll ``cond`` until truthy (returned) or fail after ``timeout`` s, naming ``what``."""
    deadline = time.monotonic() + timeout
    while True:
        got = cond()
        if got:
            return got
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"controller exited with {proc.returncode} while waiting "
                                 f"for {what}")
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.005)


def status_values(msg: Any) -> dict[str, str]:
    """The KeyValue list of the first DiagnosticStatus as a dict."""
    return {kv.key: kv.value for kv in msg.status[0].values}


def status_where(r: Any, timeout: float = 5.0, **want: str) -> dict[str, str]:
    """The first status published from now on whose values match ``want``
    (keys with dots: pass them as ``**{...}``)."""
    n = r.status.count()

    def match() -> dict[str, str] | None:
        for _, msg in r.status.since(n):
            v = status_values(msg)
            if all(v.get(k) == x for k, x in want.items()):
                return v
        return None

    return wait_until(match, timeout, f"status with {want}", r.proc)


def parse_list(text: str) -> list[float]:
    return [float(x) for x in text.strip("[]").split(",")]


@dataclass
class Received:
    """Messages with their arrival time (monotonic s)."""

    items: list[tuple[float, Any]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def add(self, msg: Any) -> None:
        with self.lock:
            self.items.append((time.monotonic(), msg))

    def count(self) -> int:
        with self.lock:
            return len(self.items)

    def since(self, n: int) -> list[tuple[float, Any]]:
        with self.lock:
            return list(self.items[n:])

    def last(self) -> Any:
        with self.lock:
            return self.items[-1][1] if self.items else None


class Rig:
    """The DDS peer of the node under test (own context, background executor).

    ``pose_enu`` is the position the pose stream publishes (ENU, m), ``pose_q`` its attitude
    quaternion (ENU/FLU ``[x, y, z, w]``, level by default); ``publish_poses`` switches it on and
    off. With ``sim_clock`` the rig also publishes ``/clock`` from a wall timer, advancing it by
    ``clock_step`` s per message (``clock_running`` pauses it, :meth:`jump_clock` sets it), and
    the pose stream is published from that callback at ``pose_rate`` of sim time (see the module
    docstring); otherwise poses come from a wall timer at ``pose_rate``, stamped with the wall
    clock. :meth:`inject` queues one extra pose for the next publication instant.
    """

    def __init__(self, domain: int, *, pose_rate: float = 100.0, sim_clock: bool = False,
                 clock_step: float = 0.002) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped, Vector3Stamped, WrenchStamped
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter_client import AsyncParameterClient
        from rosgraph_msgs.msg import Clock
        from std_srvs.srv import SetBool, Trigger

        from quadnn_ros.qos import profile

        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("controller_test_rig", context=self.context)
        self.pose_enu = (0.0, 0.0, 1.0)
        self.pose_q = (0.0, 0.0, 0.0, 1.0)
        self.publish_poses = False
        self.poses_sent = 0
        self.last_pose_stamp_ns: int | None = None
        self.stream_stamps_ns: deque[int] = deque(maxlen=100_000)  # the stream's pose stamps
        self.sim_time_ns = 1_000_000_000  # starts at 1 s
        self.clock_running = True
        self._clock_step_ns = round(clock_step * 1e9)
        self._pose_period_ns = round(1e9 / pose_rate)
        self._sim = sim_clock
        self._injected: list[tuple[int | None, float, tuple[float, ...] | None,
                                   tuple[float, ...] | None]] = []
        self._jump_to: int | None = None
        self._lock = threading.Lock()
        self.wrench, self.status, self.reference, self.disturbance = (
            Received(), Received(), Received(), Received())
        n = self.node
        self.pose_pub = n.create_publisher(PoseStamped, ifc.POSE.name, profile(ifc.POSE))
        # every message kept: a deeper queue than the node's publishers
        for topic, cls, got in ((ifc.WRENCH, WrenchStamped, self.wrench),
                                (ifc.STATUS, DiagnosticArray, self.status),
                                (ifc.REFERENCE, PoseStamped, self.reference),
                                (ifc.DISTURBANCE_ESTIMATE, Vector3Stamped, self.disturbance)):
            n.create_subscription(cls, topic.name, got.add, profile(topic, depth=50))
        node = ifc.fully_qualified(NODE)
        self.reset_client = n.create_client(Trigger, f"{node}/reset")
        self.adapt_client = n.create_client(SetBool, f"{node}/set_adaptation")
        self.params = AsyncParameterClient(n, node)
        self._PoseStamped = PoseStamped
        if sim_clock:
            self._Clock = Clock
            self.clock_pub = n.create_publisher(Clock, ifc.CLOCK.name, profile(ifc.CLOCK))
            n.create_timer(clock_step, self._on_clock)
        else:
            n.create_timer(1.0 / pose_rate, self._on_pose_timer)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(n)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:  # the context was shut down under us at teardown
            pass

    def now_ns(self) -> int:
        """The time the rig stamps poses with: sim time, or the wall (system) clock."""
        return self.sim_time_ns if self._sim else self.node.get_clock().now().nanoseconds

    def jump_clock(self, t_ns: int) -> None:
        """Set sim time to ``t_ns`` at the next clock message (backwards allowed)."""
        with self._lock:
            self._jump_to = t_ns

    def inject(self, *, offset: float = 0.0, stamp_ns: int | None = None,
               pos: tuple[float, ...] | None = None, q: tuple[float, ...] | None = None) -> None:
        """Queue one pose for the next publication instant: stamped ``stamp_ns`` (default: now
        plus ``offset`` s), at ``pos`` / ``q`` (default: the stream's)."""
        with self._lock:
            self._injected.append((stamp_ns, offset, pos, q))

    def _on_clock(self) -> None:
        from builtin_interfaces.msg import Time

        with self._lock:
            jump, self._jump_to = self._jump_to, None
        if jump is not None:
            self.sim_time_ns = jump
        elif self.clock_running:
            self.sim_time_ns += self._clock_step_ns
        else:
            return
        t = self.sim_time_ns
        self.clock_pub.publish(self._Clock(clock=Time(sec=t // 1_000_000_000,
                                                      nanosec=t % 1_000_000_000)))
        if t % self._pose_period_ns < self._clock_step_ns:
            self._publish_stream(t)

    def _on_pose_timer(self) -> None:
        self._publish_stream(self.now_ns())

    def _publish_stream(self, t_ns: int) -> None:
        with self._lock:
            injected, self._injected = self._injected, []
        if self.publish_poses:
            self._publish(t_ns, self.pose_enu, self.pose_q)
            self.last_pose_stamp_ns = t_ns
            self.stream_stamps_ns.append(t_ns)
        for stamp_ns, offset, pos, q in injected:
            stamp = stamp_ns if stamp_ns is not None else t_ns + round(offset * 1e9)
            self._publish(stamp, pos or self.pose_enu, q or self.pose_q)

    def _publish(self, t_ns: int, pos: tuple[float, ...], q: tuple[float, ...]) -> None:
        from builtin_interfaces.msg import Time

        msg = self._PoseStamped()
        msg.header.stamp = Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)
        msg.header.frame_id = "world"
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(c) for c in pos)
        o = msg.pose.orientation
        o.x, o.y, o.z, o.w = (float(c) for c in q)
        self.pose_pub.publish(msg)
        self.poses_sent += 1

    def call(self, future: Any, timeout: float, what: str) -> Any:
        wait_until(future.done, timeout, what)
        return future.result()

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)
        self._thread.join(timeout=2.0)


@contextmanager
def rig(domain: int, **kwargs: Any) -> Iterator[Rig]:
    r = Rig(domain, **kwargs)
    try:
        yield r
    finally:
        r.close()
