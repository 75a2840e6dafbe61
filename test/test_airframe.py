"""Behaviour of the simulated airframe (quadnn_core.airframe) against closed-form answers."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from quadnn_core.airframe import (
    AeroParams,
    Airframe,
    AirframeParams,
    AirframeState,
    GroundEffectParams,
    RotorAllocation,
    RotorParams,
    WindParams,
    aero_wrench,
    drag_matrix,
    draw_noise,
    ground_effect_force,
    ground_effect_z,
    rotor_forces,
    rotor_positions,
    stationary_std,
    wind_rate,
)
from quadnn_core.config import ConfigError, from_mapping
from quadnn_core.so3 import expm_so3
from quadnn_core.types import Command

E3 = np.array([0.0, 0.0, 1.0])


def _params(
    *, aero: bool = False, ground: bool = False, wind: bool = False, floor: bool = False,
    time_constant: float = 0.0, inertia: tuple[float, float, float] = (7e-4, 7e-4, 1.3e-3),
    ground_form: str = "bounded",
) -> AirframeParams:
    return AirframeParams(
        inertia=inertia,
        rotors=RotorParams(time_constant=time_constant),
        aero=AeroParams(enabled=aero),
        ground=GroundEffectParams(enabled=ground, form=ground_form),
        wind=WindParams(enabled=wind),
        floor=floor,
    )


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    return expm_so3(rng.uniform(-math.pi, math.pi, 3) / math.sqrt(3.0))


def _random_state(af: Airframe, rng: np.random.Generator, *, height: float = 1.0) -> AirframeState:
    st = af.initial_state(
        p0=[rng.normal(), rng.normal(), -height],
        v0=rng.normal(0.0, 2.0, 3),
        R0=_random_rotation(rng),
        Omega0=rng.normal(0.0, 3.0, 3),
        rotor_thrust0=rng.uniform(0.0, af.params.rotors.thrust_max, 4),
    )
    return dataclasses.replace(st, v_w=rng.normal(0.0, 2.0, 3))


def _wrench_accel(p: AirframeParams, st: AirframeState, T: float, tau: np.ndarray,
                  f_d: np.ndarray, tau_d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eqs. (5a)-(5b) written out with numpy, as the reference for the fast integrator."""
    J = np.diag(p.inertia)
    v_dot = (-T * st.R @ E3 + f_d) / p.mass + p.gravity * E3
    Om = st.Omega
    Om_dot = np.linalg.solve(J, -np.cross(Om, J @ Om) + tau + tau_d)
    return v_dot, Om_dot


# --- rigid body -------------------------------------------------------------------------------


@pytest.mark.parametrize("time_constant", [0.0, 0.005])
def test_hover_holds_exactly_with_every_effect_off(time_constant: float) -> None:
    # given a level vehicle at rest, no disturbance models, and a command T = m g
    p = _params(time_constant=time_constant, floor=True)
    af = Airframe(p)
    st = af.initial_state([0.3, -0.2, -1.0])
    cmd = Command(p.mass * p.gravity, np.zeros(3))
    rng = np.random.default_rng(1)
    # when it is integrated for 2 s
    for _ in range(2000):
        st, info = af.step(st, cmd, af.dt, rng)
    # then it has not moved
    assert not info.saturated
    np.testing.assert_allclose(st.p, [0.3, -0.2, -1.0], atol=1e-12, rtol=0)
    np.testing.assert_allclose(st.v, 0.0, atol=1e-12)
    np.testing.assert_allclose(st.Omega, 0.0, atol=1e-12)
    np.testing.assert_allclose(st.R, np.eye(3), atol=1e-12)
    assert st.t == pytest.approx(2.0, abs=1e-9)


def test_free_fall_follows_the_parabola() -> None:
    # given zero thrust, no floor and no disturbances
    af = Airframe(_params())
    p0, v0 = np.array([1.0, -2.0, -3.0]), np.array([0.5, -1.0, -2.0])
    st = af.initial_state(p0, v0=v0, R0=_random_rotation(np.random.default_rng(3)))
    rng = np.random.default_rng(0)
    # when it falls for 1.5 s
    for _ in range(1500):
        st, _ = af.step(st, Command(0.0, np.zeros(3)), 1e-3, rng)
    # then p = p0 + v0 t + g t^2 / 2 e3 (RK4 is exact on a quadratic)
    t = st.t
    np.testing.assert_allclose(st.p, p0 + v0 * t + 0.5 * 9.81 * t * t * E3, atol=1e-10)
    np.testing.assert_allclose(st.v, v0 + 9.81 * t * E3, atol=1e-10)


def test_torque_free_spin_conserves_momentum_energy_and_orthonormality() -> None:
    # given an asymmetric body spinning about all axes, no torque
    inertia = (7e-4, 9e-4, 1.3e-3)
    p = _params(inertia=inertia)
    af = Airframe(p)
    J = np.diag(inertia)
    st = af.initial_state([0.0, 0.0, -1.0], Omega0=[2.0, -1.0, 3.0])
    h0 = st.R @ J @ st.Omega
    e0 = 0.5 * st.Omega @ J @ st.Omega
    rng = np.random.default_rng(0)
    worst_ortho = 0.0
    # when it spins freely for 10 s
    for _ in range(10000):
        st, _ = af.step(st, Command(0.0, np.zeros(3)), 1e-3, rng)
        worst_ortho = max(worst_ortho, float(np.abs(st.R.T @ st.R - np.eye(3)).max()))
    # then inertial angular momentum and kinetic energy are conserved to RK4 accuracy
    h = st.R @ J @ st.Omega
    e = 0.5 * st.Omega @ J @ st.Omega
    assert np.linalg.norm(h - h0) / np.linalg.norm(h0) < 1e-9
    assert abs(e - e0) / e0 < 1e-9
    assert worst_ortho < 1e-12
    assert np.linalg.det(st.R) == pytest.approx(1.0, abs=1e-12)


def _flat(st: AirframeState) -> np.ndarray:
    return np.concatenate([st.p, st.v, st.R.ravel(), st.Omega])


def test_rk4_error_falls_sixteenfold_when_dt_halves() -> None:
    # given a smooth, tumbling, dragged trajectory (aero on, no wind noise, no floor contact)
    af = Airframe(_params(aero=True))
    st0 = af.initial_state([0.0, 0.0, -5.0], v0=[2.0, -1.0, 0.5], Omega0=[1.5, -2.0, 2.5])
    cmd = Command(1.3 * af.params.hover_thrust, np.array([4e-3, -3e-3, 2e-3]))
    rng = np.random.default_rng(0)

    def run(dt: float, duration: float = 0.8) -> np.ndarray:
        st = st0
        for _ in range(round(duration / dt)):
            st, info = af.step(st, cmd, dt, rng)
            assert not info.saturated
        return _flat(st)

    # when run at dt, dt/2, dt/4 against a dt/64 reference
    ref = run(0.02 / 64)
    errs = [np.linalg.norm(run(dt) - ref) for dt in (0.02, 0.01, 0.005)]
    # then each halving divides the error by about 2^4
    for coarse, fine in itertools.pairwise(errs):
        assert 12.0 < coarse / fine < 20.0, errs


# --- rotors -----------------------------------------------------------------------------------


def test_allocation_matrix_matches_the_documented_layout() -> None:
    # given the default X layout
    rp = RotorParams()
    alloc = RotorAllocation(rp)
    a = rp.arm_length / math.sqrt(2.0)
    # then rotor 1 (front-right, spinning CCW from above) alone rolls left, pitches up, yaws right
    T, tau = alloc.wrench(np.array([1.0, 0.0, 0.0, 0.0]))
    assert T == 1.0
    np.testing.assert_allclose(tau, [-a, a, rp.yaw_moment_coeff], atol=1e-15)
    # and each column is d_i x (-e3) with the yaw term s_i k_m
    for i, d in enumerate(rotor_positions(rp)):
        np.testing.assert_allclose(alloc.matrix[1:3, i], np.cross(d, -E3)[:2], atol=1e-15)
        assert np.linalg.norm(d) == pytest.approx(rp.arm_length)
    np.testing.assert_allclose(alloc.matrix @ alloc.inverse, np.eye(4), atol=1e-12)


def test_allocation_then_wrench_reproduces_an_unclipped_command() -> None:
    alloc = RotorAllocation(RotorParams())
    rng = np.random.default_rng(7)
    for _ in range(100):
        # given a feasible wrench
        T_i_true = rng.uniform(0.05, alloc.thrust_max - 0.05, 4)
        T, tau = alloc.wrench(T_i_true)
        # when allocated and mixed back
        T_i, saturated = alloc.allocate(T, tau)
        T2, tau2 = alloc.wrench(T_i)
        # then nothing was clipped and the wrench is reproduced to rounding
        assert not saturated
        np.testing.assert_allclose(T_i, T_i_true, rtol=0, atol=1e-14)
        assert T2 == pytest.approx(T, abs=1e-14)
        np.testing.assert_allclose(tau2, tau, rtol=0, atol=1e-16)


@pytest.mark.parametrize(
    ("T", "tau"),
    [
        (2.42, [0.0, 0.0, 0.05]),  # yaw demand drives two rotors negative
        (2.42, [-0.2, 0.0, 0.0]),  # roll demand beyond what the arms can give
        (6.0, [0.0, 0.0, 0.0]),  # more than 4 T_max
        (-1.0, [0.0, 0.0, 0.0]),  # negative collective thrust
    ],
)
def test_allocation_clips_and_reports_saturation(T: float, tau: list[float]) -> None:
    alloc = RotorAllocation(RotorParams())
    T_i, saturated = alloc.allocate(T, np.array(tau))
    assert saturated
    assert np.all(T_i >= 0.0)
    assert np.all(T_i <= alloc.thrust_max)
    raw = alloc.inverse @ np.array([T, *tau])
    np.testing.assert_allclose(T_i, np.clip(raw, 0.0, alloc.thrust_max), atol=1e-15)


def test_step_reports_the_clipped_wrench_it_applied() -> None:
    af = Airframe(_params())
    st = af.initial_state([0.0, 0.0, -1.0])
    _, info = af.step(st, Command(2.42, np.array([0.0, 0.0, 0.05])), 1e-3,
                      np.random.default_rng(0))
    assert info.saturated
    T, tau = af.allocation.wrench(info.rotor_thrust)
    assert info.T == pytest.approx(T, abs=1e-15)
    np.testing.assert_allclose(info.tau, tau, atol=1e-16)
    assert tau[2] < 0.05  # the yaw demand was not met


# --- aerodynamics -----------------------------------------------------------------------------


def test_rotor_drag_opposes_the_rotor_airspeed() -> None:
    ap = AeroParams()
    pos = rotor_positions(RotorParams())
    rng = np.random.default_rng(11)
    for _ in range(50):
        R = _random_rotation(rng)
        v, v_w, Om = rng.normal(0, 3, 3), rng.normal(0, 2, 3), rng.normal(0, 3, 3)
        T_i = rng.uniform(0.1, 1.0, 4)
        F = rotor_forces(ap, R, v, v_w, Om, pos, T_i)
        v_r = R.T @ (v - v_w) + np.cross(Om, pos)
        assert np.all(np.einsum("ij,ij->i", F, v_r) < 0.0)
        # with no rotation the total body force opposes the body airspeed
        f, _ = aero_wrench(ap, R, v, v_w, np.zeros(3), pos, T_i)
        assert float((R.T @ f) @ (R.T @ (v - v_w))) < 0.0


def test_single_rotor_drag_matches_a_hand_computation() -> None:
    # given only rotor 1 (front-right, d1 = (a, a, 0)) at 0.5 N, level, flying north at 1 m/s,
    # yawing at w3 = 2 rad/s, no wind
    ap = AeroParams()
    a = 0.1 / math.sqrt(2.0)
    T1, w3 = 0.5, 2.0
    v_r = np.array([1.0 - w3 * a, w3 * a, 0.0])  # v + Omega x d1
    F = -T1 * np.array([
        (ap.c_a + ap.c_dx) * v_r[0] - ap.c_b * v_r[1],
        ap.c_b * v_r[0] + (ap.c_a + ap.c_dy) * v_r[1],
        0.0,
    ])
    tau = np.array([0.0, 0.0, a * F[1] - a * F[0]])  # d1 x F
    pos = rotor_positions(RotorParams())
    args = (np.eye(3), np.array([1.0, 0.0, 0.0]), np.zeros(3), np.array([0.0, 0.0, w3]), pos,
            np.array([T1, 0.0, 0.0, 0.0]))
    # then the closed form agrees
    f_cf, tau_cf = aero_wrench(ap, *args)
    np.testing.assert_allclose(f_cf, F, atol=1e-15)
    np.testing.assert_allclose(tau_cf, tau, atol=1e-16)
    # and so does the integrator's derivative (motor lag on, so the rotor state is used)
    p = _params(aero=True, time_constant=0.005)
    af = Airframe(p)
    st = af.initial_state([0.0, 0.0, -1.0], v0=[1.0, 0.0, 0.0], Omega0=[0.0, 0.0, w3],
                          rotor_thrust0=[T1, 0.0, 0.0, 0.0])
    T, tau_r = af.allocation.wrench(st.rotor_thrust)
    v_dot, Om_dot = af.accelerations(st, Command(0.0, np.zeros(3)))
    ref_v, ref_Om = _wrench_accel(p, st, T, tau_r, F, tau)
    np.testing.assert_allclose(v_dot, ref_v, atol=1e-13)
    np.testing.assert_allclose(Om_dot, ref_Om, atol=1e-11)


def test_aero_closed_form_equals_the_per_rotor_sum() -> None:
    p = _params(aero=True, time_constant=0.005)
    af = Airframe(p)
    pos = af.allocation.positions
    rng = np.random.default_rng(5)
    for _ in range(200):
        # given a random state and rotor thrusts
        st = _random_state(af, rng)
        # when summed naively, rotor by rotor: f = R sum F_i, tau = sum d_i x F_i
        F = rotor_forces(p.aero, st.R, st.v, np.zeros(3), st.Omega, pos, st.rotor_thrust)
        f_naive = st.R @ F.sum(axis=0)
        tau_naive = sum(np.cross(d, Fi) for d, Fi in zip(pos, F, strict=True))
        # then the numpy closed form agrees ...
        f_cf, tau_cf = aero_wrench(p.aero, st.R, st.v, np.zeros(3), st.Omega, pos,
                                   st.rotor_thrust)
        np.testing.assert_allclose(f_cf, f_naive, rtol=0, atol=1e-12)
        np.testing.assert_allclose(tau_cf, tau_naive, rtol=0, atol=1e-12)
        # ... and the integrator's scalar closed form, seen through the accelerations
        T, tau = af.allocation.wrench(st.rotor_thrust)
        v_dot, Om_dot = af.accelerations(st, Command(0.0, np.zeros(3)))
        f_fast = p.mass * (v_dot - p.gravity * E3) + T * st.R @ E3
        J = np.diag(p.inertia)
        tau_fast = J @ Om_dot + np.cross(st.Omega, J @ st.Omega) - tau
        np.testing.assert_allclose(f_fast, f_naive, rtol=0, atol=1e-12)
        np.testing.assert_allclose(tau_fast, tau_naive, rtol=0, atol=1e-12)


@pytest.mark.parametrize("in_rotor_airspeed", [True, False])
@pytest.mark.parametrize("form", ["bounded", "printed", "thrust_scaled"])
def test_accelerations_equal_eq5_with_the_reference_disturbance(
    in_rotor_airspeed: bool, form: str
) -> None:
    # given every effect on and random states, some inside the ground-effect zone, some on
    # the floor (an initial height below it starts at the contact's resting depth)
    base = AirframeParams()
    p = dataclasses.replace(
        base,
        rotors=RotorParams(time_constant=0.005),
        wind=dataclasses.replace(base.wind, in_rotor_airspeed=in_rotor_airspeed),
        ground=dataclasses.replace(base.ground, form=form),
    )
    af = Airframe(p)
    rng = np.random.default_rng(9)
    for k in range(100):
        st = _random_state(af, rng, height=-0.01 + 0.8 * k / 100)
        T, tau = af.allocation.wrench(st.rotor_thrust)
        # when the integrator's derivative is compared with eq. (5) and disturbance()
        f_d, tau_d = af.disturbance(st)
        ref_v, ref_Om = _wrench_accel(p, st, T, tau, f_d, tau_d)
        v_dot, Om_dot = af.accelerations(st, Command(1.0, np.zeros(3)))
        # then they agree
        np.testing.assert_allclose(v_dot, ref_v, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(Om_dot, ref_Om, rtol=1e-12, atol=1e-9)


def test_without_lag_the_accelerations_use_the_clipped_command() -> None:
    p = _params(aero=True)
    af = Airframe(p)
    st = _random_state(af, np.random.default_rng(2))
    cmd = Command(3.0, np.array([0.02, -0.01, 0.06]))
    T_i, saturated = af.allocation.allocate(cmd.T, cmd.tau)
    assert saturated
    T, tau = af.allocation.wrench(T_i)
    f_d, tau_d = af.disturbance(dataclasses.replace(st, rotor_thrust=T_i))
    ref_v, ref_Om = _wrench_accel(p, st, T, tau, f_d, tau_d)
    v_dot, Om_dot = af.accelerations(st, cmd)
    np.testing.assert_allclose(v_dot, ref_v, atol=1e-12)
    np.testing.assert_allclose(Om_dot, ref_Om, atol=1e-9)


def test_drag_matrix_has_the_flapping_and_induced_drag_blocks() -> None:
    D = drag_matrix(AeroParams(c_a=0.015, c_b=0.005, c_dx=0.01, c_dy=0.02))
    np.testing.assert_allclose(D, [[0.025, -0.005, 0.0], [0.005, 0.035, 0.0], [0.0, 0.0, 0.0]])


# --- ground effect ----------------------------------------------------------------------------


def test_bounded_ground_effect_is_zero_at_z0_and_follows_the_formula_below() -> None:
    gp = GroundEffectParams()
    assert ground_effect_z(gp, gp.z0) == 0.0
    assert ground_effect_z(gp, 2.0) == 0.0
    assert ground_effect_z(gp, gp.z0 - 1e-9) == pytest.approx(0.0, abs=1e-9)
    for h in (0.03, 0.1, 0.25, 0.45):
        expected = -gp.c_g * (1.0 / (4.0 * h * h) - 1.0 / (4.0 * gp.z0**2))
        assert ground_effect_z(gp, h) == pytest.approx(expected, rel=1e-14)
        assert ground_effect_z(gp, h) < 0.0  # lift, i.e. up in NED
        np.testing.assert_array_equal(
            ground_effect_force(gp, np.array([0.4, -0.3, -h])), [0.0, 0.0, ground_effect_z(gp, h)]
        )


def test_ground_effect_is_finite_at_and_below_the_floor_height() -> None:
    gp = GroundEffectParams()
    at_min = -gp.c_g * (1.0 / (4.0 * gp.p_z_min**2) - 1.0 / (4.0 * gp.z0**2))
    for h in (gp.p_z_min, 0.01, 0.0, -0.1):
        assert ground_effect_z(gp, h) == pytest.approx(at_min, rel=1e-14)
    # about 1.6 N of lift at 2 cm: less than the 2.42 N weight, so a landed vehicle stays down
    assert -at_min == pytest.approx(1.6224, abs=1e-4)


def test_printed_ground_effect_form_is_selectable() -> None:
    gp = from_mapping(GroundEffectParams, {"form": "printed"})
    h = 0.2
    expected = -(gp.c_g / (4.0 * h * h) - gp.c_g / (gp.z0 - h) ** 2)
    assert ground_effect_z(gp, h) == pytest.approx(expected, rel=1e-14)
    assert ground_effect_z(gp, gp.z0 - 1e-3) > 1e3  # the singularity of docs/design.md 4
    assert ground_effect_z(gp, gp.z0) == 0.0
    with pytest.raises(ConfigError, match="form"):
        from_mapping(GroundEffectParams, {"form": "cubic"})


def test_ground_effect_lifts_a_hovering_vehicle_near_the_floor() -> None:
    p = _params(ground=True, floor=True)
    af = Airframe(p)
    h = 0.1
    st = af.initial_state([0.0, 0.0, -h])
    v_dot, _ = af.accelerations(st, Command(p.hover_thrust, np.zeros(3)))
    assert v_dot[2] == pytest.approx(ground_effect_z(p.ground, h) / p.mass, rel=1e-12)


# --- wind -------------------------------------------------------------------------------------


def _wind_run(seed: int, steps: int, dt: float = 1e-3, wp: WindParams | None = None
              ) -> np.ndarray:
    p = dataclasses.replace(_params(floor=True), wind=wp or WindParams())
    af = Airframe(p)
    st = af.initial_state([0.0, 0.0, -1.0])
    rng = np.random.default_rng(seed)
    cmd = Command(p.hover_thrust, np.zeros(3))
    out = np.empty((steps, 3))
    for k in range(steps):
        st, _ = af.step(st, cmd, dt, rng)
        out[k] = st.v_w
    return out


def test_wind_reaches_the_stationary_std_of_the_design_notes() -> None:
    # given the Sec. V-B wind, integrated for 2000 s at its sample time
    v_w = _wind_run(seed=2024, steps=200_000, dt=0.01)
    # when the first 20 s (about 30 time constants) are dropped
    std = v_w[2000:].std(axis=0)
    # then the std matches the analytic value and design.md's [2.3, 2.05, 0.74] m/s. The sample
    # std of this OU process over T = 1980 s has a relative spread of 1/sqrt(2 rate T), i.e.
    # 1.1-1.3 %, so 5 % is a 4-sigma band.
    np.testing.assert_allclose(std, stationary_std(WindParams()), rtol=0.05)
    np.testing.assert_allclose(std, [2.3, 2.05, 0.74], rtol=0.05)
    np.testing.assert_allclose(stationary_std(WindParams()), [2.3, 2.05, 0.74], rtol=0.01)


def test_wind_step_solves_the_linear_wind_ode_with_the_held_sample() -> None:
    # given a wind away from its mean and a known first noise sample
    wp = WindParams(mean=(1.0, -2.0, 0.5))
    p = dataclasses.replace(_params(), wind=wp)
    af = Airframe(p)
    v0 = np.array([3.0, 1.0, -1.0])
    st = dataclasses.replace(af.initial_state([0.0, 0.0, -1.0]), v_w=v0)
    w_d = draw_noise(wp, np.random.default_rng(6))
    # when stepped 5 ms (inside one hold) with the same seed
    st1, _ = af.step(st, Command(p.hover_thrust, np.zeros(3)), 5e-3, np.random.default_rng(6))
    # then v_w is the exact solution of dv/dt = rate (mean + gain w_d - v), to RK4 accuracy
    rate, target = np.array(wp.rate), np.array(wp.mean) + np.array(wp.gain) * w_d
    np.testing.assert_array_equal(st1.w_d, w_d)
    np.testing.assert_allclose(st1.v_w, target + (v0 - target) * np.exp(-rate * 5e-3), atol=1e-11)
    np.testing.assert_allclose(wind_rate(wp, v0, w_d), rate * (target - v0), rtol=1e-14)
    assert st1.t_next_wind == pytest.approx(wp.sample_time)


def test_wind_is_reproducible_per_seed() -> None:
    a, b, c = _wind_run(1, 500), _wind_run(1, 500), _wind_run(2, 500)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.1


def test_wind_noise_is_held_for_one_sample_time() -> None:
    p = dataclasses.replace(_params(), wind=WindParams())
    af = Airframe(p)
    st = af.initial_state([0.0, 0.0, -1.0])
    rng = np.random.default_rng(4)
    samples = []
    for _ in range(100):
        st, _ = af.step(st, Command(p.hover_thrust, np.zeros(3)), 1e-3, rng)
        samples.append(tuple(st.w_d))
    assert len(set(samples)) == 10  # 100 ms of 10 ms holds
    assert all(samples[k] == samples[10 * (k // 10)] for k in range(100))
    # the sample variance is noise_power / sample_time = 0.1
    assert np.std(np.array(samples)) == pytest.approx(math.sqrt(0.1), rel=0.5)


def test_a_long_step_splits_at_wind_sample_boundaries() -> None:
    # given the same seed, 50 steps of 1 ms versus one step of 50 ms
    p = dataclasses.replace(_params(), wind=WindParams())
    af = Airframe(p)
    st0 = af.initial_state([0.0, 0.0, -1.0])
    cmd = Command(p.hover_thrust, np.zeros(3))
    rng = np.random.default_rng(8)
    st = st0
    for _ in range(50):
        st, _ = af.step(st, cmd, 1e-3, rng)
    long, _ = af.step(st0, cmd, 0.05, np.random.default_rng(8))
    # then both saw the same five held samples and agree to the integration error
    np.testing.assert_array_equal(long.w_d, st.w_d)
    np.testing.assert_allclose(long.v_w, st.v_w, atol=1e-6)
    assert long.t_next_wind == pytest.approx(st.t_next_wind, abs=1e-12)


def test_a_noise_free_mean_wind_blows_steadily_with_signed_square_drag() -> None:
    wp = WindParams(noise_power=0.0, mean=(-5.8, 1.0, 0.0))
    p = dataclasses.replace(_params(), wind=wp)
    af = Airframe(p)
    st = af.initial_state([0.0, 0.0, -1.0])
    for _ in range(100):
        st, _ = af.step(st, Command(p.hover_thrust, np.zeros(3)), 1e-3, np.random.default_rng(0))
    np.testing.assert_array_equal(st.v_w, wp.mean)
    f_d, _ = af.disturbance(st)
    np.testing.assert_allclose(f_d, [-0.0035 * 5.8**2, 0.0035, 0.0], atol=1e-15)
    unsigned = Airframe(dataclasses.replace(p, wind=dataclasses.replace(wp, signed_square=False)))
    f_u, _ = unsigned.disturbance(st)
    np.testing.assert_allclose(f_u, [0.0035 * 5.8**2, 0.0035, 0.0], atol=1e-15)


# --- motor lag --------------------------------------------------------------------------------


def test_motor_lag_gives_a_first_order_step_response() -> None:
    # given motors at rest and a 20 ms lag
    tau_m = 0.02
    p = _params(time_constant=tau_m, floor=True)
    af = Airframe(p)
    st = af.initial_state([0.0, 0.0, -1.0], rotor_thrust0=np.zeros(4))
    cmd = Command(1.5 * p.hover_thrust, np.array([1e-3, -2e-3, 1e-3]))
    T_c, saturated = af.allocation.allocate(cmd.T, cmd.tau)
    assert not saturated
    rng = np.random.default_rng(0)
    worst = 0.0
    # when the step command is held for 0.1 s
    for _ in range(100):
        st, info = af.step(st, cmd, 1e-3, rng)
        expected = T_c * (1.0 - math.exp(-st.t / tau_m))
        worst = max(worst, float(np.abs(st.rotor_thrust - expected).max()))
    # then every rotor follows T_c (1 - exp(-t / tau))
    assert worst < 1e-6
    np.testing.assert_allclose(info.rotor_thrust, T_c, atol=1e-15)


def test_without_lag_the_motor_state_is_the_clipped_command() -> None:
    af = Airframe(_params())
    st = af.initial_state([0.0, 0.0, -1.0], rotor_thrust0=np.zeros(4))
    cmd = Command(2.0, np.array([0.0, 0.0, 0.03]))
    st, info = af.step(st, cmd, 1e-3, np.random.default_rng(0))
    T_i, _ = af.allocation.allocate(cmd.T, cmd.tau)
    np.testing.assert_array_equal(st.rotor_thrust, T_i)
    np.testing.assert_array_equal(info.rotor_thrust, T_i)


def test_step_refuses_a_dt_too_long_for_the_motor_lag() -> None:
    af = Airframe(_params(time_constant=0.005))
    st = af.initial_state([0.0, 0.0, -1.0])
    with pytest.raises(ValueError, match="time constant"):
        af.step(st, Command(1.0, np.zeros(3)), 0.02, np.random.default_rng(0))
    with pytest.raises(ValueError, match="dt"):
        af.step(st, Command(1.0, np.zeros(3)), 0.0, np.random.default_rng(0))


# --- parameters -------------------------------------------------------------------------------


def test_params_build_from_a_nested_mapping() -> None:
    p = from_mapping(
        AirframeParams,
        {"mass": 0.3, "wind": {"enabled": False, "mean": [5.8, 0.0, 0.0]},
         "ground": {"form": "printed"}, "rotors": {"time_constant": 0.005}},
        source="test.yaml",
    )
    assert p.mass == 0.3
    assert p.wind.mean == (5.8, 0.0, 0.0)
    assert not p.wind.enabled
    assert p.ground.form == "printed"
    assert p.rotors.thrust_max == pytest.approx(2.25 * 0.247 * 9.81 / 4.0)
    assert 4.0 * p.rotors.thrust_max / (AirframeParams().hover_thrust) == pytest.approx(2.25)


@pytest.mark.parametrize(
    ("mapping", "key"),
    [
        ({"mas": 0.3}, "mas"),
        ({"wind": {"speed": 1.0}}, "wind.speed"),
        ({"mass": 1}, "mass"),
        ({"wind": {"rate": [1, 2, 3]}}, "wind.rate"),
        ({"mass": -0.2}, "mass"),
        ({"inertia": [7e-4, 7e-4, -1e-3]}, "inertia[2]"),
        ({"inertia": [1e-4, 1e-4, 1e-3]}, "inertia"),
        ({"rotors": {"thrust_max": 0.5}}, "rotors.thrust_max"),
        ({"rotors": {"time_constant": 1e-4}}, "rotors.time_constant"),
        ({"ground": {"p_z_min": 0.6}}, "ground.p_z_min"),
    ],
)
def test_params_refuse_bad_input_naming_the_key(mapping: dict[str, object], key: str) -> None:
    with pytest.raises(ConfigError) as exc:
        from_mapping(AirframeParams, mapping, source="airframe.yaml")
    assert exc.value.key == key
    assert exc.value.source == "airframe.yaml"


def test_fan_switches_the_mean_wind_on_and_off_with_first_order_response() -> None:
    params = from_mapping(AirframeParams, {"wind": {"gain": [0.0, 0.0, 0.0],
                                           "fan_mean": [5.8, 0.0, 0.0], "fan_on": 1.0,
                                           "fan_off": 3.0},
                                  "aero": {"enabled": False}, "floor": False}, lenient=True)
    af = Airframe(params)
    st = af.initial_state(np.array([0.0, 0.0, -1.0]))
    rng = np.random.default_rng(0)
    hover = Command(params.mass * params.gravity, np.zeros(3))
    seen = {}
    for k in range(4000):
        st, _ = af.step(st, hover, 1e-3, rng)
        if k + 1 in (1000, 2000, 3000, 4000):
            seen[k + 1] = float(st.v_w[0])
    rate = params.wind.rate[0]
    assert seen[1000] == pytest.approx(0.0, abs=1e-12)
    assert seen[2000] == pytest.approx(5.8 * (1 - math.exp(-rate * 1.0)), rel=1e-6)
    v3 = 5.8 * (1 - math.exp(-rate * 2.0))
    assert seen[3000] == pytest.approx(v3, rel=1e-6)
    assert seen[4000] == pytest.approx(v3 * math.exp(-rate * 1.0), rel=1e-6)
