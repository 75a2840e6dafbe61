"""Fault injection and the stale-mocap failsafe, in the core and through simulate()."""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

from msg_bridge.interfaces import CONTROLLER_NODE
from quadnn_core.airframe import Airframe
from quadnn_core.config import ConfigError, from_mapping
from quadnn_core.controllers.registry import make_controller
from quadnn_core.failsafe import (
    MIN_COS_TILT,
    Failsafe,
    FailsafeParams,
    Mode,
    propagate_attitude,
)
from quadnn_core.faults import FaultSchedule, parse_fault
from quadnn_core.guards import OutputLimits
from quadnn_core.metrics import metrics_of
from quadnn_core.sim.log import SimLog
from quadnn_core.sim.simulate import simulate
from quadnn_core.so3 import expm_so3, rot_z, yaw_of
from quadnn_core.trajectories import make_trajectory
from quadnn_tools.cli import run_scenario
from quadnn_tools.params_files import (
    RunConfig,
    load_params_file,
    load_scenario,
    params_dir,
    resolve_run,
)

J = (7e-4, 7e-4, 1.3e-3)  # kg m^2, the shipped model.inertia
BOARD = (0.098, 0.0952, 0.0)  # N m s, the shipped flight board (sim.yaml airframe.board)
NO_BOARD = (0.0, 0.0, 0.0)


def rot_x(angle: float) -> np.ndarray:
    return expm_so3(np.array([angle, 0.0, 0.0]))


def tilt_deg(R: np.ndarray) -> float:
    """Angle between body z and NED z (deg)."""
    return math.degrees(math.acos(min(1.0, float(R[2, 2]))))


@pytest.mark.parametrize(
    ("text", "fragment"),
    [("smoke:1", "unknown fault kind"), ("blackout:35", "expected blackout:T0:DUR"),
     ("drops:1.5", "probability"), ("outliers:40:2.5:1", "whole number"),
     ("motor:1:1:7:0.5", "rotor index"), ("mass:30:x", "not a number"),
     ("latency:-0.1", ">= 0")],
)
def test_bad_fault_strings_are_refused_with_the_expected_form(text: str, fragment: str) -> None:
    with pytest.raises(ConfigError, match=fragment):
        parse_fault(text)


def test_schedule_answers_windows_and_factors() -> None:
    s = FaultSchedule.parse(["blackout:35:0.3", "mass:30:1.2", "motor:20:2:1:0.5", "drops:0.1"])
    assert s.frame_blocked(35.0) and s.frame_blocked(35.29) and not s.frame_blocked(35.3)
    assert s.mass_factor(29.9) == 1.0 and s.mass_factor(30.0) == 1.2
    assert s.rotor_efficiency(21.0) == (1.0, 0.5, 1.0, 1.0)
    assert s.rotor_efficiency(22.0) == (1.0, 1.0, 1.0, 1.0)
    assert s.airframe_change_times() == [20.0, 22.0, 30.0]
    assert s.first_time() == 20.0


def test_failsafe_holds_after_the_timeout_then_disarms_and_stays_disarmed() -> None:
    fs = Failsafe(FailsafeParams(stale_timeout=0.1, disarm_timeout=2.0))
    fs.observe_thrust(2.4, 0.02)
    assert fs.update(1.00, 1.00, 1) is Mode.NOMINAL
    assert fs.update(1.09, 1.00, 0) is Mode.NOMINAL
    assert fs.update(1.11, 1.00, 0) is Mode.HOLD
    assert fs.command().T == pytest.approx(0.97 * 2.4) and not fs.command().tau.any()
    assert fs.update(3.01, 1.00, 0) is Mode.DISARMED
    assert fs.command().T == 0.0
    assert fs.update(3.05, 3.05, 5) is Mode.DISARMED  # no automatic restart
    fs.reset()
    assert fs.mode is Mode.NOMINAL


def test_failsafe_recovers_after_fresh_frames() -> None:
    fs = Failsafe(FailsafeParams(recover_frames=3))
    fs.update(0.0, 0.0, 1)
    assert fs.update(0.2, 0.0, 0) is Mode.HOLD
    assert fs.update(0.22, 0.21, 2) is Mode.HOLD
    assert fs.update(0.24, 0.23, 2) is Mode.NOMINAL
    assert [(t.old, t.new) for t in fs.transitions] == [(Mode.NOMINAL, Mode.HOLD),
                                                        (Mode.HOLD, Mode.NOMINAL)]


@pytest.mark.slow
def test_300ms_blackout_keeps_the_vehicle_within_15cm() -> None:
    log, run = run_scenario("clelia_mass", "nn", 0, faults=["blackout:35:0.3"])
    m = metrics_of(log, run.scenario.metrics)
    assert m["max_err_after_fault_m"] < 0.15
    assert m["failsafe_at_s"] is not None and 35.1 <= m["failsafe_at_s"] <= 35.1 + 1 / 45 + 1e-9


@cache
def blackout_2s(hold_attitude: str) -> tuple[SimLog, RunConfig]:
    """clelia_mass, NN, seed 0, 38 s, a 2 s blackout at 35 s, with the given HOLD torque
    (run_scenario's path with ``sim.failsafe.hold_attitude`` overridden)."""
    sc = load_scenario("clelia_mass")
    run = resolve_run(sc, sim_overrides={"duration": 38.0,
                                         "failsafe": {"hold_attitude": hold_attitude}})
    ctrl = make_controller("nn", run.controller_params, source=run.controller_source)
    spec = dict(sc.trajectory)
    traj = make_trajectory(str(spec.pop("type")), spec)
    log = simulate(Airframe(run.airframe), ctrl, traj, run.sim, np.random.default_rng(0),
                   faults=FaultSchedule.parse(["blackout:35:2.0"]))
    return log, run


def hold_rows(log: SimLog) -> np.ndarray:
    return np.asarray(log.mode == 1)


def test_2s_blackout_engages_the_failsafe_within_one_tick_of_the_timeout() -> None:
    log, run = blackout_2s("level")  # the default HOLD
    m = metrics_of(log, run.scenario.metrics)
    # last frame before the blackout is captured at 34.99 s; the timeout (0.1 s) runs out at
    # 35.09 s and the next 45 Hz tick is the first that can act
    assert 35.09 <= m["failsafe_at_s"] <= 35.09 + 1 / 45 + 1e-9
    hold = hold_rows(log)
    assert hold.any() and np.isfinite(log.T).all() and np.isfinite(log.tau).all()
    # adaptation frozen: the weight norms do not change while holding
    assert np.ptp(log.theta_norms[hold], axis=0).max() == 0.0
    # descent: thrust below the hover estimate; the level-hold torque stays within the limits
    assert (log.T[hold] < log.T[log.mode == 0][-50:].mean()).all()
    assert (np.abs(log.tau[hold]) <= np.array(OutputLimits().torque_max)).all()
    assert math.isfinite(log.error_norm[-1])


def test_2s_blackout_level_hold_levels_the_vehicle_and_drifts_less_than_the_rate_damp_hold(
) -> None:
    # given the same 2 s blackout with the two HOLD torques
    (lv, _), (rd, _) = blackout_2s("level"), blackout_2s("rate_damp")
    hl, hr = hold_rows(lv), hold_rows(rd)
    assert np.array_equal(hl, hr)  # same ticks in HOLD: 35.111 s to 37.0 s
    t_hold = lv.t[hl]
    tilt_l = np.array([tilt_deg(R) for R in lv.R[hl]])
    tilt_r = np.array([tilt_deg(R) for R in rd.R[hr]])
    # then the true vehicle (not the prediction) comes level: measured 0.6 deg 0.5 s into HOLD,
    # 0.17 deg at its end; the rate-damp hold keeps its 4.7 deg (both enter at 4.5 deg)
    assert tilt_l[t_hold >= t_hold[0] + 0.5].max() < 1.0
    assert tilt_l[-1] < 0.5
    assert tilt_r[-1] > 4.0
    # and it drifts less. Measured (m): max error in HOLD 1.155 vs 1.748; horizontal error
    # at the end of HOLD 0.693 vs 1.472; max error after the fault (incl. the recovery) 1.302
    # vs 2.138. (The rest is the vertical error: the reference climbs while HOLD descends.)
    err_l, err_r = lv.error_norm, rd.error_norm
    assert err_l[hl].max() < 1.25 and err_r[hr].max() > 1.6
    assert err_l[hl].max() < 0.75 * err_r[hr].max()
    xy_l = np.linalg.norm((lv.p - lv.p_d)[hl][-1, :2])
    xy_r = np.linalg.norm((rd.p - rd.p_d)[hr][-1, :2])
    assert xy_l < 0.75 and xy_l < 0.55 * xy_r
    after_l, after_r = err_l[lv.t >= 35.0].max(), err_r[rd.t >= 35.0].max()
    assert after_l < 1.4 and after_l < 0.7 * after_r
    # no NaN anywhere, adaptation frozen in both
    for log, hold in ((lv, hl), (rd, hr)):
        assert np.isfinite(log.T).all() and np.isfinite(log.tau).all()
        assert np.isfinite(log.p).all() and np.isfinite(log.R).all()
        assert np.ptp(log.theta_norms[hold], axis=0).max() == 0.0
    assert not rd.tau[hr].any()  # rate_damp: today's zero torque


# -- the level hold's dead reckoning ----------------------------------------------------------
@pytest.mark.parametrize("board", [BOARD, NO_BOARD], ids=["board", "no_board"])
@pytest.mark.parametrize("dt", [0.0137, 0.5])
def test_attitude_propagation_is_exact_for_a_rotation_about_one_principal_axis(
        board: tuple[float, float, float], dt: float) -> None:
    # given a roll rate and a held roll torque, from a yawed attitude
    R0, w0, tau = rot_z(0.3), -0.4, 0.012
    R, Om = propagate_attitude(R0, np.array([w0, 0.0, 0.0]), np.array([tau, 0.0, 0.0]), dt,
                               J, board)
    # then: J dw/dt = tau - D w, closed form, any sub-step
    D = board[0]
    if D > 0.0:
        a, w_ss = D / J[0], tau / D
        w = w_ss + (w0 - w_ss) * math.exp(-a * dt)
        angle = w_ss * dt + (w0 - w_ss) * (1.0 - math.exp(-a * dt)) / a
    else:
        w = w0 + tau / J[0] * dt
        angle = w0 * dt + 0.5 * tau / J[0] * dt * dt
    np.testing.assert_allclose(Om, [w, 0.0, 0.0], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(R, R0 @ rot_x(angle), atol=1e-12)


def test_torque_free_propagation_conserves_angular_momentum_and_stays_a_rotation() -> None:
    # an asymmetric body tumbling at ~3.6 rad/s for 1 s, no board
    Jb, Om0 = (7e-4, 9e-4, 1.3e-3), np.array([3.0, 0.5, 2.0])
    R, Om = propagate_attitude(np.eye(3), Om0, np.zeros(3), 1.0, Jb, NO_BOARD)
    L0, L1 = np.array(Jb) * Om0, R @ (np.array(Jb) * Om)  # world frame
    assert np.linalg.norm(L1 - L0) < 1e-3 * np.linalg.norm(L0)  # measured 4.2e-4
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)


def holding(params: FailsafeParams | None = None, board: tuple[float, float, float] = BOARD,
            R: np.ndarray | None = None, t_obs: float = 1.0) -> Failsafe:
    """A failsafe that saw 2.4 N of hover thrust and attitude ``R`` at ``t_obs``, now in HOLD."""
    fs = Failsafe(params or FailsafeParams(), inertia=J, board_damping=board)
    fs.observe_thrust(2.4, 0.02)
    fs.update(t_obs, t_obs, 1)
    fs.observe_attitude(t_obs, np.eye(3) if R is None else R, np.zeros(3))
    assert fs.update(t_obs + 0.11, t_obs, 0) is Mode.HOLD
    return fs


def roll_reference(phi0: float, board: tuple[float, float, float], ticks: int, period: float,
                   k_R: float, k_Omega: float) -> list[float]:
    """Roll angle at each tick under the level hold, by fine RK4 (an independent integration).

    Pure roll: Lee's e_R = sin(phi) e1, so the torque held over tick k is
    ``-k_R sin(phi_k) - k_Omega w_k`` and ``J phi'' = tau_k - D phi'`` in between.
    """
    D, j = board[0], J[0]

    def wdot(tau: float, w: float) -> float:
        return (tau - D * w) / j

    phi, w, out = phi0, 0.0, []
    n = 400
    h = period / n
    for _ in range(ticks):
        out.append(phi)
        tau = -k_R * math.sin(phi) - k_Omega * w
        for _ in range(n):  # RK4 on (phi, w); phi' = w
            a1 = wdot(tau, w)
            a2 = wdot(tau, w + 0.5 * h * a1)
            a3 = wdot(tau, w + 0.5 * h * a2)
            a4 = wdot(tau, w + h * a3)
            phi += h / 6 * (w + 2 * (w + 0.5 * h * a1) + 2 * (w + 0.5 * h * a2) + (w + h * a3))
            w += h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
    return out


@pytest.mark.parametrize("board", [BOARD, NO_BOARD], ids=["board", "no_board"])
def test_level_hold_brings_a_predicted_roll_to_level_as_the_rigid_body_model_says(
        board: tuple[float, float, float]) -> None:
    # given a failsafe that last saw the vehicle rolled 10 deg at heading 0.5 rad, at rest
    phi0, yaw0, period = math.radians(10.0), 0.5, 1 / 45
    p = FailsafeParams()
    fs = holding(p, board, rot_z(yaw0) @ rot_x(phi0), t_obs=1.0)
    # when it commands HOLD at 45 Hz for 2 s, from the observation's time on
    ticks = 91
    rolls, yaws = [], []
    for k in range(ticks):
        fs.command(1.0 + k * period)
        assert fs.attitude is not None
        R = fs.attitude.R
        rolls.append(math.atan2(R[2, 1], R[2, 2]))
        yaws.append(yaw_of(R))
    # then the predicted roll is the model's answer (independent RK4 of the same held torques)
    ref = roll_reference(phi0, board, ticks, period, p.k_R, p.k_Omega)
    np.testing.assert_allclose(rolls, ref, atol=1e-9)
    # it comes level and keeps the heading: no overshoot with the board's damping; without it
    # k_Omega alone damps (zeta ~ 0.5; measured -2.16 deg from 10 deg)
    assert abs(rolls[-1]) < math.radians(0.01)
    assert min(rolls) > (-math.radians(0.1) if board[0] > 0.0 else -0.25 * phi0)
    np.testing.assert_allclose(yaws, yaw0, atol=1e-12)


def test_level_hold_thrust_is_the_descent_thrust_over_the_predicted_cos_tilt_bounded() -> None:
    for tilt, factor in ((10.0, 1.0 / math.cos(math.radians(10.0))), (60.0, 1.0 / MIN_COS_TILT)):
        fs = holding(R=rot_x(math.radians(tilt)))
        cmd = fs.command(1.0)  # at the observation's time: the observed attitude
        assert cmd.T == pytest.approx(0.97 * 2.4 * factor, rel=1e-12)
        assert cmd.tau[0] == pytest.approx(-FailsafeParams().k_R * math.sin(math.radians(tilt)),
                                           rel=1e-12)


def test_hold_falls_back_to_zero_torque_without_a_time_an_observation_or_in_rate_damp() -> None:
    tilted = rot_x(0.2)
    cases = [(holding(R=tilted), None),  # no tick time: today's call
             (holding(FailsafeParams(hold_attitude="rate_damp"), R=tilted), 1.2)]
    blind = Failsafe(FailsafeParams())  # never observed an attitude
    blind.observe_thrust(2.4, 0.02)
    blind.update(1.0, 1.0, 1)
    blind.update(1.2, 1.0, 0)
    cases.append((blind, 1.2))
    for fs, t in cases:
        cmd = fs.command(t)
        assert cmd.T == pytest.approx(0.97 * 2.4) and not cmd.tau.any()


def test_a_stale_estimate_is_dead_reckoned_through_every_torque_sent_since_its_pose() -> None:
    # given: a pose at 0.98 s, its tick at 0.99 s sending tau_a; a pose at 1.0 s (level, still),
    # then no new pose: ticks at 1.02 and 1.04 s send tau_b from the stale 1.0 s estimate
    tau_a, tau_b = 0.004, 0.01
    fs = Failsafe(FailsafeParams(), inertia=J, board_damping=BOARD)
    fs.observe_thrust(2.4, 0.02)
    fs.update(0.99, 0.98, 1)
    fs.observe_attitude(0.99, rot_x(0.3), np.zeros(3), np.array([tau_a, 0, 0]), stamp=0.98)
    fs.update(1.01, 1.0, 1)
    fs.observe_attitude(1.01, np.eye(3), np.zeros(3), np.array([tau_b, 0, 0]), stamp=1.0)
    fs.update(1.03, 1.0, 0)
    fs.observe_attitude(1.03, np.eye(3), np.zeros(3), np.array([tau_b, 0, 0]), stamp=1.0)
    # when HOLD begins at 1.12 s
    assert fs.update(1.12, 1.0, 0) is Mode.HOLD
    fs.command(1.12)
    # then the prediction starts at the 1.0 s pose with tau_a (in force since 0.99 s), tau_b
    # from 1.01 s: the closed form of the roll axis, piecewise
    a = BOARD[0] / J[0]

    def step(w0: float, tau: float, dt: float) -> tuple[float, float]:
        w_ss = tau / BOARD[0]
        e = math.exp(-a * dt)
        return w_ss + (w0 - w_ss) * e, w_ss * dt + (w0 - w_ss) * (1.0 - e) / a

    w1, ang1 = step(0.0, tau_a, 0.01)
    w2, ang2 = step(w1, tau_b, 0.11)
    assert fs.attitude is not None
    np.testing.assert_allclose(fs.attitude.R, rot_x(ang1 + ang2), atol=1e-12)
    np.testing.assert_allclose(fs.attitude.Omega, [w2, 0.0, 0.0], atol=1e-12)


def test_failsafe_for_a_law_takes_the_model_and_board_the_law_assumes() -> None:
    block = load_params_file(params_dir() / "controller.yaml", CONTROLLER_NODE)
    nn = make_controller("nn", block)  # gains.damping: onboard
    fs = Failsafe.for_controller(FailsafeParams(), nn)
    assert fs.inertia == J
    np.testing.assert_allclose(fs.board_damping, BOARD, rtol=1e-12)  # [j1 K_d1, j2 K_d0, 0]/|d|
    ctl = make_controller("nn", {"gains": {"damping": "controller"}})
    assert Failsafe.for_controller(FailsafeParams(), ctl).board_damping == NO_BOARD
    gnn = make_controller("gnn", block)
    assert Failsafe.for_controller(FailsafeParams(), gnn).board_damping == BOARD


def test_observations_are_checked_and_nonfinite_ones_ignored() -> None:
    fs = holding(R=rot_x(0.1))
    with pytest.raises(ValueError, match="expected R"):
        fs.observe_attitude(1.05, np.eye(4), np.zeros(3))
    before = fs.attitude
    fs.observe_attitude(1.05, np.full((3, 3), np.nan), np.zeros(3))
    assert fs.attitude is before
    fs.reset()
    assert fs.attitude is None and fs.mode is Mode.NOMINAL


@pytest.mark.parametrize(("mapping", "fragment"), [({"hold_attitude": "tilt"}, "not one of"),
                                                   ({"k_R": 0.0}, "outside")])
def test_bad_level_hold_params_are_config_errors(mapping: dict[str, object],
                                                 fragment: str) -> None:
    with pytest.raises(ConfigError, match=fragment):
        from_mapping(FailsafeParams, mapping)


def test_outlier_burst_is_rejected_and_does_not_move_the_vehicle() -> None:
    base, _ = run_scenario("clelia_mass", "nn", 0, duration=44.0)
    log, run = run_scenario("clelia_mass", "nn", 0, duration=44.0,
                            faults=["outliers:40:5:1.0"])
    m = metrics_of(log, run.scenario.metrics)
    assert m["rejections"]["outlier_position"] == 5
    assert np.abs(log.p - base.p).max() < 0.05
