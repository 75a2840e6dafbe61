"""The PX4 outputs (px4_rates, px4_thrust_torque) and the PX4 test double of the sim node.

Units and frames against hand-checkable answers, the double's state machine as PX4 documents
it, the controller's stream and arming handshake over DDS with the real px4_msgs (in process,
on a stepped sim clock, the double in the rig's peer), and the closed loop through the three
processes against the wrench path (slow).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("px4_msgs.msg", reason="px4_msgs not built (make venv builds it)")

from msg_bridge import interfaces as ifc
from msg_bridge import px4 as bridge
from quadnn_core.airframe import FlightBoardParams
from quadnn_core.vehicles import Px4Allocation, body_rate_setpoint
from quadnn_ros.stack_doubles.px4 import (
    CMD_ARM_DISARM,
    CMD_DO_SET_MODE,
    DENY_NO_HEARTBEAT,
    DENY_PREFLIGHT,
    NAV_OFFBOARD,
    RESULT_ACCEPTED,
    RESULT_DENIED,
    Px4Double,
    Px4DoubleParams,
)
from quadnn_tools.params_files import load_vehicle
from quadnn_tools.vehicle_cli import board_damping

REPO = Path(__file__).resolve().parents[1]
X500 = REPO / "params" / "vehicles" / "x500.yaml"
BLADE_TT = REPO / "params" / "vehicles" / "blade_px4_thrust_torque.yaml"
BOARD = FlightBoardParams(enabled=True, rate=400.0)


def double(profile: Path = X500, **kw: Any) -> Px4Double:
    return Px4Double(Px4DoubleParams(profile=str(profile), **kw), BOARD)


# -- frames and units ------------------------------------------------------------------------

def test_every_output_named_in_the_interfaces_has_a_factory():
    pytest.importorskip("rclpy")
    from quadnn_ros.outputs import OUTPUTS

    assert tuple(OUTPUTS) == ifc.OUTPUT_NAMES
    assert ifc.OutputParams().output == "wrench"


def test_the_core_frd_torque_reaches_px4_with_its_signs_and_the_wrench_topic_flips_y_and_z():
    # given a roll-right, pitch-up, yaw-right torque in the core's FRD body frame
    from msg_bridge.messages import wrench_to_msg
    from quadnn_core.types import Command

    alloc = Px4Allocation.from_params(load_vehicle(X500).px4)
    tau = np.array([0.1, 0.2, 0.3])
    # when it goes to PX4 (FRD) and to quadnn's own wrench topic (FLU)
    px4 = bridge.torque_setpoint(5, alloc.normalised_torque(tau))
    w = wrench_to_msg(0.0, Command(10.0, tau))
    # then PX4 gets the same signs, scaled per axis; REP-103's FLU negates y and z
    assert np.all(np.array(px4.xyz) > 0.0)
    np.testing.assert_allclose(np.array(px4.xyz) / alloc.scale[0:3], tau, rtol=1e-6)
    assert (w.wrench.torque.x, w.wrench.torque.y, w.wrench.torque.z) == (0.1, -0.2, -0.3)
    # the collective thrust is minus FRD z, normalised
    tb = bridge.thrust_setpoint(5, alloc.thrust_body(13.0)).xyz
    assert tb[0] == tb[1] == 0.0 and tb[2] == pytest.approx(-13.0 * alloc.scale[5], rel=1e-6)


def test_px4_timestamps_are_the_node_clock_in_microseconds_rounded():
    assert bridge.timestamp_us(1_000_000_499) == 1_000_000
    assert bridge.timestamp_us(1_000_000_500) == 1_000_001
    assert bridge.seconds_of(2_500_000) == 2.5


def test_thrust_and_torque_setpoints_round_trip_si_through_the_double():
    # given the double armed in thrust_and_torque offboard flight on the x500's allocation
    d = double()
    d.heartbeat(0.0, "thrust_and_torque")
    alloc = d.alloc
    T, tau = 20.0, np.array([0.5, -0.3, 0.1])
    # when the output's messages (float32 on the wire) reach it
    th = bridge.xyz_of(bridge.thrust_setpoint(1, alloc.thrust_body(T)))[1]
    tq = bridge.xyz_of(bridge.torque_setpoint(1, alloc.normalised_torque(tau)))[1]
    cmd = d.thrust_torque_command(th, tq)
    # then the motors get the SI command back (to float32), with no board loop
    assert cmd.T == pytest.approx(T, rel=1e-6)
    np.testing.assert_allclose(cmd.tau, tau, rtol=1e-6)
    assert not d.board().enabled


def test_px4s_rate_loop_applies_the_law_torque_minus_the_board_damping_it_assumes():
    # given the x500's law (damping onboard) and the gains px4-params writes onto PX4
    d = double()
    d.heartbeat(0.0, "body_rate")
    K_out = board_damping(X500)  # what the px4_rates output divides by
    np.testing.assert_allclose(d.K, K_out, rtol=1e-9)  # what the double reads back
    D = np.array([K_out[0], K_out[1], 0.0])  # the law's board damping: none on yaw
    tau_law, omega = np.array([0.3, -0.2, 0.05]), np.array([0.4, -0.7, 0.9])
    # when the output's setpoint (with the exact rate estimate) goes through PX4's P loop
    sp = body_rate_setpoint(tau_law, K_out, D, omega)
    held = d.rates_command(sp, np.array([0.0, 0.0, -0.5]))
    board = d.board()
    applied = held.tau - np.asarray(board.rate_damping) * omega  # the sim's board_torque
    # then the vehicle gets tau_law - D Omega: the split the simulator models
    np.testing.assert_allclose(applied, tau_law - D * omega, atol=1e-12)
    assert board.enabled and board.rate == BOARD.rate
    assert held.T == pytest.approx(0.5 * d.alloc.thrust_per_unit)


# -- the double's state machine ------------------------------------------------------------

def test_offboard_and_arming_are_refused_without_a_heartbeat_or_with_failing_checks():
    d = double(start="disarmed")
    # no heartbeat yet: offboard is denied with the reason
    a = d.command(1.0, CMD_DO_SET_MODE, 1.0, 6.0)
    assert (a.result, a.result_param1) == (RESULT_DENIED, DENY_NO_HEARTBEAT)
    d.heartbeat(1.0, "body_rate")
    assert d.command(1.1, CMD_DO_SET_MODE, 1.0, 6.0).result == RESULT_ACCEPTED
    assert d.command(1.1, CMD_ARM_DISARM, 1.0, 0.0).result == RESULT_ACCEPTED
    assert d.armed and d.nav_state == NAV_OFFBOARD
    # failing pre-flight checks: arming is denied
    e = double(start="disarmed", preflight_checks_pass=False)
    e.heartbeat(0.0, "body_rate")
    b = e.command(0.0, CMD_ARM_DISARM, 1.0, 0.0)
    assert (b.result, b.result_param1) == (RESULT_DENIED, DENY_PREFLIGHT) and not e.armed


def test_the_offboard_watchdog_disarms_after_com_of_loss_t_without_a_heartbeat():
    d = double(offboard_loss_timeout=0.5)
    d.heartbeat(1.0, "body_rate")
    assert d.watchdog(1.5) is None  # exactly COM_OF_LOSS_T: still alive
    note = d.watchdog(1.5 + 1e-3)
    assert note is not None and "COM_OF_LOSS_T" in note
    assert not d.armed and d.failsafe and d.nav_state != NAV_OFFBOARD
    # a late setpoint no longer spins the motors
    assert d.rates_command(np.ones(3), np.array([0.0, 0.0, -0.5])).T == 0.0


def test_setpoints_drive_the_motors_only_armed_in_offboard_in_the_heartbeats_mode():
    d = double()
    d.heartbeat(0.0, "thrust_and_torque")
    # a rates setpoint while the heartbeat selects thrust_and_torque: ignored
    off = d.rates_command(np.ones(3), np.array([0.0, 0.0, -0.5]))
    assert off.T == 0.0 and not off.tau.any()
    # the heartbeat's own mode flies
    assert d.thrust_torque_command(np.array([0.0, 0.0, -0.5]), np.zeros(3)).T > 0.0
    d.command(0.0, CMD_ARM_DISARM, 0.0, 0.0)  # disarmed: nothing flies
    assert d.thrust_torque_command(np.array([0.0, 0.0, -0.5]), np.zeros(3)).T == 0.0


# -- the controller over DDS, in process -----------------------------------------------------

class Px4Peer:
    """The PX4 test double in the in-process rig's peer: PX4's topics and QoS, on sim time."""

    def __init__(self, rig: Any, d: Px4Double | None) -> None:
        from px4_msgs.msg import (
            OffboardControlMode,
            VehicleCommand,
            VehicleCommandAck,
            VehicleRatesSetpoint,
            VehicleStatus,
        )

        from quadnn_ros.qos import profile

        self.rig, self.double = rig, d
        self.heartbeats: list[int] = []  # timestamps, us
        self.rates: list[int] = []
        self.commands: list[int] = []
        p = rig.peer
        p.create_subscription(OffboardControlMode, ifc.PX4_OFFBOARD_CONTROL_MODE.name,
                              self._on_mode, profile(ifc.PX4_QOS, depth=1000))
        p.create_subscription(VehicleRatesSetpoint, ifc.PX4_RATES_SETPOINT.name,
                              lambda m: self.rates.append(int(m.timestamp)),
                              profile(ifc.PX4_QOS, depth=1000))
        p.create_subscription(VehicleCommand, ifc.PX4_VEHICLE_COMMAND.name, self._on_command,
                              profile(ifc.PX4_QOS, depth=100))
        self.pub_status = p.create_publisher(VehicleStatus, ifc.PX4_VEHICLE_STATUS.name,
                                             profile(ifc.PX4_VEHICLE_STATUS))
        self.pub_ack = p.create_publisher(VehicleCommandAck, ifc.PX4_VEHICLE_COMMAND_ACK.name,
                                          profile(ifc.PX4_VEHICLE_COMMAND_ACK))
        self._Status, self._Ack = VehicleStatus, VehicleCommandAck

    def t(self) -> float:
        return self.rig.sim_time_ns * 1e-9

    def _on_mode(self, msg: Any) -> None:
        self.heartbeats.append(int(msg.timestamp))
        if self.double is not None:
            self.double.heartbeat(self.t(), bridge.offboard_mode_of(msg))

    def _on_command(self, msg: Any) -> None:
        self.commands.append(int(msg.command))
        if self.double is None:  # a PX4 that never answers
            return
        a = self.double.command(self.t(), int(msg.command), float(msg.param1),
                                float(msg.param2))
        self.pub_ack.publish(self._Ack(command=a.command, result=a.result,
                                       result_param1=a.result_param1))
        d = self.double
        self.pub_status.publish(self._Status(arming_state=2 if d.armed else 1,
                                             nav_state=d.nav_state))


def px4_rig(tmp_path: Path, output: str = "px4_rates", *extra: str) -> Any:
    from ros_inprocess import InProcessRig

    return InProcessRig(X500, extra_args=("-p", f"output:={output}", "-p",
                                          f"vehicle_profile:={X500}", *extra))


def _wait_future(rig: Any, future: Any, seconds: float) -> Any:
    return rig.until(lambda: future.done() and future.result(), seconds, "the stack's answer")


@pytest.mark.ros
def test_heartbeat_and_setpoints_stop_on_the_disarmed_tick_and_with_the_node(tmp_path: Path):
    pytest.importorskip("rclpy")
    from std_srvs.srv import Trigger

    r = px4_rig(tmp_path)
    try:
        peer = Px4Peer(r, None)
        # given a flight: one heartbeat and one setpoint per tick, stamped with the tick
        r.publish_poses = True
        r.advance(1.0)
        assert len(peer.heartbeats) >= 40
        # when the mocap is lost: HOLD after failsafe.stale_timeout, DISARMED after 2 s
        r.publish_poses = False
        r.advance(2.5)
        status = r.status_where(1.0)
        assert status["failsafe.mode"] == "disarmed"
        ticks = [round(1e6 * (m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec))
                 for _, m in r.wrench.items]
        zero = [i for i, (_, m) in enumerate(r.wrench.items)
                if m.wrench.force.z == 0.0 and m.wrench.torque.x == 0.0]
        first_disarmed = zero[0]
        # then every tick before the DISARMED one sent its heartbeat and setpoint, none after
        sent = set(peer.heartbeats)
        assert all(t in sent for t in ticks[:first_disarmed])
        assert max(peer.heartbeats) == ticks[first_disarmed - 1]
        assert peer.rates == peer.heartbeats
        assert len(r.wrench.items) > first_disarmed + 10  # the SI record goes on (zeros)
        # and a node that stops sends nothing more either
        n = len(peer.heartbeats)
        r.publish_poses = True
        r.call(r.reset_client.call_async(Trigger.Request()), "reset")
        r.advance(0.5)
        assert len(peer.heartbeats) > n  # streaming again after ~/reset
        node, r.node = r.node, None
        r.executor.remove_node(node)
        node.destroy_node()
        n = len(peer.heartbeats)
        for _ in range(20):
            r.executor.spin_once(timeout_sec=0.01)
        assert len(peer.heartbeats) == n
        # the double, fed those heartbeats, fails safe COM_OF_LOSS_T after the last one
        d = double()
        last = peer.heartbeats[-1] * 1e-6
        d.heartbeat(last, "body_rate")
        assert d.watchdog(last + 0.4) is None
        assert d.watchdog(last + 0.6) is not None and not d.armed
    finally:
        r.close()


@pytest.mark.ros
def test_arming_is_confirmed_by_vehicle_status_and_refusals_carry_px4s_reason(tmp_path: Path):
    pytest.importorskip("rclpy")
    from quadnn_ros.outputs.px4 import ARM_TIMEOUT

    r = px4_rig(tmp_path)
    try:
        out = r.node._output
        # before any tick: no heartbeat streams, so PX4 could not enter offboard
        early = out.request_arm()
        assert early.done() and not early.result().ok
        assert "heartbeat" in early.result().message
        peer = Px4Peer(r, double(start="disarmed"))
        r.publish_poses = True
        r.advance(0.3)
        # PX4 arms and enters offboard: confirmed from its VehicleStatus
        ok = _wait_future(r, out.request_arm(), 1.0)
        assert ok.ok and "armed in offboard" in ok.message
        assert peer.commands == [CMD_DO_SET_MODE, CMD_ARM_DISARM]
        st = r.status_where(1.0, **{"stack.armed": "true"})
        assert st["stack.offboard"] == "true" and st["output"] == "px4_rates"
        off = _wait_future(r, out.request_disarm(), 1.0)
        assert off.ok and not peer.double.armed
        # failing pre-flight checks: refused with PX4's result
        peer.double = double(start="disarmed", preflight_checks_pass=False)
        r.advance(0.1)  # it hears the heartbeat
        reply = _wait_future(r, out.request_arm(), 1.0)
        assert not reply.ok and "denied" in reply.message and f"result_param1 {DENY_PREFLIGHT}" \
            in reply.message
        # a PX4 that never answers: refused after ARM_TIMEOUT of node-clock time
        peer.double = None
        silent = out.request_arm()
        t0 = r.sim_time_ns
        gone = _wait_future(r, silent, ARM_TIMEOUT + 1.0)
        assert not gone.ok and "did not confirm" in gone.message
        assert (r.sim_time_ns - t0) * 1e-9 >= ARM_TIMEOUT - 0.11
    finally:
        r.close()


@pytest.mark.ros
def test_the_arm_service_answers_the_stacks_refusal_before_the_commander_arms(tmp_path: Path):
    pytest.importorskip("rclpy")
    from std_srvs.srv import Trigger

    r = px4_rig(tmp_path, "px4_rates", "-p", "flight:=commanded")
    try:
        Px4Peer(r, double(start="disarmed", preflight_checks_pass=False))
        r.publish_poses = True
        r.advance(0.3)
        cli = r.peer.create_client(Trigger, f"/{ifc.CONTROLLER_NODE}/arm")
        fut = cli.call_async(Trigger.Request())
        res = r.until(lambda: fut.done() and fut.result(), 1.0, "an answer of ~/arm")
        assert not res.success
        assert res.message.startswith("flight stack: PX4: command 400 denied")
        st = r.status_where(1.0)
        assert st.get("phase", "idle") == "idle"  # the commander did not arm
    finally:
        r.close()


# -- the closed loop through the processes (slow) -------------------------------------------

@pytest.mark.slow
@pytest.mark.ros
@pytest.mark.parametrize(("profile", "output"), [(X500, "px4_rates"),
                                                 (BLADE_TT, "px4_thrust_torque")])
def test_a_px4_output_flies_its_profile_within_10_percent_of_the_wrench_path(
        tmp_path: Path, profile: Path, output: str,
        wrench_reference: Callable[..., dict[str, Any]]) -> None:
    pytest.importorskip("rclpy")
    from ros_helpers_controller import random_domain

    from quadnn_ros.closed_loop import run_closed_loop

    kw = {"duration": 20.0, "ss_start": 10.0, "seed": 0}
    ref = wrench_reference(profile, **kw)  # flown once for both files
    px4 = run_closed_loop("", tmp_path / output, profile=profile, output=output,
                          domain=random_domain(), **kw)
    sim = px4["closed_loop"]["sim"]
    # the PX4 double flew it: one heartbeat and one setpoint per command, no failsafe
    assert sim["px4"]["setpoints"] == sim["commands_used"] >= 0.95 * 20.0 * (
        100.0 if output == "px4_thrust_torque" else 45.0)
    assert sim["px4"]["heartbeats"] >= sim["px4"]["setpoints"] and not sim["px4"]["failsafe"]
    a, b = px4["ss_mean_err_m"], ref["ss_mean_err_m"]
    print(f"\n{profile.name} {output}: {100 * a:.3f} cm, wrench {100 * b:.3f} cm "
          f"({100 * (a - b) / b:+.2f} %)")
    assert px4["status"] == ref["status"] == "completed"
    assert abs(a - b) <= 0.10 * b


@pytest.mark.ros
def test_the_arm_service_arms_px4_in_offboard_then_the_commander(tmp_path: Path):
    pytest.importorskip("rclpy")
    from std_srvs.srv import Trigger

    r = px4_rig(tmp_path, "px4_rates", "-p", "flight:=commanded")
    try:
        peer = Px4Peer(r, double(start="disarmed"))
        r.pose_enu = (0.0, 0.0, 0.0)  # on the floor
        r.publish_poses = True
        r.advance(0.3)
        cli = r.peer.create_client(Trigger, f"/{ifc.CONTROLLER_NODE}/arm")
        fut = cli.call_async(Trigger.Request())
        res = r.until(lambda: fut.done() and fut.result(), 1.0, "an answer of ~/arm")
        assert res.success, res.message
        assert "flight stack: PX4 armed in offboard" in res.message
        assert peer.double.armed and peer.double.nav_state == NAV_OFFBOARD
        off = r.peer.create_client(Trigger, f"/{ifc.CONTROLLER_NODE}/disarm")
        fut = off.call_async(Trigger.Request())
        res = r.until(lambda: fut.done() and fut.result(), 1.0, "an answer of ~/disarm")
        assert res.success and "PX4 disarmed" in res.message and not peer.double.armed
    finally:
        r.close()


@pytest.mark.ros
@pytest.mark.parametrize(("args", "match"), [
    (("-p", "output:=px4_rates"), "vehicle_profile"),
    (("-p", "output:=nope"), "output"),
    (("-p", "output:=px4_thrust_torque", "-p", f"vehicle_profile:={X500}"), "gains.damping"),
])
def test_a_px4_output_it_cannot_fly_is_refused_at_start_naming_the_parameter(
        tmp_path: Path, args: tuple[str, ...], match: str) -> None:
    pytest.importorskip("rclpy")
    from ros_helpers_controller import write_params
    from ros_inprocess import InProcessRig

    from quadnn_core.config import ConfigError

    params = X500 if "px4_thrust_torque" in " ".join(args) else \
        write_params(tmp_path / "c.yaml")
    with pytest.raises(ConfigError, match=match):
        InProcessRig(params, extra_args=args)


def test_a_session_board_switched_by_the_double_applies_from_its_next_tick():
    from quadnn_core.airframe import Airframe, AirframeParams
    from quadnn_core.sim.session import VehicleSession
    from quadnn_core.types import Command

    air = Airframe(AirframeParams())
    s = VehicleSession(air, air.initial_state(np.array([0.0, 0.0, -1.0])),
                       np.random.default_rng(0), None)
    s.set_command(Command(air.params.hover_thrust, np.zeros(3)))
    s.state = dataclasses.replace(s.state, Omega=np.array([1.0, -2.0, 0.5]))
    s.set_board(FlightBoardParams(enabled=True, rate=400.0, rate_damping=(0.1, 0.2, 0.3)))
    s.advance_to(0.0)  # the board's tick at t = 0
    np.testing.assert_allclose(s.tau_board, -np.array([0.1, 0.2, 0.3]) * s.state.Omega)
    s.set_board(FlightBoardParams(enabled=False))
    assert not s.tau_board.any() and s.applied_command().tau.tolist() == [0.0, 0.0, 0.0]


@pytest.mark.slow
@pytest.mark.ros
def test_a_controller_that_disarms_stops_the_heartbeat_and_px4s_watchdog_fails_safe(
        tmp_path: Path) -> None:
    # given the x500 flying px4_rates against the PX4 double, a 4 s mocap blackout from 6 s:
    # the controller holds, then DISARMs (failsafe.disarm_timeout 2 s) and stops streaming
    pytest.importorskip("rclpy")
    from ros_helpers_controller import random_domain

    from quadnn_ros.closed_loop import run_closed_loop

    m = run_closed_loop("", tmp_path, profile=X500, output="px4_rates", duration=12.0,
                        ss_start=1.0, domain=random_domain(),
                        sim_extra={"faults": ["blackout:6:4"]})
    px4 = m["closed_loop"]["sim"]["px4"]
    # then the double saw the heartbeat stop and disarmed after COM_OF_LOSS_T
    assert px4["failsafe"] and not px4["armed"], px4
    lost = [e for e in px4["events"] if "offboard lost" in e]
    assert len(lost) == 1
    t_lost = float(lost[0].split("t = ")[1].split(" s")[0])
    # DISARMED at 6 + 0.1 (HOLD) .. 6 + 2 s after the last pose; the watchdog 0.5 s later
    assert 8.0 <= t_lost <= 8.0 + 0.5 + 2 / 45 + 0.05
    assert px4["heartbeats"] < 12.0 * 45
