"""Geometric SE(3) tracking with multilayer neural networks (docs/design.md section 6).

Lee, Leok & McClamroch, "Geometric tracking control of a quadrotor UAV on SE(3)", CDC 2010,
with the one-hidden-layer sigmoid networks and Lewis-type weight laws of Bisheban & Lee,
"Geometric Adaptive Control With Neural Networks for a Quadrotor in Wind Fields", IEEE TCST
2021. Lee's paper uses the same frames as :mod:`quadnn_core` (inertial z down, ``e3`` down,
thrust ``-f R e3``), so the law maps over directly with ``f = T``.

Model assumed by the law (``Delta_x`` N in NED, ``Delta_R`` N m in FRD, both unknown)::

    m dv/dt = m g e3 - T R e3 + Delta_x,      J dOmega/dt = tau - Omega x J Omega + Delta_R

The law, at each sample::

    e_x = p - p_d,  e_v = v - v_d
    A   = -k_x e_x - k_v e_v - m g e3 + m a_d - Delta_hat_x           (Delta_hat_x: force NN)
    b3d = -A / |A|,  b1d = [cos yaw_d, sin yaw_d, 0],  b2d = b3d x b1d / |b3d x b1d|
    R_d = [b2d x b3d, b2d, b3d],  Omega_d = (R_d^T dR_d/dt)^v,  Omegadot_d = d/dt Omega_d
    T   = -A . R e3
    e_R = (R_d^T R - R^T R_d)^v / 2,  e_Omega = Omega - R^T R_d Omega_d
    tau = -k_R e_R - k_Omega e_Omega + Omega x J Omega
          - J (hat(Omega) R^T R_d Omega_d - R^T R_d Omegadot_d) - Delta_hat_R  (moment NN)

With ``gains.damping = "onboard"`` the vehicle's flight board adds ``-D Omega`` (gyro, 1 kHz)
to the held command, so on each axis with ``D_i > 0`` (roll, pitch) the law sends
``-k_Omega e_Omega`` with ``k_Omega = D_i`` minus the board's part, i.e. ``+D_i (R^T R_d
Omega_d)_i`` and no ``Omega_i`` term: law plus board is Lee's law with ``k_Omega = diag(D_1,
D_2, k_Omega)`` (:meth:`~quadnn_core.controllers.gnn_config.GNNGains.omega_gains`).

Desired-attitude derivatives (closed form, :func:`desired_attitude`): ``dA/dt`` and
``d^2A/dt^2`` use the reference jerk and snap and the model above for the vehicle's
acceleration and jerk::

    de_v/dt   = (m g e3 - T R e3 + Delta_hat_x) / m - a_d
    dA/dt     = -k_x e_v - k_v de_v/dt + m j_d
    dT/dt     = -dA/dt . R e3 - A . R hat(Omega) e3
    d2e_v/dt2 = -(dT/dt R e3 + T R hat(Omega) e3) / m - j_d
    d2A/dt2   = -k_x de_v/dt - k_v d2e_v/dt2 + m s_d

The derivatives of the network output are neglected there (the time derivative of
``Delta_hat_x`` is taken as zero): Bisheban & Lee give no method for them (docs/design.md 6).
The derivatives of the unit vectors ``b3d``, ``b2d`` and of ``b1c = b2d x b3d`` follow by the
quotient and product rules, and ``Omegadot_d = (R_d^T d2R_d/dt2 - hat(Omega_d)^2)^v``.

Networks (Lewis-type, output ``W^T [sigma(V^T x_bar); 1]``, ``sigma`` the logistic function):
force input ``x_bar = [e_x, e_v, v, 1]``, moment input ``x_bar = [R (row-major), Omega, 1]``.
Weight laws, with ``e = e_v + c1 e_x`` (force) or ``e = e_Omega + c2 e_R`` (moment) and
``sigma'`` the Jacobian of ``[sigma; 1]``::

    dW/dt = gamma_W Proj((sigma - sigma' V^T x_bar) e^T)
    dV/dt = gamma_V Proj(x_bar e^T W^T sigma')

``Proj`` is :func:`~quadnn_core.controllers.projection.smooth_projection` on the vectorised
matrix with bound ``B`` (``W_bound`` or ``V_bound``) and boundary layer ``proj_margin B``.

Discretisation (the contract of :mod:`quadnn_core.controllers.base`): the weight-law update of the
previous sample is integrated over ``dt`` by explicit Euler, followed by a radial guard that
rescales a matrix whose Frobenius norm exceeds ``B (1 + proj_margin)`` back onto that sphere (as in
:mod:`~quadnn_core.controllers.nn_adaptive`); guard activations are counted; the command is then
computed from the new weights. ``T`` is not clipped (the airframe's allocation clips rotor
thrusts). Written on Python floats where the algebra is 3-vectors: numpy's per-call overhead
dominates at that size and this runs at 1 kHz.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from quadnn_core.controllers.base import Diagnostics
from quadnn_core.controllers.gnn_config import (
    ForceNetworkConfig,
    GNNControllerConfig,
    MomentNetworkConfig,
)
from quadnn_core.controllers.nn_config import VehicleModel
from quadnn_core.controllers.projection import smooth_projection
from quadnn_core.types import Command, ReferenceSample, VehicleState

FloatArray = NDArray[np.float64]
Vec3 = tuple[float, float, float]

FORCE_INPUTS = 10  # [e_x, e_v, v, 1]
MOMENT_INPUTS = 13  # [R row-major, Omega, 1]
_SINGULAR_NORM = 1e-9


def _vec3(a: FloatArray) -> Vec3:
    x, y, z = (float(c) for c in np.asarray(a, dtype=np.float64).reshape(3))
    return x, y, z


def _dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _unit_derivatives(q: Vec3, q1: Vec3, q2: Vec3) -> tuple[Vec3, Vec3, Vec3]:
    """``u = q/|q|`` and its 1st and 2nd time derivatives from those of ``q``.

    ``du = q1/n - q (q.q1)/n^3``,
    ``d2u = q2/n - 2 q1 (q.q1)/n^3 - q (q1.q1 + q.q2)/n^3 + 3 q (q.q1)^2/n^5``.
    """
    n = math.sqrt(_dot(q, q))
    if n <= _SINGULAR_NORM:
        raise ValueError(f"unit vector of a near-zero vector (|q| = {n:.3g})")
    qq1 = _dot(q, q1)
    c = _dot(q1, q1) + _dot(q, q2)
    i1, i3 = 1.0 / n, 1.0 / (n * n * n)
    a = -qq1 * i3
    b = -c * i3 + 3.0 * qq1 * qq1 * i3 / (n * n)
    u = (q[0] * i1, q[1] * i1, q[2] * i1)
    u1 = (q1[0] * i1 + a * q[0], q1[1] * i1 + a * q[1], q1[2] * i1 + a * q[2])
    u2 = (
        q2[0] * i1 + 2.0 * a * q1[0] + b * q[0],
        q2[1] * i1 + 2.0 * a * q1[1] + b * q[1],
        q2[2] * i1 + 2.0 * a * q1[2] + b * q[2],
    )
    return u, u1, u2


def _desired_attitude(
    A: Vec3, A1: Vec3, A2: Vec3, yaw: float, yaw_rate: float, yaw_acc: float
) -> tuple[Vec3, Vec3, Vec3, Vec3, Vec3]:
    """Columns ``b1c, b2d, b3d`` of ``R_d``, ``Omega_d`` and ``Omegadot_d`` (floats)."""
    # b3d = -A / |A|
    b3, b3_1, b3_2 = _unit_derivatives(
        (-A[0], -A[1], -A[2]), (-A1[0], -A1[1], -A1[2]), (-A2[0], -A2[1], -A2[2])
    )
    # cos(inf) raises; a non-finite heading makes b1d (and so the command) NaN, like any other
    # non-finite input, for the guarded path to replace
    cy, sy = (math.cos(yaw), math.sin(yaw)) if math.isfinite(yaw) else (math.nan, math.nan)
    h = (cy, sy, 0.0)
    h1 = (-sy * yaw_rate, cy * yaw_rate, 0.0)
    yr2 = yaw_rate * yaw_rate
    h2 = (-sy * yaw_acc - cy * yr2, cy * yaw_acc - sy * yr2, 0.0)
    # b2d = b3d x b1d / |b3d x b1d|
    C = _cross(b3, h)
    x1a, x1b = _cross(b3_1, h), _cross(b3, h1)
    C1 = (x1a[0] + x1b[0], x1a[1] + x1b[1], x1a[2] + x1b[2])
    x2a, x2b, x2c = _cross(b3_2, h), _cross(b3_1, h1), _cross(b3, h2)
    C2 = (x2a[0] + 2.0 * x2b[0] + x2c[0], x2a[1] + 2.0 * x2b[1] + x2c[1],
          x2a[2] + 2.0 * x2b[2] + x2c[2])
    try:
        b2, b2_1, b2_2 = _unit_derivatives(C, C1, C2)
    except ValueError:
        raise ValueError("desired attitude undefined: b3d is parallel to b1d "
                         "(Lee 2010's singular set)") from None
    # b1c = b2d x b3d
    b1 = _cross(b2, b3)
    y1a, y1b = _cross(b2_1, b3), _cross(b2, b3_1)
    b1_1 = (y1a[0] + y1b[0], y1a[1] + y1b[1], y1a[2] + y1b[2])
    y2a, y2b, y2c = _cross(b2_2, b3), _cross(b2_1, b3_1), _cross(b2, b3_2)
    b1_2 = (y2a[0] + 2.0 * y2b[0] + y2c[0], y2a[1] + 2.0 * y2b[1] + y2c[1],
            y2a[2] + 2.0 * y2b[2] + y2c[2])
    # Omega_d = (R_d^T dR_d)^v: (R_d^T dR_d)_ij = b_i . db_j
    w1, w2, w3 = _dot(b3, b2_1), _dot(b1, b3_1), _dot(b2, b1_1)
    # Omegadot_d = (R_d^T d2R_d - hat(Omega_d)^2)^v;  hat(w)^2 = w w^T - |w|^2 I
    wd = (_dot(b3, b2_2) - w2 * w3, _dot(b1, b3_2) - w1 * w3, _dot(b2, b1_2) - w1 * w2)
    return b1, b2, b3, (w1, w2, w3), wd


@dataclass(frozen=True)
class DesiredAttitude:
    """Lee's desired attitude and its body-frame rates.

    Attributes
    ----------
    R_d : (3, 3) desired rotation body (FRD) -> NED, columns ``[b2d x b3d, b2d, b3d]``.
    Omega_d : (3,) ``(R_d^T dR_d/dt)^v``, rad/s (desired body frame).
    Omega_d_dot : (3,) its time derivative, rad/s^2.
    """

    R_d: FloatArray
    Omega_d: FloatArray
    Omega_d_dot: FloatArray


def desired_attitude(
    A: FloatArray, A_dot: FloatArray, A_ddot: FloatArray,
    yaw: float = 0.0, yaw_rate: float = 0.0, yaw_acc: float = 0.0,
) -> DesiredAttitude:
    """``R_d``, ``Omega_d``, ``Omegadot_d`` from ``A`` (N, NED) and its derivatives.

    Parameters
    ----------
    A, A_dot, A_ddot : (3,) the desired force vector ``A`` (``b3d = -A/|A|``), N, and its
        1st and 2nd time derivatives, N/s and N/s^2.
    yaw, yaw_rate, yaw_acc : desired heading about NED z (``b1d = [cos, sin, 0]``), rad and
        its derivatives.

    Raises
    ------
    ValueError
        On Lee's singular set: ``A = 0`` or ``b3d`` parallel to ``b1d``.
    """
    b1, b2, b3, w, wd = _desired_attitude(
        _vec3(A), _vec3(A_dot), _vec3(A_ddot), float(yaw), float(yaw_rate), float(yaw_acc),
    )
    return DesiredAttitude(np.column_stack((b1, b2, b3)), np.array(w), np.array(wd))


def attitude_error(R: FloatArray, R_d: FloatArray) -> tuple[float, FloatArray]:
    """Lee's attitude error function and vector.

    ``Psi = tr(I - R_d^T R) / 2`` (in ``[0, 2]``, zero iff ``R = R_d``) and
    ``e_R = (R_d^T R - R^T R_d)^v / 2``, the derivative of ``Psi`` along ``R exp(eps hat(eta))``:
    ``dPsi = e_R . eta``. ``R, R_d``: (3, 3) body -> NED.
    """
    Q = R_d.T @ R
    e_R = 0.5 * np.array([Q[2, 1] - Q[1, 2], Q[0, 2] - Q[2, 0], Q[1, 0] - Q[0, 1]])
    return 0.5 * (3.0 - float(np.trace(Q))), e_R


@dataclass
class GNNAdaptiveState:
    """Network weights (explicit adaptive state) and counters.

    Attributes
    ----------
    W_f : (L_f + 1, 3) force output weights, N (last row: bias).
    V_f : (10, L_f) force input weights (SI units of the inputs).
    W_M : (L_M + 1, 3) moment output weights, N m.
    V_M : (13, L_M) moment input weights.
    guard_clips : radial-guard activations; steps : adaptation steps taken.
    """

    W_f: FloatArray
    V_f: FloatArray
    W_M: FloatArray
    V_M: FloatArray
    guard_clips: int = 0
    steps: int = 0
    #: The update the last sample left: ``(x_bar, z, sigma, e)`` of the force and the moment
    #: network (arrays never written in place); None: nothing pending.
    pending: tuple[FloatArray, ...] | None = None

    def copy(self) -> GNNAdaptiveState:
        """Independent deep copy."""
        return GNNAdaptiveState(self.W_f.copy(), self.V_f.copy(), self.W_M.copy(),
                                self.V_M.copy(), self.guard_clips, self.steps, self.pending)


def _z3() -> FloatArray:
    return np.zeros(3)


@dataclass
class GNNDiagnostics:
    """What the last :meth:`GeometricNNController.step` computed (NED / FRD, SI).

    ``d_hat`` is the force network's output over the nominal mass (m/s^2, NED), comparable to
    the simulator's lumped disturbance; ``z_p`` is ``e_x``; ``theta_norms`` is
    ``[|W_f|_F, |W_M|_F, 0]``; ``psi_norm`` is 0 (no such estimate here).
    """

    z_p: FloatArray = field(default_factory=_z3)
    e_v: FloatArray = field(default_factory=_z3)
    e_R: FloatArray = field(default_factory=_z3)
    e_Omega: FloatArray = field(default_factory=_z3)
    d_hat: FloatArray = field(default_factory=_z3)
    Delta_hat_x: FloatArray = field(default_factory=_z3)
    Delta_hat_R: FloatArray = field(default_factory=_z3)
    R_d: FloatArray = field(default_factory=lambda: np.eye(3))
    Omega_d: FloatArray = field(default_factory=_z3)
    Omega_d_dot: FloatArray = field(default_factory=_z3)
    theta_norms: FloatArray = field(default_factory=_z3)
    V_norms: FloatArray = field(default_factory=lambda: np.zeros(2))
    psi_norm: float = 0.0
    projection_active: bool = False


def _sigmoid(z: FloatArray) -> FloatArray:
    return np.asarray(1.0 / (1.0 + np.exp(-z)), dtype=np.float64)


class GeometricNNController:
    """Lee's geometric SE(3) controller with Bisheban & Lee's force and moment networks.

    ``adaptation.enabled = False`` freezes the weights at their initial value (``W = 0``):
    plain Lee control. See the module docstring for the law and its discretisation.

    Parameters
    ----------
    config : gains, nominal model, networks and adaptation settings. ``V(0)`` of both networks
        is drawn here from ``numpy.random.default_rng(config.adaptation.seed)`` (force first),
        each scaled to Frobenius norm ``V_init_norm``; :meth:`reset` returns to that draw.
    """

    name = "gnn"

    def __init__(self, config: GNNControllerConfig | None = None) -> None:
        self.config = config if config is not None else GNNControllerConfig()
        cfg = self.config
        self._m, self._g = cfg.model.mass, cfg.model.gravity
        self._J: Vec3 = tuple(float(j) for j in cfg.model.inertia)  # type: ignore[assignment]
        self._kO: Vec3 = cfg.gains.omega_gains()
        self._board: Vec3 = cfg.gains.board_part()
        rng = np.random.default_rng(cfg.adaptation.seed)
        self._V_f0 = self._draw(rng, FORCE_INPUTS, cfg.force_network.hidden,
                                cfg.force_network.V_init_norm)
        self._V_M0 = self._draw(rng, MOMENT_INPUTS, cfg.moment_network.hidden,
                                cfg.moment_network.V_init_norm)
        self.state = self.initial_state()
        self.last = GNNDiagnostics()

    @staticmethod
    def _draw(rng: np.random.Generator, n_in: int, hidden: int, norm: float) -> FloatArray:
        V = rng.standard_normal((n_in, hidden))
        return np.asarray(V * (norm / float(np.linalg.norm(V))), dtype=np.float64)

    def initial_state(self) -> GNNAdaptiveState:
        """``W = 0`` and the seeded ``V(0)`` for both networks."""
        cfg = self.config
        return GNNAdaptiveState(
            np.zeros((cfg.force_network.hidden + 1, 3)), self._V_f0.copy(),
            np.zeros((cfg.moment_network.hidden + 1, 3)), self._V_M0.copy(),
        )

    # -- Controller protocol -------------------------------------------------------------------
    def reset(self) -> None:
        """Return the weights to :meth:`initial_state`."""
        self.state = self.initial_state()

    def snapshot(self) -> GNNAdaptiveState:
        """Deep copy of the adaptive state."""
        return self.state.copy()

    def restore(self, snapshot: GNNAdaptiveState) -> None:
        """Set the adaptive state from a snapshot (copied); shapes must match the config."""
        ref = self.initial_state()
        for name in ("W_f", "V_f", "W_M", "V_M"):
            got, want = getattr(snapshot, name).shape, getattr(ref, name).shape
            if got != want:
                raise ValueError(f"snapshot {name} has shape {got}, expected {want}")
        self.state = snapshot.copy()

    # -- networks ------------------------------------------------------------------------------
    @staticmethod
    def network(W: FloatArray, V: FloatArray, x_bar: FloatArray) -> tuple[
        FloatArray, FloatArray, FloatArray
    ]:
        """Output ``W^T [sigma(V^T x_bar); 1]`` (3,), with the hidden pre-activation and
        activation ``z = V^T x_bar``, ``s = sigma(z)`` (L,)."""
        z = x_bar @ V
        s = _sigmoid(z)
        L = V.shape[1]
        return np.asarray(s @ W[:L] + W[L]), z, s

    @staticmethod
    def force_input(state: VehicleState, reference: ReferenceSample) -> FloatArray:
        """``x_bar = [e_x, e_v, v, 1]`` (10,), m, m/s, m/s."""
        return np.concatenate((state.p - reference.p, state.v - reference.v, state.v, (1.0,)))

    @staticmethod
    def moment_input(state: VehicleState) -> FloatArray:
        """``x_bar = [R (row-major), Omega, 1]`` (13,)."""
        return np.concatenate((state.R.ravel(), state.Omega, (1.0,)))

    # -- the law -------------------------------------------------------------------------------
    @property
    def model(self) -> VehicleModel:
        return self.config.model

    @property
    def board_damping(self) -> Vec3:
        return self._board

    def diagnostics(self) -> Diagnostics:
        last, cfg = self.last, self.config
        return Diagnostics(last.d_hat, last.z_p, last.theta_norms,
                           (cfg.force_network.W_bound, cfg.moment_network.W_bound, 0.0),
                           0.0, 0.0, last.projection_active)

    def discard_pending(self) -> None:
        self.state.pending = None

    def _integrate(self, dt: float | None) -> bool:
        """The pending update over ``dt`` s (eqs. of the module docstring); True if a
        projection acted."""
        ad, cfg = self.state, self.config
        pending, ad.pending = ad.pending, None
        if pending is None or dt is None or not 0.0 < dt < math.inf:
            return False
        x_f, z_f, s_f, e_f, x_M, z_M, s_M, e_M = pending
        a_f = self._adapt_network(ad.W_f, ad.V_f, cfg.force_network, x_f, z_f, s_f, e_f, dt)
        a_M = self._adapt_network(ad.W_M, ad.V_M, cfg.moment_network, x_M, z_M, s_M, e_M, dt)
        ad.steps += 1
        return a_f or a_M

    def step(self, state: VehicleState, reference: ReferenceSample,
             dt: float | None) -> Command:
        """Integrate the pending update over ``dt`` s (None: not), then thrust (N) and body
        torque (N m, FRD) for this sample (:mod:`quadnn_core.controllers.base`).

        Raises
        ------
        ValueError
            On Lee's singular set (``A = 0`` or ``b3d`` parallel to ``b1d``).
        """
        cfg = self.config
        gn = cfg.gains
        m, g = self._m, self._g
        j1, j2, j3 = self._J
        active = self._integrate(dt)
        ad = self.state
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = state.R.tolist()
        vx, vy, vz = state.v.tolist()
        o0, o1, o2 = state.Omega.tolist()
        ex = (state.p - reference.p).tolist()
        ev = [vx - float(reference.v[0]), vy - float(reference.v[1]), vz - float(reference.v[2])]
        a_d, j_d, s_d = reference.a.tolist(), reference.j.tolist(), reference.s.tolist()

        x_f = np.array([*ex, *ev, vx, vy, vz, 1.0])
        Dx, z_f, s_f = self.network(ad.W_f, ad.V_f, x_f)
        x_M = np.array([r00, r01, r02, r10, r11, r12, r20, r21, r22, o0, o1, o2, 1.0])
        DR, z_M, s_M = self.network(ad.W_M, ad.V_M, x_M)
        dx0, dx1, dx2 = Dx.tolist()
        kx, kv = gn.k_x, gn.k_v
        mg = m * g
        # A = -k_x e_x - k_v e_v - m g e3 + m a_d - Delta_hat_x
        A = (-kx * ex[0] - kv * ev[0] + m * a_d[0] - dx0,
             -kx * ex[1] - kv * ev[1] + m * a_d[1] - dx1,
             -kx * ex[2] - kv * ev[2] - mg + m * a_d[2] - dx2)
        n3 = (r02, r12, r22)  # R e3
        n3_1 = (o1 * r00 - o0 * r01, o1 * r10 - o0 * r11, o1 * r20 - o0 * r21)  # R hat(Omega) e3
        T = -_dot(A, n3)
        # model acceleration and jerk (network derivatives neglected; module docstring)
        ev1 = ((-T * n3[0] + dx0) / m - a_d[0], (-T * n3[1] + dx1) / m - a_d[1],
               (mg - T * n3[2] + dx2) / m - a_d[2])
        A1 = (-kx * ev[0] - kv * ev1[0] + m * j_d[0], -kx * ev[1] - kv * ev1[1] + m * j_d[1],
              -kx * ev[2] - kv * ev1[2] + m * j_d[2])
        T1 = -_dot(A1, n3) - _dot(A, n3_1)
        ev2 = (-(T1 * n3[0] + T * n3_1[0]) / m - j_d[0], -(T1 * n3[1] + T * n3_1[1]) / m
               - j_d[1], -(T1 * n3[2] + T * n3_1[2]) / m - j_d[2])
        A2 = (-kx * ev1[0] - kv * ev2[0] + m * s_d[0], -kx * ev1[1] - kv * ev2[1] + m * s_d[1],
              -kx * ev1[2] - kv * ev2[2] + m * s_d[2])
        b1, b2, b3, w, wd = _desired_attitude(A, A1, A2, reference.yaw, reference.yaw_rate,
                                              reference.yaw_acc)
        # e_R = (R_d^T R - R^T R_d)^v / 2,  (R_d^T R)_ij = b_i . r_j
        c1_, c2_, c3_ = (r00, r10, r20), (r01, r11, r21), (r02, r12, r22)
        eR = (0.5 * (_dot(b3, c2_) - _dot(b2, c3_)), 0.5 * (_dot(b1, c3_) - _dot(b3, c1_)),
              0.5 * (_dot(b2, c1_) - _dot(b1, c2_)))
        # R^T R_d Omega_d and R^T R_d Omegadot_d (R_d x = x1 b1 + x2 b2 + x3 b3)
        q = (w[0] * b1[0] + w[1] * b2[0] + w[2] * b3[0], w[0] * b1[1] + w[1] * b2[1]
             + w[2] * b3[1], w[0] * b1[2] + w[1] * b2[2] + w[2] * b3[2])
        qd = (wd[0] * b1[0] + wd[1] * b2[0] + wd[2] * b3[0], wd[0] * b1[1] + wd[1] * b2[1]
              + wd[2] * b3[1], wd[0] * b1[2] + wd[1] * b2[2] + wd[2] * b3[2])
        u = (_dot(c1_, q), _dot(c2_, q), _dot(c3_, q))
        ud = (_dot(c1_, qd), _dot(c2_, qd), _dot(c3_, qd))
        eW = (o0 - u[0], o1 - u[1], o2 - u[2])
        Om = (o0, o1, o2)
        gyro = _cross(Om, (j1 * o0, j2 * o1, j3 * o2))  # Omega x J Omega
        ou = _cross(Om, u)  # hat(Omega) R^T R_d Omega_d
        kR = gn.k_R
        (k0, k1, k2), (b0, b1_, b2_) = self._kO, self._board
        dr0, dr1, dr2 = DR.tolist()
        # -k_i e_Omega_i + D_i Omega_i = (D_i - k_i) Omega_i + k_i u_i: plus the board's
        # -D_i Omega_i, Lee's -k_i e_Omega_i (D_i = 0 where the law damps; exactly no Omega_i
        # term where the board does, D_i = k_i)
        tau = np.array([
            -kR * eR[0] + (b0 - k0) * o0 + k0 * u[0] + gyro[0] - j1 * (ou[0] - ud[0]) - dr0,
            -kR * eR[1] + (b1_ - k1) * o1 + k1 * u[1] + gyro[1] - j2 * (ou[1] - ud[1]) - dr1,
            -kR * eR[2] + (b2_ - k2) * o2 + k2 * u[2] + gyro[2] - j3 * (ou[2] - ud[2]) - dr2,
        ])
        cmd = Command(T=T, tau=tau)

        e_x, e_v = np.array(ex), np.array(ev)
        e_R, e_W = np.array(eR), np.array(eW)
        if cfg.adaptation.enabled:
            # e = e_v + c1 e_x (force), e_Omega + c2 e_R (moment)
            ad.pending = (x_f, z_f, s_f, e_v + gn.c1 * e_x, x_M, z_M, s_M, e_W + gn.c2 * e_R)
        last = self.last
        last.z_p, last.e_v, last.e_R, last.e_Omega = e_x, e_v, e_R, e_W
        last.Delta_hat_x, last.Delta_hat_R, last.d_hat = Dx, DR, Dx / m
        last.R_d = np.array((b1, b2, b3)).T
        last.Omega_d, last.Omega_d_dot = np.array(w), np.array(wd)
        last.theta_norms = np.array([math.sqrt(float(np.vdot(ad.W_f, ad.W_f))),
                                     math.sqrt(float(np.vdot(ad.W_M, ad.W_M))), 0.0])
        last.V_norms = np.array([math.sqrt(float(np.vdot(ad.V_f, ad.V_f))),
                                 math.sqrt(float(np.vdot(ad.V_M, ad.V_M)))])
        last.psi_norm = 0.0
        last.projection_active = active
        return cmd

    def _adapt_network(self, W: FloatArray, V: FloatArray,
                       net: ForceNetworkConfig | MomentNetworkConfig, x_bar: FloatArray,
                       z: FloatArray, s: FloatArray, e: FloatArray, dt: float) -> bool:
        """One Euler step of the Lewis weight laws with projection, in place on ``W, V``.

        ``dW = gamma_W [s - s' z; 1] e^T``, ``dV = gamma_V x_bar (s' (W[:L] e))^T`` with
        ``s' = s (1 - s)``, both from the weights before the step. Returns whether a
        projection was active.
        """
        ac = self.config.adaptation
        L = V.shape[1]
        sp = s * (1.0 - s)
        g = np.empty(L + 1)
        g[:L] = s - sp * z
        g[L] = 1.0
        dW = np.multiply.outer(g, net.gamma_W * e)
        dV = np.multiply.outer(x_bar, net.gamma_V * (sp * (W[:L] @ e)))
        active = False
        for X, dX, B in ((W, dW, net.W_bound), (V, dV, net.V_bound)):
            eps1 = ac.proj_margin * B
            if float(np.vdot(X, X)) > B * B:
                active = True
                dX = smooth_projection(dX.reshape(-1), X.reshape(-1), B, eps1,
                                       ac.proj_eps2).reshape(X.shape)
            X += dt * dX
            lim = B + eps1
            xx = float(np.vdot(X, X))
            if xx > lim * lim:  # radial guard back onto |X|_F = B + eps1
                X *= lim / math.sqrt(xx)
                self.state.guard_clips += 1
        return active
