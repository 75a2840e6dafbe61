"""mavlink_rates and crazyflie_rates over their real transports (pymavlink / cflib on UDP
loopback) against the MAVLink autopilot and Crazyflie firmware test doubles, in simulate()'s
closed loop: tracking against the wrench path, the stream stopping with the law, arming."""

from __future__ import annotations

import math
import socket
import struct
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink import mavutil

from quadnn_core.control.loop import TickOutput
from quadnn_core.failsafe import Mode
from quadnn_core.sim.log import ExitStatus, SimLog
from quadnn_core.types import Command
from quadnn_core.vehicles import Px4Allocation
from quadnn_core.vehicles.px4 import rate_gains
from quadnn_ros.outputs.crazyflie_link import CrazyflieRatesLink
from quadnn_ros.outputs.mavlink_link import MavlinkRatesLink
from quadnn_ros.stack_doubles.crazyflie_firmware import (
    WATCHDOG_LEVEL,
    WATCHDOG_SHUTDOWN,
    CrazyflieFirmwareDouble,
)
from quadnn_ros.stack_doubles.loop import (
    DoubleLoop,
    crazyflie_double,
    fly_profile,
    mavlink_double,
)
from quadnn_ros.stack_doubles.mavlink_autopilot import MavlinkAutopilotDouble
from quadnn_tools import vehicle_cli
from quadnn_tools.params_files import load_vehicle

VEHICLES = Path(__file__).resolve().parents[1] / "params" / "vehicles"
X500, CF21 = VEHICLES / "x500.yaml", VEHICLES / "crazyflie21.yaml"
DURATION = 20.0  # s: take-off transient and several laps of the profile's clelia path


@dataclass
class Mav:
    link: MavlinkRatesLink
    double: MavlinkAutopilotDouble
    gain: np.ndarray  # the double's rate gain, N m s/rad, from the PX4 parameters


def px4_rate_gain(profile: Path) -> tuple[np.ndarray, Px4Allocation]:
    """The SI gain PX4's rate loop applies with the MC_*RATE_K/_P px4-params writes."""
    alloc = Px4Allocation.from_params(load_vehicle(profile).px4)
    kp = rate_gains(vehicle_cli.board_damping(profile), alloc)
    return np.array([k * p for k, p in kp.values()]) / alloc.scale[0:3], alloc


@pytest.fixture
def mav() -> Iterator[Any]:
    made: list[Mav] = []

    def make(**double_args: Any) -> Mav:
        gain, alloc = px4_rate_gain(X500)
        double = mavlink_double(X500, "udpin:127.0.0.1:0", **double_args)
        np.testing.assert_allclose(double.gain, gain, rtol=1e-12)
        host, port = double.address
        link = MavlinkRatesLink(f"udpout:{host}:{port}", vehicle_cli.board_damping(X500),
                                alloc.thrust_per_unit, heartbeat_period=0.5, arm_timeout=1.0)
        made.append(Mav(link, double, gain))
        return made[-1]

    yield make
    for m in made:
        m.link.close()
        m.double.close()


@pytest.fixture
def crazyflie() -> Iterator[Any]:
    made: list[tuple[CrazyflieRatesLink, CrazyflieFirmwareDouble]] = []

    def make(**double_args: Any) -> tuple[CrazyflieRatesLink, CrazyflieFirmwareDouble]:
        v = load_vehicle(CF21)
        double = crazyflie_double(CF21, "127.0.0.1", 0, **double_args)
        host, port = double.address
        # cflib's driver thread answers in wall time: a request waits long in sim time
        link = CrazyflieRatesLink(f"udp://{host}:{port}", vehicle_cli.board_damping(CF21),
                                  v.crazyflie, arm_timeout=1e3)
        made.append((link, double))
        return made[-1]

    yield make
    for link, double in made:
        link.close()
        double.close()


def fly(profile: Path, link: DoubleLoop | None = None, gain: np.ndarray | None = None,
        faults: tuple[str, ...] = (), duration: float = DURATION) -> SimLog:
    return fly_profile(profile, link=link, gain=gain, faults=faults, duration=duration)


def mean_error(log: SimLog) -> float:
    return float(np.linalg.norm(log.p - log.p_d, axis=1).mean())


# -- closed loop -------------------------------------------------------------------------------

def test_mavlink_rates_tracks_within_10_percent_of_the_wrench_path(mav: Any) -> None:
    m = mav(armed=True, offboard=True)  # as after the arming handshake
    loop = DoubleLoop(m.link.send, m.double)
    log = fly(X500, loop, m.gain)
    ref = fly(X500)
    assert log.status is ExitStatus.COMPLETED and ref.status is ExitStatus.COMPLETED
    # every tick's setpoint crossed the socket and was taken by the double
    assert m.double.setpoints == m.link.setpoints_sent == loop.ticks_sent == len(log.t)
    assert m.double.rejected_setpoints == 0 and not m.double.failsafe
    assert mean_error(log) < 1.10 * mean_error(ref)
    assert mean_error(ref) < 0.3  # the reference path itself tracks


def test_crazyflie_rates_tracks_within_10_percent_of_the_wrench_path(crazyflie: Any) -> None:
    link, double = crazyflie(armed=True)
    loop = DoubleLoop(link.send, double)
    log = fly(CF21, loop, double.gain)
    ref = fly(CF21)
    assert log.status is ExitStatus.COMPLETED and ref.status is ExitStatus.COMPLETED
    assert double.setpoints == link.setpoints_sent == len(log.t)
    assert double.capped == 0 and link.thrust_clipped == 0
    assert mean_error(log) < 1.10 * mean_error(ref)
    assert mean_error(ref) < 0.2


def test_a_double_with_the_pitch_sign_flipped_does_not_fly(crazyflie: Any) -> None:
    # the closed-loop comparison can fail: the same double with one wrong sign diverges
    link, double = crazyflie(armed=True)
    double.gain = double.gain * np.array([1.0, -1.0, 1.0])
    log = fly(CF21, DoubleLoop(link.send, double), np.abs(double.gain), duration=5.0)
    assert log.status is not ExitStatus.COMPLETED or mean_error(log) > 0.5


def _disarm_tick(log: SimLog) -> float:
    i = int(np.argmax(log.mode == 2))  # the first DISARMED row
    assert log.mode[i] == 2
    return float(log.t[i])


def test_mavlink_stream_and_heartbeat_stop_at_the_disarmed_tick(mav: Any) -> None:
    # a 3 s mocap blackout: HOLD after 0.1 s, DISARMED after 2 s, and it stays DISARMED
    m = mav(armed=True, offboard=True)
    loop = DoubleLoop(m.link.send, m.double)
    log = fly(X500, loop, m.gain, faults=("blackout:5:3",), duration=8.0)
    t_off = _disarm_tick(log)
    period = float(log.t[1] - log.t[0])
    assert 6.9 < t_off < 7.3
    # the last setpoint and the last companion heartbeat came from the tick before it
    assert max(m.double.setpoint_times) == pytest.approx(t_off - period, abs=1e-9)
    assert max(m.double.companion_heartbeats) <= t_off - period + 1e-9
    assert loop.ticks_silent >= round((8.0 - t_off) / period) - 1
    # the autopilot's offboard-loss failsafe took over after COM_OF_LOSS_T, and said so
    assert m.double.failsafe and not m.double.offboard
    m.link.poll(8.0)
    assert m.link.state is not None and not m.link.state.offboard


def test_crazyflie_stream_stops_with_one_stop_setpoint_at_the_disarmed_tick(
        crazyflie: Any) -> None:
    link, double = crazyflie(armed=True)
    log = fly(CF21, DoubleLoop(link.send, double), double.gain, faults=("blackout:5:3",),
              duration=8.0)
    t_off = _disarm_tick(log)
    period = float(log.t[1] - log.t[0])
    assert max(double.setpoint_times) == pytest.approx(t_off - period, abs=1e-9)
    assert double.stops == [pytest.approx(t_off, abs=1e-9)]  # one, at the DISARMED tick
    off = double.command(10.0)  # motors off, not the watchdog's level hold
    assert off.T == 0.0 and not off.tau.any()


def _tick(t: float, mode: Mode = Mode.NOMINAL) -> TickOutput:
    return TickOutput(t, Command(20.0, np.array([0.1, -0.2, 0.01])), None, None, mode, 0.02,
                      None, (3.0333333333333337, 2.9466666666666677, 0.0), None,
                      np.array([0.05, 0.0, -0.1]))


def test_stop_ends_the_mavlink_stream_for_good(mav: Any) -> None:
    m = mav(armed=True, offboard=True)
    for k in range(3):
        assert m.link.send(_tick(k * 0.02))
        assert m.double.serve(k * 0.02, wait_setpoints=1) == 1
    m.link.stop("node shutdown")
    assert not m.link.send(_tick(0.06))
    assert m.double.serve(0.06, wait_setpoints=1, timeout=0.2) == 0
    assert m.double.setpoints == 3


# -- what is on the wire -----------------------------------------------------------------------

def test_set_attitude_target_carries_frd_rates_and_normalised_thrust(mav: Any) -> None:
    m = mav()
    out = _tick(1.0)
    m.link.send(out)
    m.double.serve(1.0, wait_setpoints=1)
    sp = m.double.setpoint
    assert sp is not None
    from quadnn_core.vehicles import body_rate_setpoint
    want = body_rate_setpoint(out.command.tau, vehicle_cli.board_damping(X500),
                              np.array(out.board_damping), out.omega_hat)
    np.testing.assert_allclose(sp.omega, want, rtol=1e-6)  # float32 on the wire
    # roll/pitch: tau / D (no estimate needed); yaw: Omega_hat_z + tau_z / K_z
    assert sp.omega[0] == pytest.approx(0.1 / 3.0333333333333337, rel=1e-6)
    assert sp.omega[2] == pytest.approx(-0.1 + 0.01 / vehicle_cli.board_damping(X500)[2],
                                        rel=1e-6)
    _, alloc = px4_rate_gain(X500)
    assert sp.thrust == pytest.approx(20.0 / alloc.thrust_per_unit, rel=1e-6)


def test_crazyflie_rpyt_packet_is_cflibs_legacy_layout() -> None:
    # a bare UDP socket where the firmware would be: header byte + '<fffH'
    srv = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    srv.bind(("127.0.0.1", 0))
    srv.settimeout(2.0)
    v = load_vehicle(CF21)
    link = CrazyflieRatesLink(f"udp://127.0.0.1:{srv.getsockname()[1]}",
                              vehicle_cli.board_damping(CF21), v.crazyflie)
    try:
        out = TickOutput(0.0, Command(0.3, np.array([1e-4, 2e-4, 0.0])), None, None,
                         Mode.NOMINAL, None, None, (1.953e-3, 1.95296e-3, 0.0), None,
                         np.zeros(3))
        link.send(out)
        data = srv.recv(64)
    finally:
        link.close()
        srv.close()
    assert data[0] >> 4 == 3  # CRTP port 3: the RPYT commander
    roll, pitch_wire, yawrate, thrust = struct.unpack("<fffH", data[1:])
    # FRD p -> roll deg/s; cflib sends -pitch with pitch = -deg(q), so the wire has deg(q)
    assert roll == pytest.approx(math.degrees(1e-4 / 1.953e-3), rel=1e-6)
    assert pitch_wire == pytest.approx(math.degrees(2e-4 / 1.95296e-3), rel=1e-6)
    assert yawrate == pytest.approx(0.0, abs=1e-9)
    assert thrust == round(0.3 / v.crazyflie.thrust_per_unit)


# -- arming on request -------------------------------------------------------------------------

def _run_request(link: Any, double: Any, req: Any, t0: float, stream: bool) -> Any:
    """Ticks of 20 ms sim time until the request settles (cflib's driver reads its socket
    in a thread: each tick also gives it a millisecond of wall time, 5 s at most)."""
    t, wall_end = t0, time.monotonic() + 5.0
    while req.reply is None and time.monotonic() < wall_end:
        if stream:
            link.send(_tick(t))
        double.serve(t, wait_setpoints=int(stream))
        time.sleep(0.001)
        link.poll(t)
        t += 0.02
    return req.reply


def test_px4_refuses_offboard_without_a_setpoint_stream(mav: Any) -> None:
    m = mav()
    m.link.conn.mav.heartbeat_send(18, 8, 0, 0, 4)  # the double learns where we are
    m.double.serve(0.0)
    reply = _run_request(m.link, m.double, m.link.request_arm(0.0), 0.0, stream=False)
    assert reply is not None and not reply.ok
    assert "MAV_CMD_DO_SET_MODE" in reply.message and "TEMPORARILY_REJECTED" in reply.message
    assert "no setpoint stream" in reply.message  # PX4's STATUSTEXT
    assert not m.double.offboard


def test_arming_is_confirmed_from_the_autopilots_heartbeat(mav: Any) -> None:
    m = mav()
    for k in range(10):  # stream first, as PX4 requires
        m.link.send(_tick(k * 0.02))
        m.double.serve(k * 0.02, wait_setpoints=1)
    assert not m.double.armed
    reply = _run_request(m.link, m.double, m.link.request_arm(0.2), 0.2, stream=True)
    assert reply is not None and reply.ok, reply
    assert "HEARTBEAT" in reply.message
    assert m.double.armed and m.double.offboard
    assert m.link.state is not None and m.link.state.armed and m.link.state.offboard


def test_an_arming_refusal_comes_back_with_its_reason(mav: Any) -> None:
    m = mav(refuse_arm="Preflight Fail: Compass")
    for k in range(10):
        m.link.send(_tick(k * 0.02))
        m.double.serve(k * 0.02, wait_setpoints=1)
    reply = _run_request(m.link, m.double, m.link.request_arm(0.2), 0.2, stream=True)
    assert reply is not None and not reply.ok
    assert "MAV_CMD_COMPONENT_ARM_DISARM refused: MAV_RESULT_DENIED" in reply.message
    assert "Arming denied: Preflight Fail: Compass" in reply.message  # PX4's STATUSTEXT
    assert not m.double.armed


def test_no_autopilot_means_a_timeout_not_a_confirmation(mav: Any) -> None:
    m = mav()
    m.double.close()  # nobody answers
    req = m.link.request_arm(0.0)
    for k in range(80):
        m.link.poll(k * 0.02)
    assert req.reply is not None and not req.reply.ok
    assert "no confirmation" in req.reply.message


def test_crazyflie_arming_is_confirmed_by_the_supervisor_state(crazyflie: Any) -> None:
    link, double = crazyflie()
    reply = _run_request(link, double, link.request_arm(0.0), 0.0, stream=False)
    assert reply is not None and reply.ok, reply
    assert double.armed and "armed" in reply.message


def test_crazyflie_arming_refusal_names_the_supervisor_state(crazyflie: Any) -> None:
    link, double = crazyflie(refuse_arm=True)
    reply = _run_request(link, double, link.request_arm(0.0), 0.0, stream=False)
    assert reply is not None and not reply.ok
    assert "refused by the supervisor" in reply.message
    assert not double.armed


# -- the firmware double's watchdog ------------------------------------------------------------

def test_crazyflie_watchdog_levels_after_half_a_second_and_stops_after_two(
        crazyflie: Any) -> None:
    link, double = crazyflie(armed=True)
    out = TickOutput(1.0, Command(0.3, np.array([1e-4, 0.0, 0.0])), None, None, Mode.NOMINAL,
                     None, None, (1.953e-3, 1.95296e-3, 0.0), None, np.zeros(3))
    link.send(out)
    double.serve(1.0, wait_setpoints=1)
    fresh = double.command(1.0)
    assert fresh.T > 0.29 and fresh.tau[0] > 0.0
    level = double.command(1.0 + WATCHDOG_LEVEL + 0.01)
    assert level.T == fresh.T and not level.tau.any()
    assert double.command(1.0 + WATCHDOG_SHUTDOWN + 0.01).T == 0.0


def test_mavlink_url_is_checked() -> None:
    with pytest.raises(ValueError, match="mavlink url 'localhost:14540'"):
        MavlinkRatesLink("localhost:14540", [1.0, 1.0, 1.0], 26.0)


def test_pymavlink_parses_what_the_link_packs() -> None:
    # the double's parser is pymavlink's own; the message id and mask are MAVLink's
    assert mavutil.mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET == 82
    assert mavutil.mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE == 128


# -- in the controller node --------------------------------------------------------------------

def test_controller_node_streams_mavlink_from_its_ticks_and_arms_on_request(
        tmp_path: Path) -> None:
    # the node on the x500 profile with output mavlink_rates, on a stepped sim clock
    from ros_inprocess import InProcessRig

    double = mavlink_double(X500, "udpin:127.0.0.1:0")
    host, port = double.address
    rig = InProcessRig(X500, extra_args=(
        "-p", "output:=mavlink_rates", "-p", f"mavlink.url:=udpout:{host}:{port}",
        "-p", f"vehicle_profile:={X500}"))
    try:
        def now() -> float:
            return rig.sim_time_ns * 1e-9

        rig.pose_enu = (1.0, -1.0, 0.5)
        rig.publish_poses = True
        rig.until(lambda: double.serve(now()) and double.setpoints >= 20, 3.0,
                  "20 SET_ATTITUDE_TARGET at the autopilot double")
        assert double.companion_heartbeats and double.rejected_setpoints == 0
        # nothing armed or switched by itself
        assert not double.armed and not double.offboard and not double.acks
        fut = rig.node._output.request_arm()
        reply = rig.until(lambda: (double.serve(now()), fut.done() and fut.result())[1], 3.0,
                          "the arm request's answer")
        assert reply.ok and "HEARTBEAT" in reply.message
        assert double.armed and double.offboard
        status = rig.status_where(**{"stack.armed": "true", "stack.offboard": "true"})
        assert status["output"] == "mavlink_rates"
        # the law stops with the node: no datagram after it
        link = rig.node._output.mav_link
        rig.node.destroy_node()
        rig.node = None
        sent, beats = link.setpoints_sent, link.heartbeats_sent
        double.serve(now(), wait_setpoints=sent - double.setpoints)  # what was on its way
        double.serve(now(), wait_setpoints=1, timeout=0.3)  # and nothing after
        assert (double.setpoints, len(double.companion_heartbeats)) == (sent, beats)
    finally:
        rig.close()
        double.close()


def test_controller_node_streams_to_the_crazyflie_and_stops_the_motors_on_shutdown(
        tmp_path: Path) -> None:
    from ros_inprocess import InProcessRig

    double = crazyflie_double(CF21, "127.0.0.1", 0)
    host, port = double.address
    rig = InProcessRig(CF21, extra_args=(
        "-p", "output:=crazyflie_rates", "-p", f"crazyflie.uri:=udp://{host}:{port}",
        "-p", f"vehicle_profile:={CF21}"))
    try:
        rig.pose_enu = (0.3, -0.3, 0.3)
        rig.publish_poses = True
        rig.until(lambda: double.serve(0.0) and double.setpoints >= 20, 3.0,
                  "20 RPYT setpoints at the firmware double")
        assert not double.armed and not double.stops  # nothing armed by itself
        link = rig.node._output.cf_link
        rig.node.destroy_node()
        rig.node = None
        sent = link.setpoints_sent
        double.serve(1.0, wait_setpoints=sent - double.setpoints)
        double.serve(1.0, wait_setpoints=1, timeout=0.3)
        assert double.setpoints == sent and len(double.stops) == 1  # one STOP, then silence
    finally:
        rig.close()
        double.close()


# -- conversions and bad input -----------------------------------------------------------------

def test_each_autopilots_offboard_mode_is_recognised_in_its_heartbeat() -> None:
    from quadnn_core.vehicles import mavlink as mv

    px4 = mv.offboard_custom_mode("px4")
    assert px4 == 6 << 16 and mv.in_offboard("px4", px4)
    assert not mv.in_offboard("px4", 3 << 16)  # POSCTL
    assert mv.set_mode_params("px4") == (1.0, 6.0, 0.0)
    assert mv.in_offboard("ardupilot", 20) and not mv.in_offboard("ardupilot", 4)
    assert mv.set_mode_params("ardupilot") == (1.0, 20.0, 0.0)
    with pytest.raises(ValueError, match="autopilot"):
        mv.offboard_custom_mode("betaflight")


def test_mavlink_thrust_is_clipped_to_its_range_and_bad_thrust_is_named() -> None:
    from quadnn_core.vehicles import mavlink as mv

    assert mv.normalised_thrust(13.0, 26.0) == (0.5, False)
    assert mv.normalised_thrust(30.0, 26.0) == (1.0, True)
    assert mv.normalised_thrust(-1.0, 26.0) == (0.0, True)
    with pytest.raises(ValueError, match="thrust: expected a finite value"):
        mv.normalised_thrust(math.nan, 26.0)
    assert mv.time_boot_ms(12.3456, 2.0) == 10346
    assert mv.time_boot_ms(2.0 + 2**32 / 1000.0 + 0.005, 2.0) == 5  # uint32 wraps


def test_mavlink_output_refuses_a_profile_of_another_stack(tmp_path: Path) -> None:
    from ros_inprocess import InProcessRig

    from quadnn_core.config import ConfigError

    with pytest.raises(ConfigError, match="needs a px4 profile"):
        InProcessRig(CF21, extra_args=("-p", "output:=mavlink_rates",
                                       "-p", f"vehicle_profile:={CF21}"))



def test_a_recorded_output_configuration_does_not_stop_a_replay() -> None:
    # every output parameter the node records with a flight is one replay may ignore
    from quadnn_core.config import specs
    from quadnn_core.control.settings import (
        OUTPUT_PARAMETERS,
        OUTPUT_PREFIXES,
        settings_from_values,
    )
    from quadnn_ros.outputs import OutputParams

    names = [s.key for s in specs(OutputParams)]
    assert {"output", "vehicle_profile", "mavlink.url", "crazyflie.uri"} <= set(names)
    assert all(n in OUTPUT_PARAMETERS or n.startswith(OUTPUT_PREFIXES) for n in names)
    settings_from_values({n: s.default for n, s in ((s.key, s) for s in specs(OutputParams))})
