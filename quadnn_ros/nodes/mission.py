"""The mission runner node ``quadnn_mission``: a mission file flown through the controller's
ROS interface (what ``make run`` does; an operator's script would do the same).

The steps of ``params/missions/*.yaml`` (:func:`quadnn_core.control.mission.parse_mission`) are
sent by :class:`~quadnn_core.control.mission.MissionRunner`, each once the previous one has
reached its phase, as the controller's own calls: ``arm``, ``takeoff``, ``land``, ``disarm`` ->
``~/arm`` ... (``std_srvs/Trigger``); ``track`` (a name) -> ``~/start/<name>``; ``goto`` -> a
``PoseStamped`` on the goal topic. A step's arguments are set first as the controller's
parameters (``takeoff.height`` -> ``phases.takeoff_height``, ``track.duration`` ->
``phases.track_duration``): live changes, so a bag records them and ``replay --check`` applies
them. The phase is read from ``quadnn/tick`` (every command names it), and only from a tick
that counts every request sent so far (``requests N``), so a step never sees the phase from
before its own request. ``wait`` runs on the node clock (sim time with ``use_sim_time``).

Parameters: ``mission`` (the mission file), ``summary_path`` (JSON of the outcome; '' none).
Exit codes: 0 the mission is done, 1 it failed (a refusal, a disarm), 2 bad input.
"""

from __future__ import annotations

import json
import sys
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.task import Future
from sensor_msgs.msg import TimeReference
from std_srvs.srv import Trigger

from msg_bridge.commands import goal_to_msg
from msg_bridge.interfaces import (
    ARM_SERVICE,
    CONTROLLER_NODE,
    DISARM_SERVICE,
    GOAL,
    LAND_SERVICE,
    MISSION_NODE,
    START_SERVICE_PREFIX,
    TAKEOFF_SERVICE,
    TICK,
    node_service,
    parse_tick_source,
)
from quadnn_core.config import ConfigError
from quadnn_core.control.mission import MissionRunner
from quadnn_core.control.phases import Phase, Reply
from quadnn_core.control.settings import PHASES_PREFIX
from quadnn_ros.qos import profile

POLL_PERIOD = 0.02  # s on the node clock
SERVICES = {"arm": ARM_SERVICE, "takeoff": TAKEOFF_SERVICE, "land": LAND_SERVICE,
            "disarm": DISARM_SERVICE}
#: A step's argument -> the controller parameter it is set as before the call.
ARGUMENT_PARAMS = {("takeoff", "height"): "takeoff_height",
                   ("track", "duration"): "track_duration"}


class MissionNode:
    """Sends the mission's steps (see the module) from a timer on the node clock."""

    def __init__(self, node: Node, mission: Path) -> None:
        from quadnn_tools.cli import load_mission

        self.node = node
        steps, _phases = load_mission(mission)  # the phases block is the controller's
        self.runner = MissionRunner(steps, self._send)
        self.clients: dict[str, Any] = {}  # by service name
        self.params = AsyncParameterClient(node, CONTROLLER_NODE)
        self.pub_goal = node.create_publisher(PoseStamped, GOAL.name, profile(GOAL))
        self.sub_tick = node.create_subscription(TimeReference, TICK.name, self._on_tick,
                                                 profile(TICK))
        self.phase: Phase | None = None
        self.tick_requests: int | None = None
        self.base: int | None = None  # requests the controller had counted before ours
        self.sent = 0
        self.ops: deque[tuple[str, Any]] = deque()
        self.pending: tuple[str, Future] | None = None
        self.finished = False
        self.timer = node.create_timer(POLL_PERIOD, self._poll)

    def _on_tick(self, msg: TimeReference) -> None:
        _k, n, phase, _poses = parse_tick_source(msg.source)
        if n is None or phase is None:
            return
        if self.base is None:
            self.base = n
        self.tick_requests, self.phase = n, Phase(phase)

    def _send(self, t: float, action: str, **args: Any) -> Reply:
        """The step as operations for the poll (parameters first, then the request)."""
        for (act, arg), name in ARGUMENT_PARAMS.items():
            if act == action and arg in args:
                value = args[arg]
                self.ops.append(("param", (f"{PHASES_PREFIX}{name}",
                                           0.0 if value is None else float(value))))
        if action == "track":
            name = args["trajectory"]
            if not isinstance(name, str):
                return Reply(False, "track: the runner starts named trajectories only")
            self.ops.append(("call", (action, node_service(
                CONTROLLER_NODE, f"{START_SERVICE_PREFIX}{name}"))))
        elif action == "goto":
            self.ops.append(("goal", (args["goal"], args.get("yaw"))))
        else:
            self.ops.append(("call", (action, node_service(CONTROLLER_NODE,
                                                           SERVICES[action]))))
        self.node.get_logger().info(f"step {action} {dict(args) or ''}".rstrip())
        return Reply(True, "sent")

    def _start(self, kind: str, what: Any) -> None:
        if kind == "param":
            name, value = what
            self.pending = (f"set {name} = {value}",
                            self.params.set_parameters([Parameter(name, value=value)]))
        elif kind == "call":
            action, srv = what
            if srv not in self.clients:
                self.clients[srv] = self.node.create_client(Trigger, srv)
            cli = self.clients[srv]
            self.pending = (action, cli.call_async(Trigger.Request()))
            self.sent += 1
        else:
            goal, yaw = what
            self.pub_goal.publish(goal_to_msg(np.asarray(goal, dtype=np.float64),
                                              None if yaw is None else float(yaw)))
            self.sent += 1

    def _check(self, what: str, result: Any) -> None:
        results = getattr(result, "results", None)
        if results is not None:  # SetParameters
            if not results[0].successful:
                self.runner.failed = f"{what}: {results[0].reason}"
        elif not result.success:
            self.runner.failed = f"{what}: {result.message}"
        else:
            self.node.get_logger().info(f"{what}: {result.message}")

    def _poll(self) -> None:
        if self.finished:
            return
        if self.pending is not None:
            what, fut = self.pending
            if not fut.done():
                return
            self.pending = None
            self._check(what, fut.result())
        if self.runner.failed is None and self.ops:
            self._start(*self.ops.popleft())
            return
        fresh = (self.base is not None and self.tick_requests is not None
                 and self.tick_requests >= self.base + self.sent)
        if self.runner.failed is None and fresh and self.phase is not None:
            self.runner.poll(self.node.get_clock().now().nanoseconds * 1e-9, self.phase)
        if self.runner.done or self.runner.failed is not None:
            self.finished = True
            log = self.node.get_logger()
            if self.runner.failed:
                log.error(f"mission failed: {self.runner.failed}")
            else:
                log.info("mission done")

    def summary(self) -> dict[str, Any]:
        return {"done": self.runner.done, "failed": self.runner.failed,
                "log": self.runner.log}


def main(argv: list[str] | None = None) -> int:
    """Console script ``mission``: ``mission --ros-args -p mission:=FILE``."""
    args = list(sys.argv if argv is None else argv)
    rclpy.init(args=args)
    node = rclpy.create_node(MISSION_NODE)
    code = 2
    out = ""
    runner: MissionNode | None = None
    try:
        path = str(node.declare_parameter("mission", "").value)
        out = str(node.declare_parameter("summary_path", "").value)
        try:
            if not path:
                raise ConfigError(MISSION_NODE, "mission", "expected a mission file")
            runner = MissionNode(node, Path(path))
        except (ConfigError, OSError) as exc:
            print(f"{MISSION_NODE}: error: {exc}", file=sys.stderr)
            return 2
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not runner.finished:
            executor.spin_once(timeout_sec=0.1)
        code = 0 if runner.runner.done else 1
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 130
    finally:
        if out and runner is not None:
            Path(out).write_text(json.dumps(runner.summary(), indent=2) + "\n")
        node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
