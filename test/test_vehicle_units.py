"""SI <-> flight-stack units (quadnn_core.vehicles) against published numbers and closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadnn_core.vehicles import CrazyflieParams, Px4Allocation, Px4Params, body_rate_setpoint
from quadnn_core.vehicles import crazyflie as cf
from quadnn_core.vehicles.px4 import motor_command, thrust_fraction
from quadnn_core.vehicles.rates import applied_torque

# PX4 x500 as PX4's `control_allocator status` prints it (docs/vehicles.md section 1).
X500 = Px4Params(rotor_px=(0.1515, -0.1515, 0.1515, -0.1515),
                 rotor_py=(0.245, -0.1875, -0.245, 0.1875),
                 ct=(6.5, 6.5, 6.5, 6.5), km=(0.05, 0.05, -0.05, -0.05))


def _printed(x: np.ndarray, decimals: int) -> np.ndarray:
    return np.round(x, decimals)


def test_x500_effectiveness_equals_px4s_printed_rows() -> None:
    B = Px4Allocation.from_params(X500).effectiveness
    np.testing.assert_array_equal(_printed(B[0], 5), [-1.5925, 1.21875, 1.5925, -1.21875])
    np.testing.assert_array_equal(_printed(B[1], 5), [0.98475, -0.98475, 0.98475, -0.98475])
    np.testing.assert_array_equal(_printed(B[2], 5), [0.325, 0.325, -0.325, -0.325])
    np.testing.assert_array_equal(B[3:5], np.zeros((2, 4)))
    np.testing.assert_array_equal(B[5], [-6.5] * 4)


def test_x500_scale_and_normalised_effectiveness_equal_the_published_numbers() -> None:
    a = Px4Allocation.from_params(X500)
    assert _printed(a.scale[0], 5) == _printed(a.scale[1], 5) == 0.35903
    assert round(a.scale[2], 4) == 0.8715
    assert round(a.scale[5], 5) == 0.03846
    E = a.normalised_effectiveness
    np.testing.assert_array_equal(_printed(E[0], 5), [-0.57175, 0.43757, 0.57175, -0.43757])
    np.testing.assert_array_equal(_printed(E[1], 5), [0.35355, -0.35355, 0.35355, -0.35355])
    np.testing.assert_array_equal(_printed(E[2], 5), [0.28324, 0.28324, -0.28324, -0.28324])
    np.testing.assert_array_equal(_printed(E[5], 5), [-0.25] * 4)
    np.testing.assert_array_equal(np.round(a.torque_per_unit, 3), [2.785, 2.785, 1.147])
    assert round(a.thrust_per_unit, 6) == 26.0


def test_symmetric_x_closed_form() -> None:
    # Rotors at (+-a, +-a), CT c, KM k: pinv columns have |entries| 1/(4ca), 1/(4ck), 1/(4c), so
    # scale_rp = sqrt(4/(16c^2a^2) / 2) = 1/(2 sqrt2 c a), yaw 1/(4ck), thrust 1/(4c).
    a, c, k = 0.174, 8.55, 0.016
    p = Px4Params(rotor_px=(a, -a, a, -a), rotor_py=(a, -a, -a, a), ct=(c,) * 4,
                  km=(k, k, -k, -k))
    s = Px4Allocation.from_params(p).scale
    assert s[0] == pytest.approx(1.0 / (2.0 * math.sqrt(2.0) * c * a), rel=1e-12)
    assert s[2] == pytest.approx(1.0 / (4.0 * c * k), rel=1e-12)
    assert s[5] == pytest.approx(1.0 / (4.0 * c), rel=1e-12)


@pytest.mark.parametrize("tau", [(0.3, -0.2, 0.05), (-1.0, 2.0, -0.4), (0.0, 0.0, 0.0)])
@pytest.mark.parametrize("T", [0.0, 9.81, 19.62, 30.0])
def test_si_to_normalised_to_si_round_trips_and_the_mix_gives_the_wrench(
        tau: tuple[float, float, float], T: float) -> None:
    a = Px4Allocation.from_params(X500)
    c = a.normalised_torque(np.array(tau))
    tb = a.thrust_body(T)
    np.testing.assert_allclose(a.torque(c), tau, atol=1e-14)
    assert a.collective_thrust(tb) == pytest.approx(T, abs=1e-13)
    assert tb[2] <= 0.0  # FRD: upward thrust is -z
    # PX4's mix turns the normalised setpoint into rotor commands whose physical wrench is the
    # SI one (B u = [tau; 0; 0; -T]).
    u = a.rotor_commands(tb, c)
    w = a.effectiveness @ u
    np.testing.assert_allclose(w, [*tau, 0.0, 0.0, -T], atol=1e-12)


def test_thrust_model_linearisation_round_trips() -> None:
    u = np.linspace(0.0, 1.0, 11)
    for f in (0.0, 0.3, 1.0):
        np.testing.assert_allclose(motor_command(thrust_fraction(u, f), f), u, atol=1e-12)
    # f = 1: fraction = u^2; half the thrust needs u = sqrt(0.5)
    assert motor_command(0.5, 1.0) == pytest.approx(math.sqrt(0.5))


def test_crazyflie_units_equal_the_firmware_numbers() -> None:
    p = CrazyflieParams()
    assert p.roll_torque_per_unit == pytest.approx(1.19e-7, rel=2e-3)
    # the default kp = 250 per deg/s is a board damping of 1.71e-3 N m s/rad
    D = cf.rate_damping(np.array([250.0, 250.0, 120.0]), p)
    assert D[0] == pytest.approx(1.71e-3, rel=3e-3)
    np.testing.assert_allclose(cf.rate_kp(D, p), [250.0, 250.0, 120.0], rtol=1e-12)


def test_crazyflie_thrust_round_trips_on_its_grid_and_clips() -> None:
    p = CrazyflieParams()
    for cmd in (0, 1, 36180, 60000):
        assert cf.thrust_command(cf.thrust_from_command(cmd, p), p) == (cmd, False)
    assert cf.thrust_command(1.0, p) == (60000, True)
    assert cf.thrust_command(-0.1, p) == (0, True)
    hover = 0.027 * 9.81
    cmd, _ = cf.thrust_command(hover, p)
    assert abs(cf.thrust_from_command(cmd, p) - hover) <= 0.5 * p.thrust_per_unit
    with pytest.raises(ValueError, match="thrust"):
        cf.thrust_command(float("nan"), p)


def test_crazyflie_rate_signs_follow_cflib_and_the_firmware() -> None:
    # FRD (p, q, r) = (+roll right-down, +nose up, +clockwise from above); cflib takes roll
    # right-down, pitch nose-down, yawrate clockwise, in deg/s.
    out = cf.rates_to_cflib(np.array([1.0, 1.0, 1.0]))
    np.testing.assert_allclose(out, np.degrees([1.0, -1.0, 1.0]))
    w = np.array([0.3, -1.2, 2.0])
    np.testing.assert_allclose(cf.rates_from_cflib(cf.rates_to_cflib(w)), w, atol=1e-15)


def test_body_rate_setpoint_with_k_equal_d_applies_the_law_exactly() -> None:
    # Omega_sp = D^-1 tau_law: the board's K (Omega_sp - Omega) = tau_law - D Omega for any
    # true Omega (the estimate is not used).
    D = np.array([0.098, 0.0952, 0.0312])
    tau = np.array([0.01, -0.02, 0.003])
    sp = body_rate_setpoint(tau, D, D, omega_hat=np.array([9.0, 9.0, 9.0]))
    np.testing.assert_allclose(sp, tau / D)
    for omega in (np.zeros(3), np.array([1.0, -2.0, 0.5])):
        np.testing.assert_allclose(applied_torque(sp, D, omega), tau - D * omega, atol=1e-15)


def test_body_rate_setpoint_on_an_undamped_axis_adds_the_estimate() -> None:
    # yaw: the law damps yaw itself (D = 0), the board has K > 0: Omega_sp = Omega_hat + tau/K,
    # so with a true rate equal to the estimate the board applies tau_law.
    K = np.array([0.1, 0.1, 0.05])
    D = np.array([0.1, 0.1, 0.0])
    tau = np.array([0.0, 0.0, 0.004])
    w = np.array([0.0, 0.0, 0.7])
    sp = body_rate_setpoint(tau, K, D, w)
    assert sp[2] == pytest.approx(0.7 + 0.004 / 0.05)
    np.testing.assert_allclose(applied_torque(sp, K, w), tau - D * w, atol=1e-15)


def test_body_rate_setpoint_refuses_a_non_positive_gain() -> None:
    with pytest.raises(ValueError, match="gain"):
        body_rate_setpoint(np.zeros(3), np.array([0.1, 0.0, 0.1]), np.zeros(3), np.zeros(3))
