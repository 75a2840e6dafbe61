"""Commanded flight through the controller node's ROS interface (in process, on a stepped clock).

The services ``~/arm``, ``~/takeoff``, ``~/land``, ``~/disarm`` and ``~/start/<name>``, the
go-to goal topic and the trajectory topic, the phase parameters and the request record. The
flights use :class:`PlantRig`: the in-process rig with a test double of the vehicle in its
peer (the core's airframe integrated on the rig's sim clock with the node's newest
``/cmd/wrench``; its true pose is the mocap stream), so the tests depend on sim time only.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ros_helpers_controller import NODE, status_values, write_params
from ros_inprocess import InProcessRig, inprocess_node

from msg_bridge import interfaces as ifc

pytestmark = pytest.mark.timeout(240)

COMMANDED = {"flight": "commanded"}
HOVER_T = 0.247 * 9.81  # N, the example vehicle's weight (params/controller.yaml model)


def _trigger(r: InProcessRig, service: str) -> Any:
    """Call ``/quadnn_controller/<service>`` (Trigger); the clock runs while it is pending
    (the node answers at its next tick)."""
    from std_srvs.srv import Trigger

    cli = r.peer.create_client(Trigger, f"/{NODE}/{service}")
    fut = cli.call_async(Trigger.Request())
    return r.until(lambda: fut.done() and fut.result(), 1.0, f"an answer of ~/{service}")


class PlantRig(InProcessRig):
    """The in-process rig whose pose stream is a simulated vehicle's true pose (a test double
    of the sim node: the core's airframe, held command, ideal mocap)."""

    def __init__(self, params: Path, *, start_enu: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 **kwargs: Any) -> None:
        from diagnostic_msgs.msg import DiagnosticStatus
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from quadnn_core.airframe import Airframe
        from quadnn_core.sim.session import VehicleSession
        from quadnn_tools.params_files import load_scenario, resolve_run

        super().__init__(params, clock_step=0.005, **kwargs)
        run = resolve_run(load_scenario("hover"))
        air = Airframe(run.airframe)
        ned = np.array([start_enu[0], -start_enu[1], -start_enu[2]])
        self.t0_ns = self.sim_time_ns
        self.session = VehicleSession(air, air.initial_state(ned), np.random.default_rng(0),
                                      None)
        self.truth: list[tuple[float, np.ndarray]] = []  # (plant s, NED p)
        self.requests: list[Any] = []
        self.peer.create_subscription(DiagnosticStatus, ifc.REQUESTS.name, self.requests.append,
                                      QoSProfile(depth=100,
                                                 reliability=ReliabilityPolicy.RELIABLE))
        self.publish_poses = True
        self._set_pose()

    def _set_pose(self) -> None:
        from msg_bridge import frames

        x = self.session.state.vehicle()
        self.pose_enu = tuple(float(c) for c in frames.world_vec(x.p))
        self.pose_q = tuple(float(c) for c in frames.quaternion(
            frames.quaternion_of_rotation(x.R)))
        self.truth.append((self.session.t, x.p.copy()))

    def _publish_stream(self, t_ns: int) -> None:
        self.session.advance_to((t_ns - self.t0_ns) * 1e-9)
        self._set_pose()
        super()._publish_stream(t_ns)

    def step(self) -> None:
        from msg_bridge.messages import wrench_from_msg

        n = self.wrench.count()
        super().step()
        if self.wrench.count() > n:  # the newest command holds from now on
            self.session.advance_to((self.sim_time_ns - self.t0_ns) * 1e-9)
            self.session.set_command(wrench_from_msg(self.wrench.last())[1])

    def p_ned(self) -> np.ndarray:
        return self.session.state.vehicle().p

    def phase(self) -> str | None:
        msg = self.status.last()
        return None if msg is None else status_values(msg).get("phase")

    def wait_phase(self, phase: str, seconds: float) -> None:
        self.until(lambda: self.tick_phase() == phase, seconds, f"phase {phase}")

    def tick_phase(self) -> str | None:
        msg = self.tick.last()
        return None if msg is None else ifc.parse_tick_source(msg.source)[2]

    def publish(self, topic: str, msg: Any) -> None:
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        pubs = self.__dict__.setdefault("_pubs", {})
        if topic not in pubs:
            pubs[topic] = self.peer.create_publisher(
                type(msg), topic, QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
            self.spin_idle()
        pubs[topic].publish(msg)


def _airborne(tmp_path: Path, overrides: dict[str, Any] | None = None) -> PlantRig:
    """A node with flight phases over the plant, armed and hovering at 1 m."""
    params = write_params(tmp_path / "controller.yaml", {**COMMANDED, **(overrides or {})})
    r = PlantRig(params)
    try:
        r.advance(0.5)
        assert _trigger(r, "arm").success
        assert _trigger(r, "takeoff").success
        r.wait_phase("hover", 8.0)
        r.advance(1.0)
    except BaseException:
        r.close()
        raise
    return r


def test_the_services_answer_each_refusal_with_its_reason_and_walk_the_phases(
        tmp_path: Path) -> None:
    with inprocess_node(tmp_path, COMMANDED) as r:
        r.advance(0.1)
        no_pose = _trigger(r, "arm")
        assert not no_pose.success and "no valid pose estimate" in no_pose.message
        r.pose_enu = (0.0, 0.0, 0.0)  # on the floor, at rest
        r.publish_poses = True
        r.advance(0.3)
        early = _trigger(r, "takeoff")
        assert not early.success and "phase is idle, not armed" in early.message
        assert not _trigger(r, "land").success
        assert _trigger(r, "arm").success
        r.status_where(phase="armed")
        again = _trigger(r, "arm")
        assert not again.success and "phase is armed" in again.message
        assert _trigger(r, "takeoff").success
        r.status_where(phase="takeoff")
        assert _trigger(r, "land").success
        r.status_where(phase="land")
        off = _trigger(r, "disarm")
        assert off.success and "disarmed in the air" in off.message
        st = r.status_where(phase="idle")
        assert st["phase.transitions"] == "4"
        # the phase is on every tick too (bags): the newest says idle, and IDLE sends nothing
        assert ifc.parse_tick_source(r.tick.last().source)[2] == "idle"
        assert r.wrench.last().wrench.force.z == 0.0


def test_a_fixed_flight_refuses_the_flight_services(tmp_path: Path) -> None:
    with inprocess_node(tmp_path) as r:
        r.publish_poses = True
        r.advance(0.3)
        reply = _trigger(r, "arm")
        assert not reply.success and "fixed trajectory" in reply.message
        assert r.status_where(phase="fixed")


def test_phase_limits_are_node_parameters_checked_when_changed_live(tmp_path: Path) -> None:
    from rclpy.parameter import Parameter

    with inprocess_node(tmp_path, COMMANDED) as r:
        r.advance(0.1)
        ok = r.call(r.params.set_parameters([Parameter("phases.takeoff_height", value=0.5)]),
                    "set takeoff_height")
        assert ok.results[0].successful
        assert r.node._loop.commander.params.takeoff_height == 0.5
        bad = r.call(r.params.set_parameters(
            [Parameter("phases.fence_max", value=[1.0, 1.0, -20.0])]), "set fence_max")
        assert not bad.results[0].successful
        assert "phases.fence_max" in bad.results[0].reason
        assert "fence_min" in bad.results[0].reason
        fixed = r.call(r.params.set_parameters([Parameter("flight", value="fixed")]),
                       "set flight")
        assert not fixed.results[0].successful and "start-up" in fixed.results[0].reason


def test_go_to_1_m_sideways_arrives_within_3_cm_and_a_goal_outside_the_fence_is_refused(
        tmp_path: Path) -> None:
    from msg_bridge.commands import goal_to_msg, request_from_msg

    r = _airborne(tmp_path)
    try:
        start = r.p_ned().copy()
        goal = start + np.array([0.0, 1.0, 0.0])
        goal[2] = -1.0
        r.publish(ifc.GOAL.name, goal_to_msg(goal))
        r.wait_phase("track", 0.5)
        t_sent = r.sim_time_ns
        r.wait_phase("hover", 3.0)
        assert (r.sim_time_ns - t_sent) * 1e-9 <= 2.05  # a 1 m go-to within 2 s
        r.advance(0.2)
        assert np.linalg.norm(r.p_ned() - goal) < 0.03
        # a goal outside the fence: refused with the reason, the vehicle holds
        n = len(r.requests)
        r.publish(ifc.GOAL.name, goal_to_msg(np.array([50.0, 0.0, -1.0])))
        rec = r.until(lambda: r.requests[n:] and request_from_msg(r.requests[n]), 0.5,
                      "the refusal")
        assert not rec.ok and "outside the fence" in rec.message and "holding" in rec.message
        r.advance(1.0)
        assert r.tick_phase() == "hover"
        assert np.linalg.norm(r.p_ned() - goal) < 0.03
    finally:
        r.close()


def test_a_new_goal_mid_segment_is_followed_continuously(tmp_path: Path) -> None:
    from msg_bridge.commands import goal_to_msg
    from msg_bridge.messages import pose_from_msg

    r = _airborne(tmp_path)
    try:
        here = r.p_ned().copy()
        n_ref, n_cmd = r.reference.count(), r.wrench.count()
        r.publish(ifc.GOAL.name, goal_to_msg(here + np.array([2.0, 0.0, 0.0])))
        r.advance(0.8)  # mid-segment, moving
        r.publish(ifc.GOAL.name, goal_to_msg(here + np.array([0.0, 1.5, -0.3])))
        r.wait_phase("hover", 6.0)
        r.advance(0.5)
        refs = [pose_from_msg(m) for _, m in r.reference.since(n_ref)]
        t = np.array([s for s, _, _ in refs])
        p = np.array([q for _, q, _ in refs])
        v = np.diff(p, axis=0) / np.diff(t)[:, None]
        # the reference moves smoothly through the switch: its speed never jumps
        assert np.abs(np.diff(v, axis=0)).max() < 0.1
        assert np.linalg.norm(v, axis=1).max() > 0.5  # it was moving at the switch
        assert np.linalg.norm(r.p_ned() - (here + np.array([0.0, 1.5, -0.3]))) < 0.03
        cmds = [m.wrench for _, m in r.wrench.since(n_cmd)]
        thrust = np.array([w.force.z for w in cmds])
        assert np.abs(np.diff(thrust)).max() <= 0.10 * HOVER_T
    finally:
        r.close()


def test_a_figure_8_published_as_a_multidof_trajectory_is_tracked_within_5_cm(
        tmp_path: Path) -> None:
    from msg_bridge.commands import trajectory_to_msg
    from quadnn_core.trajectories import Figure8
    from quadnn_core.trajectories.segments import SampledPath

    r = _airborne(tmp_path)
    try:
        f8 = Figure8(centre=(0.0, 0.0, -1.0))
        knots = np.arange(0.0, 16.0 + 1e-9, 0.1)
        smp = [f8.sample(float(k)) for k in knots]
        path = SampledPath.from_points(knots, [s.p for s in smp], [s.v for s in smp],
                                       [s.a for s in smp])
        r.publish(ifc.TRAJECTORY.name, trajectory_to_msg(path))
        r.wait_phase("track", 0.5)
        t_sent = r.session.t
        seg = r.node._loop.phase_transitions[-1].reason
        seg_T = float(seg.split("after a ")[1].split(" s")[0])
        r.wait_phase("hover", path.duration + seg_T + 5.0)
        t_path = t_sent + seg_T  # the plant's time the path starts
        errs = [float(np.linalg.norm(p - path.sample(t - t_path).p)) for t, p in r.truth
                if t_path + 1.0 <= t <= t_path + path.duration]
        assert len(errs) > 1000
        assert float(np.mean(errs)) < 0.05
    finally:
        r.close()


def test_a_malformed_trajectory_is_refused_naming_what_was_wrong(tmp_path: Path) -> None:
    from geometry_msgs.msg import Transform
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

    from msg_bridge.commands import request_from_msg

    r = _airborne(tmp_path)
    try:
        msg = MultiDOFJointTrajectory()
        msg.header.frame_id = ifc.WORLD
        for sec in (0, 2, 1):
            pt = MultiDOFJointTrajectoryPoint()
            pt.time_from_start.sec = sec
            tr = Transform()
            tr.translation.z = 1.0
            tr.rotation.w = 1.0
            pt.transforms = [tr]
            msg.points.append(pt)
        n = len(r.requests)
        r.publish(ifc.TRAJECTORY.name, msg)
        rec = r.until(lambda: r.requests[n:] and request_from_msg(r.requests[n]), 0.5,
                      "the refusal")
        assert not rec.ok and "strictly increasing" in rec.message and rec.index is None
        assert r.tick_phase() == "hover"
    finally:
        r.close()


def test_the_recorded_requests_carry_what_the_node_applied(tmp_path: Path) -> None:
    from msg_bridge.commands import request_from_msg

    r = _airborne(tmp_path)
    try:
        recs = [request_from_msg(m) for m in r.requests]
        assert [(x.index, x.action, x.ok) for x in recs] == [(0, "arm", True),
                                                             (1, "takeoff", True)]
        assert ifc.parse_tick_source(r.tick.last().source)[1] == 2
        assert not math.isnan(recs[0].t)
    finally:
        r.close()
