"""The geometric multilayer-NN controller against Lee's law, closed forms and invariants."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from msg_bridge.interfaces import CONTROLLER_NODE, SIM_NODE
from quadnn_core.airframe import Airframe, AirframeParams
from quadnn_core.config import ConfigError, from_mapping
from quadnn_core.controllers.geometric_nn import (
    GeometricNNController,
    attitude_error,
    desired_attitude,
)
from quadnn_core.controllers.gnn_config import GNNControllerConfig, GNNGains, c2_limit
from quadnn_core.controllers.nn_config import VehicleModel
from quadnn_core.controllers.registry import gnn_config, make_controller, nn_config
from quadnn_core.metrics import tracking_metrics
from quadnn_core.sim import ExitStatus, SimConfig, simulate
from quadnn_core.so3 import E3, expm_so3, skew, vee
from quadnn_core.trajectories import Clelia, Hover
from quadnn_core.types import ReferenceSample, VehicleState
from quadnn_tools.cli import run_scenario
from quadnn_tools.params_files import (
    load_params_file,
    load_scenario,
    params_dir,
    resolve_run,
    scenario_names,
)


def gnn(**sections: dict[str, object]) -> GeometricNNController:
    return GeometricNNController(from_mapping(GNNControllerConfig, sections))


def random_state(rng: np.random.Generator) -> VehicleState:
    return VehicleState(p=rng.normal(size=3), v=rng.normal(size=3),
                        R=expm_so3(rng.normal(size=3) * 0.6), Omega=rng.normal(size=3) * 2.0)


def random_reference(rng: np.random.Generator) -> ReferenceSample:
    return ReferenceSample(
        p=rng.normal(size=3), v=rng.normal(size=3), a=rng.normal(size=3),
        j=rng.normal(size=3), s=rng.normal(size=3), yaw=float(rng.uniform(-3, 3)),
        yaw_rate=float(rng.normal()), yaw_acc=float(rng.normal()),
    )


def unit_literal(q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> tuple[np.ndarray, ...]:
    """u = q/|q| and derivatives in projection-matrix form: du = P dq/n, P = I - u u^T."""
    n = np.linalg.norm(q)
    u = q / n
    P = np.eye(3) - np.outer(u, u)
    du = P @ dq / n
    dn = u @ dq
    dP = -(np.outer(du, u) + np.outer(u, du))
    ddu = (P @ ddq + dP @ dq) / n - P @ dq * dn / n**2
    return u, du, ddu


def sigmoid_net(W: np.ndarray, V: np.ndarray, x: np.ndarray) -> np.ndarray:
    return np.asarray(W.T @ np.append(1.0 / (1.0 + np.exp(-(V.T @ x))), 1.0))


def literal_lee(c: GeometricNNController, x: VehicleState, r: ReferenceSample,
                k_Omega: np.ndarray | None = None) -> tuple[float, np.ndarray]:
    """Lee 2010's law with the networks' terms, transcribed with skew matrices (module doc).

    ``k_Omega``: a diagonal damping gain (3,) in place of the config's scalar.
    """
    cfg = c.config
    m, g = cfg.model.mass, cfg.model.gravity
    J = np.diag(cfg.model.inertia)
    k = cfg.gains
    R, Om = x.R, x.Omega
    Dx = sigmoid_net(c.state.W_f, c.state.V_f, np.concatenate([x.p - r.p, x.v - r.v, x.v, [1]]))
    DR = sigmoid_net(c.state.W_M, c.state.V_M, np.concatenate([R.reshape(-1), Om, [1.0]]))
    e_x, e_v = x.p - r.p, x.v - r.v
    A = -k.k_x * e_x - k.k_v * e_v - m * g * E3 + m * r.a - Dx
    f = -A @ R @ E3
    dev = g * E3 - f * R @ E3 / m + Dx / m - r.a
    dA = -k.k_x * e_v - k.k_v * dev + m * r.j
    df = -dA @ R @ E3 - A @ R @ skew(Om) @ E3
    ddev = -(df * R @ E3 + f * R @ skew(Om) @ E3) / m - r.j
    ddA = -k.k_x * dev - k.k_v * ddev + m * r.s
    b3, db3, ddb3 = unit_literal(-A, -dA, -ddA)
    cy, sy, w, wd = math.cos(r.yaw), math.sin(r.yaw), r.yaw_rate, r.yaw_acc
    h = np.array([cy, sy, 0.0])
    dh = w * np.array([-sy, cy, 0.0])
    ddh = wd * np.array([-sy, cy, 0.0]) - w * w * h
    C = skew(b3) @ h
    dC = skew(db3) @ h + skew(b3) @ dh
    ddC = skew(ddb3) @ h + 2 * skew(db3) @ dh + skew(b3) @ ddh
    b2, db2, ddb2 = unit_literal(C, dC, ddC)
    b1 = skew(b2) @ b3
    db1 = skew(db2) @ b3 + skew(b2) @ db3
    ddb1 = skew(ddb2) @ b3 + 2 * skew(db2) @ db3 + skew(b2) @ ddb3
    Rd = np.column_stack([b1, b2, b3])
    dRd = np.column_stack([db1, db2, db3])
    ddRd = np.column_stack([ddb1, ddb2, ddb3])
    Wd = vee(Rd.T @ dRd)
    dWd = vee(dRd.T @ dRd + Rd.T @ ddRd)  # d/dt of the skew matrix Rd^T dRd
    e_R = 0.5 * vee(Rd.T @ R - R.T @ Rd)
    e_W = Om - R.T @ Rd @ Wd
    K_W = np.diag(k_Omega) if k_Omega is not None else k.k_Omega * np.eye(3)
    M = (-k.k_R * e_R - K_W @ e_W + skew(Om) @ J @ Om
         - J @ (skew(Om) @ R.T @ Rd @ Wd - R.T @ Rd @ dWd) - DR)
    return float(f), M


@pytest.mark.parametrize("weights", ["zero", "random"])
@pytest.mark.parametrize("seed", range(10))
def test_frozen_networks_give_the_literal_lee_law(seed: int, weights: str) -> None:
    # given a controller whose weights are frozen (adaptation off), zero or random
    rng = np.random.default_rng(seed)
    c = gnn(adaptation={"enabled": False, "seed": seed})
    if weights == "random":
        for W in (c.state.W_f, c.state.W_M):
            W[:] = rng.normal(size=W.shape) * (0.05 if W is c.state.W_f else 1e-3)
    x, r = random_state(rng), random_reference(rng)
    # when it steps
    cmd = c.step(x, r, 1e-3)
    T, M = literal_lee(c, x, r)
    # then it is Lee's law (plus the networks' terms) to rounding
    assert abs(cmd.T - T) <= 1e-12 * (1.0 + abs(T))
    np.testing.assert_allclose(cmd.tau, M, rtol=0, atol=1e-12 * (1.0 + np.abs(M).max()))
    # and frozen weights do not move
    assert c.state.steps == 0


def board(D: np.ndarray, Om: np.ndarray, limit: float = 10.0) -> np.ndarray:
    """The flight board's torque, ``-D clip(Omega, +-limit)`` (sim ``airframe.board``)."""
    return -D * np.clip(Om, -limit, limit)


@pytest.mark.parametrize("weights", ["zero", "random"])
@pytest.mark.parametrize("seed", range(10))
def test_onboard_law_plus_board_torque_is_lee_with_k_omega_d_on_roll_and_pitch(
    seed: int, weights: str,
) -> None:
    # given the shipped board D = [0.098, 0.0952, 0] and the law with its damping on the board
    rng = np.random.default_rng(100 + seed)
    D = np.array(AirframeParams().board.rate_damping)
    kO = 0.02
    c = gnn(gains={"damping": "onboard", "board_damping": tuple(D), "k_R": 0.5,
                   "k_Omega": kO, "c1": 1.0}, adaptation={"enabled": False, "seed": seed})
    if weights == "random":
        for W in (c.state.W_f, c.state.W_M):
            W[:] = rng.normal(size=W.shape) * (0.05 if W is c.state.W_f else 1e-3)
    x, r = random_state(rng), random_reference(rng)
    assert np.abs(x.Omega).max() < 10.0  # inside the board's rate limit
    # when it steps
    cmd = c.step(x, r, 1e-3)
    # then the law plus the board torque is Lee's law with k_Omega = diag(D1, D2, k_Omega)
    T, M = literal_lee(c, x, r, k_Omega=np.array([D[0], D[1], kO]))
    assert abs(cmd.T - T) <= 1e-12 * (1.0 + abs(T))
    np.testing.assert_allclose(cmd.tau + board(D, x.Omega), M, rtol=0,
                               atol=1e-12 * (1.0 + np.abs(M).max()))
    # and the roll/pitch command carries no Omega damping: the law alone is Lee's with the
    # damping -D Omega removed (k_Omega = D left on the feed-forward R^T R_d Omega_d only)
    np.testing.assert_allclose(cmd.tau, M + D * x.Omega, rtol=0,
                               atol=1e-12 * (1.0 + np.abs(M).max()))
    assert c.config.gains.omega_gains() == (D[0], D[1], kO)


def test_onboard_damping_drops_only_the_board_axes_omega_term() -> None:
    # given the vehicle at the set point and at rest except a body rate
    def tau(damping: str, Om: tuple[float, float, float]) -> np.ndarray:
        c = gnn(gains={"damping": damping}, adaptation={"enabled": False})
        x = VehicleState(p=np.zeros(3), v=np.zeros(3), R=np.eye(3), Omega=np.array(Om))
        return c.step(x, ReferenceSample(p=np.zeros(3)), 0.0).tau

    k = GNNControllerConfig().gains.k_Omega
    Om = (0.3, -0.2, 0.5)
    # then (Omega_d = 0 here) "onboard" leaves out exactly -k_Omega Omega on roll and pitch,
    # and keeps the law's yaw damping (the board has none on yaw)
    np.testing.assert_allclose(tau("controller", Om) - tau("onboard", Om),
                               [-k * Om[0], -k * Om[1], 0.0], rtol=0, atol=1e-16)


def test_onboard_without_a_damping_board_and_c2_beyond_the_per_axis_limit_are_refused() -> None:
    with pytest.raises(ConfigError) as exc:
        GNNControllerConfig(gains=GNNGains(damping="onboard", board_damping=(0.0, 0.0, 0.0)))
    assert exc.value.key == "gains.board_damping"
    # c2 = 2 is fine for Lee's scalar k_Omega = 0.07 but not with k_Omega = 0.01 on yaw and
    # D ~ 0.1 on roll/pitch: c2 < 4 k_R k_min / (k_max^2 + 4 k_R l_max) = 0.79
    g = GNNGains(damping="onboard", k_Omega=0.01)
    assert c2_limit(g, VehicleModel()) == pytest.approx(
        4 * 0.21 * 0.01 / (0.098**2 + 4 * 0.21 * 1.3e-3))
    with pytest.raises(ConfigError) as exc:
        GNNControllerConfig(gains=g)
    assert exc.value.key == "gains.c2"
    GNNControllerConfig(gains=GNNGains(k_Omega=0.01, c2=0.5, damping="onboard"))


@pytest.mark.parametrize("enabled", [False, True])
@pytest.mark.parametrize("p_d", [(0.0, 0.0, -1.5), (1.3, -0.7, -2.2), (-4.0, 2.5, -0.3)])
def test_hover_equilibrium_is_exact(p_d: tuple[float, float, float], enabled: bool) -> None:
    c = gnn(adaptation={"enabled": enabled})
    m, g = c.config.model.mass, c.config.model.gravity
    x = VehicleState.at_rest(np.array(p_d))
    r = ReferenceSample(p=np.array(p_d))
    for _ in range(5):
        cmd = c.step(x, r, 1e-3)
        assert cmd.T == m * g
        assert np.all(cmd.tau == 0.0)
    assert not np.any(c.state.W_f) and not np.any(c.state.W_M)


@pytest.mark.parametrize("seed", range(10))
def test_attitude_error_function_properties(seed: int) -> None:
    rng = np.random.default_rng(seed)
    R_d = expm_so3(rng.normal(size=3))
    # zero at R = R_d, with a zero error vector
    psi0, e0 = attitude_error(R_d, R_d)
    assert abs(psi0) < 1e-15 and np.abs(e0).max() < 1e-15
    # Psi = 1 - cos(angle of R_d^T R), so positive away from R_d and in [0, 2]
    phi = rng.normal(size=3)
    phi *= rng.uniform(0.05, 3.0) / np.linalg.norm(phi)
    R = R_d @ expm_so3(phi)
    psi, e_R = attitude_error(R, R_d)
    assert psi == pytest.approx(1.0 - math.cos(np.linalg.norm(phi)), abs=1e-12)
    assert 0.0 < psi <= 2.0
    # e_R is the derivative of Psi along R exp(eps hat(eta))
    eta, h = rng.normal(size=3), 1e-6
    dpsi = (attitude_error(R @ expm_so3(h * eta), R_d)[0]
            - attitude_error(R @ expm_so3(-h * eta), R_d)[0]) / (2 * h)
    assert dpsi == pytest.approx(e_R @ eta, abs=1e-9)


def yawed_clelia_force(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float,
                                           float]:
    """A(t) = -m g e3 + m a_d + an offset, its derivatives, and a yaw(t) with derivatives."""
    m, g = 0.247, 9.81
    r = Clelia().sample(t)
    om = np.array([0.9, 1.7, 2.3])
    amp = np.array([0.3, -0.2, 0.4])
    off, doff, ddoff = amp * np.sin(om * t), amp * om * np.cos(om * t), -amp * om**2 * np.sin(
        om * t)
    A = -m * g * E3 + m * r.a + off
    return (A, m * r.j + doff, m * r.s + ddoff, 0.4 * math.sin(0.7 * t),
            0.28 * math.cos(0.7 * t), -0.196 * math.sin(0.7 * t))


@pytest.mark.parametrize("t", [0.0, 3.1, 7.7, 12.4, 25.0])
def test_desired_attitude_rates_match_finite_differences(t: float) -> None:
    h = 1e-4

    def at(s: float):  # type: ignore[no-untyped-def]
        return desired_attitude(*yawed_clelia_force(s))

    d, dp, dm = at(t), at(t + h), at(t - h)
    np.testing.assert_allclose(d.R_d.T @ d.R_d, np.eye(3), atol=1e-14)
    assert np.linalg.det(d.R_d) == pytest.approx(1.0, abs=1e-14)
    A, _, _, yaw, _, _ = yawed_clelia_force(t)
    np.testing.assert_allclose(d.R_d[:, 2], -A / np.linalg.norm(A), atol=1e-15)
    assert d.R_d[:, 1] @ np.array([math.cos(yaw), math.sin(yaw), 0.0]) == pytest.approx(0.0,
                                                                                      abs=1e-15)
    Omega_fd = vee(d.R_d.T @ (dp.R_d - dm.R_d) / (2 * h))
    # central differences at h = 1e-4 are good to ~h^2 |d^3/dt^3| ~ 1e-9 here
    np.testing.assert_allclose(d.Omega_d, Omega_fd, atol=1e-8)
    np.testing.assert_allclose(d.Omega_d_dot, (dp.Omega_d - dm.Omega_d) / (2 * h), atol=5e-8)


@pytest.mark.parametrize("t", [1.0, 9.0, 21.5])
def test_controller_rates_on_perfect_tracking_match_finite_differences_along_clelia(
    t: float,
) -> None:
    # given the vehicle exactly on the Clelia reference with R = R_d, Omega = Omega_d
    c = gnn(adaptation={"enabled": False})
    m, g = c.config.model.mass, c.config.model.gravity
    traj = Clelia()

    def on_track(s: float) -> tuple[VehicleState, ReferenceSample]:
        r = traj.sample(s)
        d = desired_attitude(-m * g * E3 + m * r.a, m * r.j, m * r.s)
        return VehicleState(r.p, r.v, d.R_d, d.Omega_d), r

    h = 1e-4
    out = []
    for s in (t - h, t, t + h):
        c.step(*on_track(s), 0.0)
        out.append((c.last.R_d.copy(), c.last.Omega_d.copy(), c.last.Omega_d_dot.copy(),
                    c.last.e_R.copy(), c.last.e_Omega.copy()))
    (Rm, Wm, _, _, _), (R0, W0, dW0, eR, eW), (Rp, Wp, _, _, _) = out
    # then the errors vanish, and the closed-form rates are the derivatives of R_d(t)
    assert np.abs(eR).max() < 1e-12 and np.abs(eW).max() < 1e-12
    np.testing.assert_allclose(W0, vee(R0.T @ (Rp - Rm) / (2 * h)), atol=1e-9)
    np.testing.assert_allclose(dW0, (Wp - Wm) / (2 * h), atol=1e-9)


@pytest.mark.parametrize("dt", [1e-3, 2e-2])
def test_projection_keeps_weights_inside_bound(dt: float) -> None:
    # given small bounds, fast weight laws and persistent large errors
    c = gnn(force_network={"W_bound": 0.2, "V_bound": 2.0, "gamma_W": 50.0, "gamma_V": 50.0},
            moment_network={"W_bound": 0.01, "V_bound": 2.0, "gamma_W": 5.0, "gamma_V": 5e3})
    ac = c.config.adaptation
    rng = np.random.default_rng(3)
    lim = 1.0 + ac.proj_margin
    peak = np.zeros(4)
    for k in range(3000):
        x = VehicleState(p=np.array([3.0, -2.0, 1.0]) + rng.normal(size=3),
                         v=rng.normal(size=3) * 3.0, R=expm_so3(rng.normal(size=3)),
                         Omega=rng.normal(size=3) * 5.0)
        c.step(x, ReferenceSample(p=np.zeros(3) if k % 500 < 400 else np.full(3, -6.0)), dt)
        norms = [np.linalg.norm(getattr(c.state, n)) for n in ("W_f", "V_f", "W_M", "V_M")]
        peak = np.maximum(peak, norms)
    bounds = np.array([0.2, 2.0, 0.01, 2.0])
    # then every matrix stays within B (1 + margin), and the bounds were actually reached
    assert np.all(peak <= bounds * lim * (1 + 1e-12))
    assert np.all(peak > bounds)


def quiet_wind(p: AirframeParams) -> AirframeParams:
    return dataclasses.replace(p, wind=dataclasses.replace(p.wind, enabled=False))


# Measured (aero on, wind off, 30 s, t >= 15 s): plain Lee 5.97 cm, gnn 1.95 cm.
@pytest.mark.parametrize(("enabled", "bound"), [(True, 0.025), (False, 0.065)])
def test_clelia_with_aero_tracks_within_measured_bound(enabled: bool, bound: float) -> None:
    log = simulate(Airframe(quiet_wind(AirframeParams())), gnn(adaptation={"enabled": enabled}),
                   Clelia(), SimConfig(duration=30.0), np.random.default_rng(0))
    m = tracking_metrics(log.t, log.p, log.p_d, ss_start=15.0)
    assert log.status is ExitStatus.COMPLETED
    assert m["ss_mean_err_m"] < bound


# Measured: |p - p_d| = 8.8 cm at 5 s, 3.3 mm at 15 s, 0.75 mm at 20 s; the last mode decays
# at about c1 = 0.5 1/s, the NN's integral-like action on e_v + c1 e_x.
def test_hover_with_aero_converges_to_the_set_point() -> None:
    target = np.array([0.0, 0.0, -1.5])
    cfg = SimConfig(duration=25.0, initial_position=(0.5, -0.5, -1.0))
    log = simulate(Airframe(quiet_wind(AirframeParams())), gnn(), Hover(target), cfg,
                   np.random.default_rng(0))
    assert log.status is ExitStatus.COMPLETED
    err = np.linalg.norm(log.p - target, axis=1)
    assert err[-1] < 5e-4
    assert err[log.t >= 20.0].max() < 1e-3
    assert np.linalg.norm(log.v[-1]) < 5e-4


def test_reset_and_restore_replay_the_same_commands() -> None:
    rng = np.random.default_rng(7)
    xs = [(random_state(rng), random_reference(rng)) for _ in range(20)]
    a, b = gnn(), gnn()
    np.testing.assert_array_equal(a.state.V_f, b.state.V_f)  # V(0) from the seed only
    assert not np.array_equal(a.state.V_f, gnn(adaptation={"seed": 1}).state.V_f)
    first = [a.step(x, r, 1e-2) for x, r in xs[:10]]
    snap = a.snapshot()
    later = [a.step(x, r, 1e-2).tau for x, r in xs[10:]]
    a.restore(snap)
    np.testing.assert_array_equal([a.step(x, r, 1e-2).tau for x, r in xs[10:]], later)
    a.reset()
    np.testing.assert_array_equal([a.step(x, r, 1e-2).tau for x, r in xs[:10]],
                                  [cmd.tau for cmd in first])
    with pytest.raises(ValueError, match="W_f"):
        a.restore(dataclasses.replace(snap, W_f=np.zeros((3, 3))))


def test_diagnostics_report_the_force_estimate_per_unit_mass() -> None:
    c = gnn()
    c.state.W_f[:] = np.random.default_rng(0).normal(size=c.state.W_f.shape) * 0.1
    rng = np.random.default_rng(1)
    c.step(random_state(rng), random_reference(rng), 0.0)
    np.testing.assert_allclose(c.last.d_hat * c.config.model.mass, c.last.Delta_hat_x)
    assert c.last.theta_norms[0] == pytest.approx(np.linalg.norm(c.state.W_f))
    assert c.last.theta_norms[2] == 0.0 and c.last.psi_norm == 0.0


@pytest.mark.parametrize(("section", "key", "value"), [
    ("gains", "c1", 2.5), ("gains", "c2", 9.5), ("gains", "k_x", -1.0),
    ("force_network", "V_init_norm", 4.0), ("moment_network", "W_bound", 0.0),
])
def test_registry_refuses_bad_gains_naming_the_key(section: str, key: str,
                                                   value: float) -> None:
    params = load_params_file(params_dir() / "controller.yaml", CONTROLLER_NODE)
    params["gnn"] = {section: {key: value}}
    with pytest.raises(ConfigError) as exc:
        make_controller("gnn", params, source="test.yaml")
    assert exc.value.key == f"gnn.{section}.{key}"


def test_shipped_params_build_gnn_with_the_declared_defaults_and_nn_ignores_them() -> None:
    params = load_params_file(params_dir() / "controller.yaml", CONTROLLER_NODE)
    c = make_controller("gnn", params)
    assert isinstance(c, GeometricNNController) and c.name == "gnn"
    # the dataclass defaults (Lee's gains) except the experimental-path gains (gnn_config doc)
    d = GNNControllerConfig()
    assert c.config == dataclasses.replace(d, gains=dataclasses.replace(
        d.gains, k_R=0.5, k_Omega=0.02, c1=1.0, damping="onboard"))
    assert make_controller("nn", params).name == "nn"


def test_shipped_board_damping_is_the_sim_boards() -> None:
    params = load_params_file(params_dir() / "controller.yaml", CONTROLLER_NODE)
    sim = load_params_file(params_dir() / "sim.yaml", SIM_NODE)
    gains = gnn_config(params).gains
    assert gains.board_damping == tuple(sim["airframe"]["board"]["rate_damping"])
    assert gains.board_damping == AirframeParams().board.rate_damping


@pytest.mark.parametrize("scenario", scenario_names())
def test_every_scenario_puts_gnn_damping_where_the_board_is(scenario: str) -> None:
    # given a shipped scenario resolved over the params files
    run = resolve_run(load_scenario(scenario))
    g = gnn_config(run.controller_params).gains
    nn_damping = nn_config(run.controller_params).gains.damping
    # then gnn damps on the board iff the vehicle has one (and nn does the same), with its D
    assert g.damping == nn_damping == ("onboard" if run.airframe.board.enabled else
                                       "controller")
    if g.damping == "onboard":
        assert g.board_damping == run.airframe.board.rate_damping
    else:  # the ideal path flies Lee's gains (design.md s. 6) (the dataclass defaults)
        assert g == GNNGains()


# Measured (seed 0, 30 s, t >= 15 s): mean 2.22 cm, max 3.01 cm, a rotor clipped in 0.07 % of
# the updates (nn on the same run: 1.65 / 2.81 cm). Lee's gains with damping "controller"
# diverge at about 13 s; with "onboard" they fly (2.95 cm) but clip rotors ~17 % of the time.
def test_clelia_mass_experimental_path_flies_within_measured_bound() -> None:
    log, run = run_scenario("clelia_mass", "gnn", 0, duration=30.0)
    assert run.sim.control_rate == 45.0 and run.airframe.board.enabled
    assert log.status is ExitStatus.COMPLETED
    m = tracking_metrics(log.t, log.p, log.p_d, ss_start=15.0)
    assert m["ss_mean_err_m"] < 0.03
    assert m["max_err_m"] < 0.045
    assert log.saturated.mean() < 0.01
