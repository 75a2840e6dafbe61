"""The ROS interfaces of quadnn, declared once: node names, topics, their types and QoS.

Plain data (no rclpy import, so the ROS-free tools and the launch file can read it);
:mod:`quadnn_ros.qos` turns a :class:`QoS` into an rclpy ``QoSProfile``. docs/design.md
section 7 describes the same interfaces in prose. Every module that names a topic or a node
imports it from here (``test/test_layers.py`` checks it).

A topic's :class:`QoS` is the profile its publishers offer; a subscriber uses it too, with a
deeper queue where it must not drop a burst (the recorder's ``queue_depth``). History is
always keep-last ``depth``.

Topic names are relative (``mocap/pose``), so ``--ros-args -r __ns:=/uav1`` moves a whole
vehicle (``/uav1/mocap/pose``); ``/clock`` and ``/parameter_events`` are global. In the root
namespace they resolve to the names the nodes have always used (``/mocap/pose``), so bags
recorded before keep their topics. A tool reading a bag looks a relative name up under any one
namespace (:func:`find_topic`).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from dataclasses import dataclass, field
from fnmatch import fnmatchcase
from typing import NamedTuple

from quadnn_core.config import param
from quadnn_core.control.settings import BODY_FRAME, NODE_NAME, WORLD_FRAME
from quadnn_core.vehicles.mavlink import AUTOPILOTS

# -- node names --------------------------------------------------------------------------------

#: The controller node. The core names its configuration errors by it and cannot import this
#: module (it is the lower layer), so the one literal lives in quadnn_core.control.settings.
CONTROLLER_NODE = NODE_NAME
SIM_NODE = "quadnn_sim"
#: The sim's frames (REP-103): poses in WORLD_FRAME (ENU), the body BODY_FRAME (FLU). The
#: controller's ``frame_id`` defaults to WORLD_FRAME (the core's literal: it names the default).
WORLD, BODY = WORLD_FRAME, BODY_FRAME
RECORDER_NODE = "quadnn_recorder"
#: The node ``quadnn replay BAG`` (without ``--check``) publishes the bag from.
REPLAY_NODE = "quadnn_replay"


def fully_qualified(node: str, namespace: str = "/") -> str:
    """``/ns/name`` of a node (how parameter services and ``/parameter_events`` name it)."""
    return resolve(node, namespace)


def params_key(node: str) -> str:
    """The ``--params-file`` key of a node under any namespace (``/**/quadnn_controller``)."""
    return f"/**/{node}"


def key_matches(key: str, fqn: str) -> bool:
    """Whether a ``--params-file`` node key applies to the node ``fqn`` (``/ns/name``), as rcl
    reads it: a key without a leading ``/`` is in the root namespace, ``*`` stands for one
    name token and ``**`` for any number of them (``/**``, ``/**/name``, ``/uav*/name``)."""
    want = [t for t in (key if key.startswith("/") else f"/{key}").split("/") if t]
    have = [t for t in fqn.split("/") if t]

    def match(i: int, j: int) -> bool:
        if i == len(want):
            return j == len(have)
        if want[i] == "**":
            return any(match(i + 1, k) for k in range(j, len(have) + 1))
        return j < len(have) and fnmatchcase(have[j], want[i]) and match(i + 1, j + 1)

    return match(0, 0)


def resolve(name: str, namespace: str = "/") -> str:
    """A relative topic or node name under ``namespace`` (an absolute one is kept)."""
    if name.startswith("/"):
        return name
    return f"{namespace.rstrip('/')}/{name}"


def namespace_of(fqn: str) -> str:
    """The namespace of a fully qualified name (``/uav1/quadnn_controller`` -> ``/uav1``)."""
    head = fqn.rsplit("/", 1)[0]
    return head or "/"


def find_topic(available: Iterable[str], name: str) -> str | None:
    """The recorded topic ``name`` denotes: an absolute name exactly; a relative one as
    ``/name`` or, failing that, under exactly one namespace (``/uav1/name``).

    ``None`` when nothing matches; ``ValueError`` naming the candidates when a relative name
    matches under several namespaces.
    """
    have = set(available)
    if name.startswith("/"):
        return name if name in have else None
    if f"/{name}" in have:
        return f"/{name}"
    under = sorted(t for t in have if t.endswith(f"/{name}"))
    if len(under) > 1:
        raise ValueError(f"topic {name!r} is recorded under several namespaces "
                         f"({', '.join(under)}): name one")
    return under[0] if under else None


# -- QoS ---------------------------------------------------------------------------------------

BEST_EFFORT, RELIABLE = "best_effort", "reliable"
VOLATILE, TRANSIENT_LOCAL = "volatile", "transient_local"


@dataclass(frozen=True)
class QoS:
    """A keep-last QoS profile as plain data (the names are rclpy's policy names, lower case)."""

    reliability: str  # BEST_EFFORT | RELIABLE
    depth: int  # keep-last history depth, messages
    durability: str = VOLATILE  # VOLATILE | TRANSIENT_LOCAL

    def __post_init__(self) -> None:
        if self.reliability not in (BEST_EFFORT, RELIABLE):
            raise ValueError(f"reliability {self.reliability!r}: expected {BEST_EFFORT!r} or "
                             f"{RELIABLE!r}")
        if self.durability not in (VOLATILE, TRANSIENT_LOCAL):
            raise ValueError(f"durability {self.durability!r}: expected {VOLATILE!r} or "
                             f"{TRANSIENT_LOCAL!r}")
        if isinstance(self.depth, bool) or not isinstance(self.depth, int) or self.depth < 1:
            raise ValueError(f"depth {self.depth!r}: expected an integer >= 1")


#: Sensor data: best effort (a subscriber of it matches any publisher), a bounded queue.
SENSOR_DATA = QoS(BEST_EFFORT, 10)


@dataclass(frozen=True)
class Topic:
    """One topic: its default name, message type (``pkg/msg/Name``) and offered QoS."""

    name: str
    type: str
    qos: QoS
    doc: str


# -- topics ------------------------------------------------------------------------------------

POSE = Topic("mocap/pose", "geometry_msgs/msg/PoseStamped", SENSOR_DATA,
             "mocap poses, world ENU / body FLU, stamped with the capture time (controller in, "
             "sim out); keep-last 10 bounds the controller's queue under a flood")
WRENCH = Topic("cmd/wrench", "geometry_msgs/msg/WrenchStamped", QoS(RELIABLE, 1),
               "the controller's command, body FLU: force.z = collective thrust T [N], torque "
               "[N m] (controller out, sim in); keep-last 1: only the newest command counts")
REFERENCE = Topic("quadnn/reference", "geometry_msgs/msg/PoseStamped", QoS(RELIABLE, 10),
                  "the controller's reference pose, world ENU")
DISTURBANCE_ESTIMATE = Topic("quadnn/disturbance_estimate", "geometry_msgs/msg/Vector3Stamped",
                             QoS(RELIABLE, 10), "the NN output d_hat, world ENU [m/s^2]")
STATUS = Topic("quadnn/status", "diagnostic_msgs/msg/DiagnosticArray", QoS(RELIABLE, 10),
               "the controller's diagnostics at 2 Hz")
TICK = Topic("quadnn/tick", "sensor_msgs/msg/TimeReference", QoS(RELIABLE, 10),
             "at every command: header.stamp = the command's stamp, time_ref = stamp of the "
             "newest pose it used, source = '<node> config <k> requests <n> poses <m>' (k live "
             "changes, n requests applied, m poses taken so far; quadnn replay --check)")


def tick_source(node: str, config: int, requests: int = 0, phase: str = "",
                poses: int | None = None) -> str:
    """``TimeReference.source`` of a tick: ``'<node> config <k> requests <n> [poses <m>]
    [phase <p>]'`` (``poses``: the poses the node has taken from its subscription, so a
    replay sees a pose its queue dropped; ``phase`` only in a commanded flight)."""
    head = f"{node} config {config} requests {requests}"
    if poses is not None:
        head = f"{head} poses {poses}"
    return f"{head} phase {phase}" if phase else head


class TickSource(NamedTuple):
    """What a tick's source counts (None: not recorded; older nodes wrote fewer fields)."""

    config: int | None  # live parameter changes accepted
    requests: int | None  # requests applied to the flight phases
    phase: str | None
    poses: int | None  # poses taken from the subscription


def parse_tick_source(text: str) -> TickSource:
    """The counts of a tick's source (a bag of an older node has ``'<node> config <k>'``
    only, or no ``poses``)."""
    words = str(text).split()
    found: dict[str, str] = {}
    for key, value in itertools.pairwise(words):
        if key in ("config", "requests", "phase", "poses"):
            found.setdefault(key, value)

    def count(key: str) -> int | None:
        v = found.get(key, "")
        return int(v) if v.isdigit() else None

    return TickSource(count("config"), count("requests"), found.get("phase"), count("poses"))


GOAL = Topic("cmd/goal", "geometry_msgs/msg/PoseStamped", QoS(RELIABLE, 10),
             "go-to goal of a commanded flight, world ENU (yaw from the orientation; "
             "controller in)")
TRAJECTORY = Topic("cmd/trajectory", "trajectory_msgs/msg/MultiDOFJointTrajectory",
                   QoS(RELIABLE, 10),
                   "a trajectory to fly from now: points with time_from_start, transforms[0] "
                   "(world ENU), velocities and accelerations (world ENU; optional) "
                   "(controller in)")
REQUESTS = Topic("quadnn/requests", "diagnostic_msgs/msg/DiagnosticStatus", QoS(RELIABLE, 100),
                 "every operator request of a commanded flight (service, goal, trajectory) "
                 "with its answer: level OK accepted / WARN refused, name = action, message = "
                 "the answer, values = index and arguments (quadnn replay --check)")
GROUND_TRUTH = Topic("sim/ground_truth", "nav_msgs/msg/Odometry", QoS(RELIABLE, 100),
                     "the sim's true state at each control tick: pose world ENU, twist body FLU")
DISTURBANCE = Topic("sim/disturbance", "geometry_msgs/msg/Vector3Stamped", QoS(RELIABLE, 100),
                    "the true lumped disturbance d of eq. (8) w.r.t. the controller's model, "
                    "world ENU [m/s^2]")
SIM_STATUS = Topic("sim/status", "diagnostic_msgs/msg/DiagnosticArray", QoS(RELIABLE, 10),
                   "the sim's diagnostics at 2 Hz wall: lag behind the wall clock, real-time "
                   "factor, commands received and their age per vehicle")
CLOCK = Topic("/clock", "rosgraph_msgs/msg/Clock", QoS(RELIABLE, 100),
              "sim time, published by the sim (lockstep and realtime) or by quadnn replay "
              "--clock; a reliable publisher also serves rclpy's best-effort clock subscription")
PARAMETER_EVENTS = Topic("/parameter_events", "rcl_interfaces/msg/ParameterEvent",
                         QoS(RELIABLE, 1000),
                         "rcl's parameter changes of every node (rclpy's own profile); recorded "
                         "so that quadnn replay --check applies live changes")

#: Every quadnn topic (the recorder's default ``topics``).
TOPICS: tuple[Topic, ...] = (POSE, WRENCH, REFERENCE, DISTURBANCE_ESTIMATE, STATUS, TICK,
                             REQUESTS, GOAL, TRAJECTORY, GROUND_TRUTH, DISTURBANCE, SIM_STATUS,
                             CLOCK, PARAMETER_EVENTS)
#: What the controller publishes (the closed loop's recorder waits for these first).
CONTROLLER_OUTPUTS: tuple[Topic, ...] = (WRENCH, REFERENCE, DISTURBANCE_ESTIMATE, STATUS, TICK,
                                         REQUESTS)

# -- the controller's services (std_srvs/Trigger; relative to the node: ~/name) ----------------

#: Flight-phase requests of ``flight: commanded``; each answers with the reason of a refusal.
ARM_SERVICE, TAKEOFF_SERVICE, LAND_SERVICE, DISARM_SERVICE = "~/arm", "~/takeoff", "~/land", \
    "~/disarm"
#: ``~/start/<name>``: fly the named trajectory of ``reference.*`` (clelia, figure8, hover, ...).
START_SERVICE_PREFIX = "~/start/"
#: The mission runner (``make run``'s operator: it calls the controller's services).
MISSION_NODE = "quadnn_mission"


def node_service(node: str, service: str) -> str:
    """A node's private service (``~/arm``) as a peer names it, relative (``quadnn_controller/
    arm``: resolved in the peer's namespace, so a vehicle's runner finds its controller)."""
    return f"{node}/{service.removeprefix('~/')}"


def by_name(name: str) -> Topic | None:
    """The quadnn topic of that (default) name, ``None`` for any other topic; a resolved name
    (``/mocap/pose``, ``/uav1/mocap/pose``) finds its topic too."""
    exact = next((t for t in TOPICS if t.name == name), None)
    if exact is not None or not name.startswith("/"):
        return exact
    return next((t for t in TOPICS if not t.name.startswith("/")
                 and name.endswith(f"/{t.name}")), None)


# -- the controller's topic parameters ---------------------------------------------------------

#: Prefix of the controller's :class:`TopicNames` parameters.
TOPICS_PREFIX = "topics."


@dataclass(frozen=True)
class TopicNames:
    """Topic names of the controller node (``topics.*``, read-only: fixed at start-up)."""

    pose: str = param(POSE.name, doc="geometry_msgs/PoseStamped in (sensor-data QoS)")
    wrench: str = param(WRENCH.name, doc="geometry_msgs/WrenchStamped out (FLU, reliable)")
    reference: str = param(REFERENCE.name, doc="geometry_msgs/PoseStamped out (ENU)")
    disturbance: str = param(DISTURBANCE_ESTIMATE.name,
                             doc="geometry_msgs/Vector3Stamped out: d_hat, world ENU, m/s^2")
    status: str = param(STATUS.name, doc="diagnostic_msgs/DiagnosticArray out, 2 Hz")
    tick: str = param(TICK.name,
                      doc="sensor_msgs/TimeReference out at every command: header.stamp = the "
                          "command's stamp, time_ref = stamp of the newest pose it used (for "
                          "quadnn replay --check)")
    goal: str = param(GOAL.name, doc="geometry_msgs/PoseStamped in: go-to goal (ENU)")
    trajectory: str = param(TRAJECTORY.name,
                            doc="trajectory_msgs/MultiDOFJointTrajectory in (ENU)")
    requests: str = param(REQUESTS.name,
                          doc="diagnostic_msgs/DiagnosticStatus out: each request and its answer")


# -- the controller's outputs ------------------------------------------------------------------

#: The controller's command channels (``output``); quadnn_ros.outputs maps each to its factory
#: (docs/flying.md).
OUTPUT_NAMES = ("wrench", "px4_rates", "px4_thrust_torque", "mavlink_rates", "crazyflie_rates")


@dataclass(frozen=True)
class MavlinkParams:
    """``mavlink.*`` of the controller node (read-only)."""

    url: str = param("udpout:127.0.0.1:14540",
                     doc="pymavlink connection to the autopilot: udpout:HOST:PORT (PX4 "
                         "SITL's offboard port 14540), tcp:HOST:PORT or a serial device")
    autopilot: str = param("px4", choices=AUTOPILOTS,
                           doc="px4 (OFFBOARD) or ardupilot (GUIDED_NOGPS)")
    target_system: int = param(1, lo=1, hi=255, doc="the autopilot's MAVLink system id")
    target_component: int = param(1, lo=0, hi=255, doc="the autopilot's component id")
    heartbeat_period: float = param(0.5, unit="s", lo=0.0, lo_open=True,
                                    doc="node time between two companion HEARTBEATs "
                                        "(sent from the tick)")


@dataclass(frozen=True)
class CrazyflieLinkParams:
    """``crazyflie.*`` of the controller node (read-only)."""

    uri: str = param("radio://0/80/2M/E7E7E7E7E7",
                     doc="cflib link URI: radio://0/CHANNEL/RATE/ADDRESS on a vehicle, "
                         "udp://HOST:PORT for the SITL or the test double")


@dataclass(frozen=True)
class OutputParams:
    """The controller's ``output`` and ``vehicle_profile`` parameters (read-only; what the node
    sends on, not what the law computes: a replay sets them aside like ``topics.*``)."""

    output: str = param("wrench", choices=OUTPUT_NAMES,
                        doc="command channel: wrench (WrenchStamped, SI), px4_rates, "
                            "px4_thrust_torque (PX4 offboard over uXRCE-DDS), mavlink_rates "
                            "(pymavlink, mavlink.*), crazyflie_rates (cflib, crazyflie.*); "
                            "the wrench topic is published with every output (the record)")
    vehicle_profile: str = param(
        "", doc="vehicle profile (params/vehicles/*.yaml) with the flight stack's constants; "
                "'' = the --params-file that has a quadnn_vehicle block, if any")
    mavlink: MavlinkParams = field(default_factory=MavlinkParams)
    crazyflie: CrazyflieLinkParams = field(default_factory=CrazyflieLinkParams)


# -- PX4 over uXRCE-DDS (px4_msgs, PX4 release 1.16) -------------------------------------------

#: The PX4 release whose message layouts and topic names interfaces/px4_msgs vendors. Since 1.16 a
#: message with ``MESSAGE_VERSION = N > 0`` has ``_vN`` appended to its topic name.
PX4_RELEASE = "1.16"
#: px4_ros_com's QoS for PX4's topics: best effort, transient local, keep last 1.
PX4_QOS = QoS(BEST_EFFORT, 1, TRANSIENT_LOCAL)

PX4_OFFBOARD_CONTROL_MODE = Topic(
    "/fmu/in/offboard_control_mode", "px4_msgs/msg/OffboardControlMode", PX4_QOS,
    "offboard heartbeat; its first true flag picks the setpoint message")
PX4_RATES_SETPOINT = Topic(
    "/fmu/in/vehicle_rates_setpoint", "px4_msgs/msg/VehicleRatesSetpoint", PX4_QOS,
    "body_rate mode: body FRD rates [rad/s], thrust_body normalised [-1, 1]")
PX4_THRUST_SETPOINT = Topic(
    "/fmu/in/vehicle_thrust_setpoint", "px4_msgs/msg/VehicleThrustSetpoint", PX4_QOS,
    "thrust_and_torque mode: normalised thrust, body FRD")
PX4_TORQUE_SETPOINT = Topic(
    "/fmu/in/vehicle_torque_setpoint", "px4_msgs/msg/VehicleTorqueSetpoint", PX4_QOS,
    "thrust_and_torque mode: normalised torque, body FRD")
PX4_TRAJECTORY_SETPOINT = Topic(
    "/fmu/in/trajectory_setpoint", "px4_msgs/msg/TrajectorySetpoint", PX4_QOS,
    "position/velocity/acceleration setpoint, local NED")
PX4_VEHICLE_COMMAND = Topic(
    "/fmu/in/vehicle_command", "px4_msgs/msg/VehicleCommand", PX4_QOS,
    "arming and mode requests (MAVLink COMMAND_LONG semantics)")
PX4_MOCAP_ODOMETRY = Topic(
    "/fmu/in/vehicle_mocap_odometry", "px4_msgs/msg/VehicleOdometry", PX4_QOS,
    "external pose for PX4's estimator, NED/FRD")
PX4_VEHICLE_COMMAND_ACK = Topic(
    "/fmu/out/vehicle_command_ack", "px4_msgs/msg/VehicleCommandAck", PX4_QOS,
    "PX4's answer to a VehicleCommand")
PX4_VEHICLE_STATUS = Topic(
    "/fmu/out/vehicle_status_v1", "px4_msgs/msg/VehicleStatus", PX4_QOS,
    "arming_state, nav_state (MESSAGE_VERSION 1 on 1.16, hence _v1)")
PX4_VEHICLE_ODOMETRY = Topic(
    "/fmu/out/vehicle_odometry", "px4_msgs/msg/VehicleOdometry", PX4_QOS,
    "PX4's estimate, NED/FRD")

#: Every PX4 topic quadnn may use (their types are interfaces/px4_msgs's messages).
PX4_TOPICS: tuple[Topic, ...] = (
    PX4_OFFBOARD_CONTROL_MODE, PX4_RATES_SETPOINT, PX4_THRUST_SETPOINT, PX4_TORQUE_SETPOINT,
    PX4_TRAJECTORY_SETPOINT, PX4_VEHICLE_COMMAND, PX4_MOCAP_ODOMETRY, PX4_VEHICLE_COMMAND_ACK,
    PX4_VEHICLE_STATUS, PX4_VEHICLE_ODOMETRY)

# -- vehicle profiles --------------------------------------------------------------------------

#: The block of a vehicle profile (params/vehicles/*.yaml) that holds the flight stack's
#: constants (quadnn_core.vehicles.VehicleParams); no node is named so, so rclpy ignores it.
VEHICLE_BLOCK = "quadnn_vehicle"


__all__ = [
    "ARM_SERVICE",
    "BEST_EFFORT",
    "BODY",
    "CLOCK",
    "CONTROLLER_NODE",
    "CONTROLLER_OUTPUTS",
    "DISARM_SERVICE",
    "DISTURBANCE",
    "DISTURBANCE_ESTIMATE",
    "GOAL",
    "GROUND_TRUTH",
    "LAND_SERVICE",
    "MISSION_NODE",
    "OUTPUT_NAMES",
    "PARAMETER_EVENTS",
    "POSE",
    "PX4_MOCAP_ODOMETRY",
    "PX4_OFFBOARD_CONTROL_MODE",
    "PX4_QOS",
    "PX4_RATES_SETPOINT",
    "PX4_RELEASE",
    "PX4_THRUST_SETPOINT",
    "PX4_TOPICS",
    "PX4_TORQUE_SETPOINT",
    "PX4_TRAJECTORY_SETPOINT",
    "PX4_VEHICLE_COMMAND",
    "PX4_VEHICLE_COMMAND_ACK",
    "PX4_VEHICLE_ODOMETRY",
    "PX4_VEHICLE_STATUS",
    "RECORDER_NODE",
    "REFERENCE",
    "RELIABLE",
    "REPLAY_NODE",
    "REQUESTS",
    "SENSOR_DATA",
    "SIM_NODE",
    "SIM_STATUS",
    "START_SERVICE_PREFIX",
    "STATUS",
    "TAKEOFF_SERVICE",
    "TICK",
    "TOPICS",
    "TOPICS_PREFIX",
    "TRAJECTORY",
    "TRANSIENT_LOCAL",
    "VEHICLE_BLOCK",
    "VOLATILE",
    "WORLD",
    "WRENCH",
    "CrazyflieLinkParams",
    "MavlinkParams",
    "OutputParams",
    "QoS",
    "TickSource",
    "Topic",
    "TopicNames",
    "by_name",
    "find_topic",
    "fully_qualified",
    "key_matches",
    "namespace_of",
    "node_service",
    "params_key",
    "parse_tick_source",
    "resolve",
    "tick_source",
]
