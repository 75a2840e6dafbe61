"""The paper's NN controller against closed forms, invariants and the stability conditions."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from quadnn_core.config import ConfigError, from_mapping
from quadnn_core.controllers import (
    CollinearRBF,
    NNAdaptiveController,
    NNControllerConfig,
    smooth_projection,
    smooth_projection_rows,
)
from quadnn_core.controllers.nn_config import NNGains, lyapunov_w1_matrix
from quadnn_core.controllers.registry import make_controller
from quadnn_core.so3 import E3, expm_so3, skew
from quadnn_core.types import ReferenceSample, VehicleState


def random_state(rng: np.random.Generator) -> VehicleState:
    return VehicleState(
        p=rng.normal(size=3), v=rng.normal(size=3), R=expm_so3(rng.normal(size=3)),
        Omega=rng.normal(size=3) * 4.0,
    )


def random_reference(rng: np.random.Generator) -> ReferenceSample:
    return ReferenceSample(p=rng.normal(size=3), v=rng.normal(size=3), a=rng.normal(size=3),
                           yaw=float(rng.uniform(-3, 3)))


def randomize_adaptive_state(c: NNAdaptiveController, rng: np.random.Generator) -> None:
    c.state.theta_hat_T[:] = rng.normal(size=c.state.theta_hat_T.shape) * 0.004
    c.state.psi_hat[:] = rng.uniform(0.0, 1.0, size=3)


def literal_u(c: NNAdaptiveController, x: VehicleState, r: ReferenceSample) -> np.ndarray:
    """eqs. (6)-(12) transcribed with skew matrices, independently of the implementation."""
    cfg = c.config
    m, g, dl = cfg.model.mass, cfg.model.gravity, cfg.model.delta
    J = np.diag(cfg.model.inertia)
    Ji = np.linalg.inv(J)
    gn = cfg.gains
    Kp, Kv, Kd = np.diag(gn.K_p), np.diag(gn.K_v), np.diag(gn.K_d)
    kl, b = gn.k_lambda, gn.beta
    R, Om = x.R, x.Omega
    z_p = x.p + dl * R @ E3 - r.p
    z_v = x.v + dl * R @ skew(Om) @ E3 + kl * z_p - r.v
    nu = np.concatenate([R.T @ z_p, R.T @ z_v, [-x.p[2]], x.v, Om])
    W = c.rbf.direct(nu)
    theta_hat = c.state.theta_hat_T.T  # (n, 3), the paper's layout
    xi = (Kp @ z_p + Kv @ z_v + g * E3 + dl * R @ skew(Om) @ skew(Om) @ E3 + theta_hat.T @ W
          + dl * R @ skew(E3) @ Ji @ skew(Om) @ J @ Om + kl * z_v - kl**2 * z_p - r.a)
    A = -np.hstack([E3[:, None] / m, dl * skew(E3) @ Ji])
    sat = np.clip(Om, -gn.Omega_max, gn.Omega_max)
    Tz = np.diag(np.tanh((b * z_p + z_v) / gn.eps_tanh))
    bracket = xi + R @ Kd @ skew(E3) @ sat + Tz @ c.state.psi_hat
    return np.asarray(-A.T @ np.linalg.inv(A @ A.T) @ R.T @ bracket)


@pytest.mark.parametrize("seed", range(20))
def test_control_law_matches_literal_eq12_and_closed_form(seed: int) -> None:
    rng = np.random.default_rng(seed)
    c = NNAdaptiveController()
    randomize_adaptive_state(c, rng)
    x, r = random_state(rng), random_reference(rng)
    u = literal_u(c, x, r)
    expected_tau = u[1:] - c.config.gains.k_gamma * x.Omega[2] * c.config.model.inertia[2] * E3
    cf = c.closed_form(x, r)
    cmd = c.step(x, r, 0.0)
    scale = 1.0 + np.abs(u).max()
    assert abs(cmd.T - u[0]) <= 1e-12 * scale
    np.testing.assert_allclose(cmd.tau, expected_tau, rtol=0, atol=1e-12 * scale)
    assert abs(cf.T - cmd.T) <= 1e-12 * scale
    np.testing.assert_allclose(cf.tau, cmd.tau, rtol=0, atol=1e-12 * scale)


def test_AAT_inverse_is_the_papers_diagonal() -> None:
    c = NNAdaptiveController()
    m, (j1, j2, _), d = c.config.model.mass, c.config.model.inertia, c.config.model.delta
    expected = np.diag([j2**2 / d**2, j1**2 / d**2, m**2])
    np.testing.assert_allclose(c.AAT_inv, expected, rtol=1e-12, atol=0)


def test_rbf_collinear_shortcut_equals_direct_distances() -> None:
    rng = np.random.default_rng(1)
    net = CollinearRBF(NNControllerConfig().network.centre_direction(), 1024, 7.07)
    for _ in range(50):
        nu = rng.normal(size=13) * rng.uniform(0.1, 20.0)
        np.testing.assert_allclose(net(nu), net.direct(nu), rtol=1e-12, atol=1e-300)


def test_rbf_centres_are_c_kron_delta() -> None:
    net = CollinearRBF(np.arange(1.0, 14.0), 8, 1.0)
    np.testing.assert_allclose(net.Delta, [-1, -0.75, -0.5, -0.25, 0, 0.25, 0.5, 0.75])
    np.testing.assert_allclose(net.centres[:, 0], -np.arange(1.0, 14.0))


@pytest.mark.parametrize("seed", range(10))
def test_projection_satisfies_inequality_19(seed: int) -> None:
    rng = np.random.default_rng(seed)
    B, eps1, eps2 = 0.25, 0.05, 1e-3
    for _ in range(200):
        m = int(rng.integers(1, 50))
        x = rng.normal(size=m)
        x *= rng.uniform(0, B) / np.linalg.norm(x)  # a true value inside the bound
        x_hat = rng.normal(size=m)
        x_hat *= rng.uniform(0, B + eps1) / np.linalg.norm(x_hat)
        y = rng.normal(size=m) * rng.uniform(0.01, 100.0)
        P = smooth_projection(y, x_hat, B, eps1, eps2)
        assert (x - x_hat) @ P >= (x - x_hat) @ y - 1e-12 * (1 + abs((x - x_hat) @ y))


@pytest.mark.parametrize("seed", range(5))
def test_projection_points_inward_on_the_outer_sphere(seed: int) -> None:
    # Continuous-time invariance of ||x_hat|| <= B + eps1: d/dt ||x_hat||^2 <= 0 there.
    rng = np.random.default_rng(seed)
    B, eps1, eps2 = 0.25, 0.05, 1e-3
    for _ in range(200):
        x_hat = rng.normal(size=16)
        x_hat *= (B + eps1) / np.linalg.norm(x_hat)
        y = rng.normal(size=16) * rng.uniform(0.01, 1e3)
        assert x_hat @ smooth_projection(y, x_hat, B, eps1, eps2) <= 0.0


def test_projection_is_identity_inside_the_bound() -> None:
    y, x_hat = np.array([1.0, -2.0, 3.0]), np.array([0.1, 0.1, 0.1])
    np.testing.assert_array_equal(smooth_projection(y, x_hat, 0.25, 0.05, 1e-3), y)


@pytest.mark.parametrize("dt", [1e-3, 1.0 / 45.0, 0.1])
def test_adaptation_keeps_weights_inside_bound_under_adversarial_errors(dt: float) -> None:
    rng = np.random.default_rng(3)
    c = NNAdaptiveController()
    ac = c.config.adaptation
    x = VehicleState.at_rest(np.array([0.0, 0.0, -1.0]))
    for _k in range(400):
        # Huge, sign-flipping reference offsets drive e = beta z_p + z_v adversarially.
        r = ReferenceSample(p=rng.normal(size=3) * 50.0, v=rng.normal(size=3) * 50.0)
        c.step(x, r, dt)
        assert c.last.theta_norms.max() <= ac.theta_B + ac.theta_eps1 + 1e-12
        assert c.last.psi_norm <= ac.psi_B + ac.psi_eps1 + 1e-12
    assert np.isfinite(c.state.theta_hat_T).all()


@pytest.mark.parametrize("seed", range(5))
def test_fused_adaptive_update_equals_rowwise_projection(seed: int) -> None:
    rng = np.random.default_rng(seed)
    c = NNAdaptiveController()
    ac = c.config.adaptation
    # Start some rows beyond B so the projection is active there.
    c.state.theta_hat_T[:] = rng.normal(size=(3, 1024))
    c.state.theta_hat_T *= (np.array([0.2, 0.27, 0.29]) / np.linalg.norm(
        c.state.theta_hat_T, axis=1))[:, None]
    x, r = random_state(rng), random_reference(rng)
    th0 = c.state.theta_hat_T.copy()
    dt = 1e-3
    _, _, _, e, W, _ = c.bracket(x, r)
    Lam = np.outer(e, W) - ac.k1 * th0
    P, active = smooth_projection_rows(Lam, th0, ac.theta_B, ac.theta_eps1, ac.theta_eps2)
    expected = th0 + dt * ac.K_theta * P
    c.step(x, r, None)  # the update of this sample is pending ...
    np.testing.assert_array_equal(c.state.theta_hat_T, th0)
    c.step(x, r, dt)  # ... and integrated over dt at the next one
    assert active.tolist() == [False, True, True]
    np.testing.assert_allclose(c.state.theta_hat_T, expected, rtol=0, atol=1e-15)


def test_zero_weight_nn_equals_nn_off() -> None:
    rng = np.random.default_rng(7)
    nn = make_controller("nn", {})
    off = make_controller("nn_off", {})
    assert isinstance(nn, NNAdaptiveController) and isinstance(off, NNAdaptiveController)
    zero = nn.snapshot()
    for _ in range(20):
        x, r = random_state(rng), random_reference(rng)
        nn.restore(zero)  # weights frozen at zero
        a, b = nn.step(x, r, 0.01), off.step(x, r, 0.01)
        assert a.T == b.T
        np.testing.assert_array_equal(a.tau, b.tau)
    assert not off.state.theta_hat_T.any() and not off.state.psi_hat.any()


def test_nn_off_never_adapts() -> None:
    rng = np.random.default_rng(8)
    off = make_controller("nn_off", {})
    for _ in range(50):
        off.step(random_state(rng), random_reference(rng), 0.01)
    assert isinstance(off, NNAdaptiveController)
    assert off.state.steps == 0 and not off.state.theta_hat_T.any()


def test_table1_gains_give_the_papers_w1() -> None:
    w1 = float(np.linalg.eigvalsh(lyapunov_w1_matrix(NNGains())).min())
    assert w1 == pytest.approx(1.487, abs=5e-4)


@pytest.mark.parametrize(
    ("gains", "condition"),
    [
        ({"beta": 2.0}, "beta^2 < lambda_min(K_p)"),
        ({"K_v": [0.4, 2.5, 2.5]}, "K_v - beta I > 0"),
        ({"K_p": [0.3, 3.8, 3.8]}, "w1 > 1/2"),
    ],
)
def test_gains_breaking_a_stability_condition_are_refused(gains: dict[str, object],
                                                          condition: str) -> None:
    with pytest.raises(ConfigError) as err:
        from_mapping(NNControllerConfig, {"gains": gains}, source="test.yaml")
    assert condition in str(err.value)
    assert "test.yaml" in str(err.value)


@pytest.mark.parametrize(
    ("params", "fragment"),
    [
        ({"model": {"delta": 0.005}}, "model.delta"),
        ({"model": {"delta": 0.0}}, "singular"),
        ({"model": {"mass": 1}}, "write 1.0"),
        ({"gains": {"K_p": [3.8, 3.8]}}, "expected a list of 3"),
        ({"gains": {"Kp": [3.8, 3.8, 3.8]}}, "unknown parameter"),
        ({"network": {"n": 1023}}, "even"),
        ({"adaptation": {"theta_B": -1.0}}, "outside"),
        ({"adaptation": {"enabled": "yes"}}, "expected a bool"),
    ],
)
def test_bad_controller_parameters_are_refused_with_their_key(params: dict[str, object],
                                                               fragment: str) -> None:
    with pytest.raises(ConfigError) as err:
        from_mapping(NNControllerConfig, params, source="bad.yaml")
    assert fragment in str(err.value)


def test_snapshot_restore_round_trips_the_adaptive_state() -> None:
    rng = np.random.default_rng(9)
    c = NNAdaptiveController()
    for _ in range(10):
        c.step(random_state(rng), random_reference(rng), 1e-3)
    snap = c.snapshot()
    x, r = random_state(rng), random_reference(rng)
    a = c.step(x, r, 1e-3)
    c.restore(snap)
    b = c.step(x, r, 1e-3)
    assert a.T == b.T
    np.testing.assert_array_equal(a.tau, b.tau)
    with pytest.raises(ValueError, match="shape"):
        NNAdaptiveController(dataclasses.replace(
            NNControllerConfig(), network=dataclasses.replace(NNControllerConfig().network, n=8)
        )).restore(snap)
