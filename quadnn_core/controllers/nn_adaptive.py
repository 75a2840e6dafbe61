"""The paper's NN adaptive virtual-point controller, eqs. (6)-(18).

Frames: inertial NED, body FRD, ``R`` body->inertial (see :mod:`quadnn_core`). The controller
tracks the virtual point ``p_delta = p_Q + delta R e3`` and lumps every unmodelled effect into
``d``, estimated online by an RBF network ``theta_hat^T W(nu)``.

Discretisation (the contract of :mod:`quadnn_core.controllers.base`): the update computed at the
previous sample is integrated over ``dt`` by explicit Euler, followed by a radial guard that
rescales any weight vector whose norm exceeds ``B + eps1`` back onto that sphere. The continuous
projection keeps the norm inside ``B + eps1``; the guard makes the same bound hold exactly for the
discrete scheme (explicit Euler alone can overshoot it at coarse ``dt``). Guard activations are
counted. The command is then computed from the updated state. The adaptive laws saturate ``e``
(m/s) and ``dt`` (s) at :data:`ABSURD` = 1e30: an absurd finite state (~1e300 m) or dt (1e300 s)
then cannot overflow their squares, and the guards keep the weights bounded; below that bound the
arithmetic is unchanged (bit for bit).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from quadnn_core.controllers.base import Diagnostics, Vec3
from quadnn_core.controllers.nn_config import NNControllerConfig, VehicleModel
from quadnn_core.controllers.projection import projection_gain, projection_scale
from quadnn_core.controllers.rbf import CollinearRBF, ConstantFeature
from quadnn_core.ops import SCALAR, Comps, Ops
from quadnn_core.types import Command, ReferenceSample, VehicleState

FloatArray = NDArray[np.float64]

#: Bound (m/s on ``e``, s on ``dt``) beyond which the adaptive laws saturate their inputs: far
#: outside any physical value, and small enough that no square in ``_adapt`` overflows for
#: gains of any plausible size (the products stay below ~1e130 with the shipped ones).
ABSURD = 1e30


# -- the law as kernels: floats for one run, (B,) rows for a batch (quadnn_core.ops) ----------

class LawConstants(NamedTuple):
    """Constants of eqs. (6)-(12), each a float (one run) or a ``(B,)`` row (a batch)."""

    dl: Any  # delta, m
    kl: Any  # k_lambda, 1/s
    kpl: tuple[Any, Any, Any]  # K_p - k_lambda^2
    kvl: tuple[Any, Any, Any]  # K_v + k_lambda
    beta: Any
    eps: Any  # eps_tanh, m/s
    om: Any  # Omega_max, rad/s
    kd0: Any  # K_d[0] (zero with onboard damping)
    kd1: Any
    g: Any  # gravity, m/s^2
    J: tuple[Any, Any, Any]  # nominal inertia, kg m^2


class AdaptConstants(NamedTuple):
    """Constants of eqs. (15)-(19) with the radial guards, floats or ``(B,)`` rows."""

    k1: Any
    thB2: Any  # theta_B^2
    c_th: Any  # projection_gain(theta_B, theta_eps1)
    th_eps2sq: Any
    lim2: Any  # (theta_B + theta_eps1)^2
    k2: Any
    Bp2: Any  # psi_B^2
    cp: Any
    p_eps2sq: Any
    psi_lim: Any  # psi_B + psi_eps1


def law_constants(cfg: NNControllerConfig, J: Sequence[float]) -> LawConstants:
    """The constants of ``cfg``'s law (``J`` the nominal inertia as the law holds it)."""
    g = cfg.gains
    kl = g.k_lambda
    kd = g.K_d if g.damping == "controller" else (0.0, 0.0, 0.0)
    kp0, kp1, kp2 = (kp - kl * kl for kp in g.K_p)
    kv0, kv1, kv2 = (kv + kl for kv in g.K_v)
    return LawConstants(cfg.model.delta, kl, (kp0, kp1, kp2), (kv0, kv1, kv2), g.beta,
                        g.eps_tanh, g.Omega_max, kd[0], kd[1], cfg.model.gravity,
                        (J[0], J[1], J[2]))


def adapt_constants(cfg: NNControllerConfig) -> AdaptConstants:
    """The constants of ``cfg``'s adaptive laws."""
    ac = cfg.adaptation
    B = cfg.theta_bound()
    return AdaptConstants(ac.k1, B * B, projection_gain(B, ac.theta_eps1), ac.theta_eps2**2,
                          (B + ac.theta_eps1) ** 2, ac.k2, ac.psi_B**2,
                          projection_gain(ac.psi_B, ac.psi_eps1), ac.psi_eps2**2,
                          ac.psi_B + ac.psi_eps1)


def tracking_errors(c: LawConstants, R: Comps, p: Comps, v: Comps,
                    Om: Comps, pd: Comps, vd: Comps
                    ) -> tuple[tuple[Any, Any, Any], tuple[Any, Any, Any], tuple[Any, ...]]:
    """``z_p`` (m), ``z_v`` (m/s) and the network input ``nu`` (13,) from the state.

    ``R`` row-major (9,) body->NED, ``p, v`` NED, ``O`` body rate FRD, ``pd, vd`` reference.
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    o0, o1, o2 = Om
    dl, kl = c.dl, c.kl
    # eq. (6): z_p = p_Q + delta R e3 - p_d
    zp0 = p[0] + dl * r02 - pd[0]
    zp1 = p[1] + dl * r12 - pd[1]
    zp2 = p[2] + dl * r22 - pd[2]
    # eq. (7): z_v = v_Q + delta R S(Omega) e3 + k_L z_p - pdot_d;  S(Omega) e3 = [o1, -o0, 0]
    zv0 = v[0] + dl * (r00 * o1 - r01 * o0) + kl * zp0 - vd[0]
    zv1 = v[1] + dl * (r10 * o1 - r11 * o0) + kl * zp1 - vd[1]
    zv2 = v[2] + dl * (r20 * o1 - r21 * o0) + kl * zp2 - vd[2]
    # NN input nu = [R^T z_p, R^T z_v, p_z, v_Q, Omega]   (Sec. V-C)
    nu = (r00 * zp0 + r10 * zp1 + r20 * zp2, r01 * zp0 + r11 * zp1 + r21 * zp2,
          r02 * zp0 + r12 * zp1 + r22 * zp2,
          r00 * zv0 + r10 * zv1 + r20 * zv2, r01 * zv0 + r11 * zv1 + r21 * zv2,
          r02 * zv0 + r12 * zv1 + r22 * zv2,
          -p[2], v[0], v[1], v[2], o0, o1, o2)
    return (zp0, zp1, zp2), (zv0, zv1, zv2), nu


def bracket_terms(c: LawConstants, R: Comps, Om: Comps, zp: Comps,
                  zv: Comps, dh: Comps, psi: Comps, ad: Comps,
                  ns: Ops) -> tuple[tuple[Any, Any, Any], tuple[Any, Any, Any]]:
    """``w`` of eq. (12) (body, m/s^2) and ``e = beta z_p + z_v`` from the errors, ``d_hat``
    (``dh``), ``psi_hat`` and the reference acceleration ``ad``."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    o0, o1, o2 = Om
    zp0, zp1, zp2 = zp
    zv0, zv1, zv2 = zv
    dl = c.dl
    # delta R [S(Omega)^2 e3 + S(e3) J^-1 S(Omega) J Omega], body vector q first
    j1, j2, j3 = c.J
    jo0, jo1, jo2 = j1 * o0, j2 * o1, j3 * o2
    gy0 = (o1 * jo2 - o2 * jo1) / j1
    gy1 = (o2 * jo0 - o0 * jo2) / j2
    q0 = o0 * o2 - gy1  # S(Omega)^2 e3 = [o0 o2, o1 o2, -(o0^2 + o1^2)]
    q1 = o1 * o2 + gy0
    q2 = -(o0 * o0 + o1 * o1)
    kp0, kp1, kp2 = c.kpl
    kv0, kv1, kv2 = c.kvl
    # eq. (11): xi (inertial)
    xi0 = kp0 * zp0 + kv0 * zv0 + dl * (r00 * q0 + r01 * q1 + r02 * q2) + dh[0] - ad[0]
    xi1 = kp1 * zp1 + kv1 * zv1 + dl * (r10 * q0 + r11 * q1 + r12 * q2) + dh[1] - ad[1]
    xi2 = kp2 * zp2 + kv2 * zv2 + dl * (r20 * q0 + r21 * q1 + r22 * q2) + dh[2] - ad[2] + c.g
    # eq. (12) bracket: + T(beta z_p + z_v) psi_hat, then R^T, + K_d S(e3) sat(Omega)
    b = c.beta
    e0, e1, e2 = b * zp0 + zv0, b * zp1 + zv1, b * zp2 + zv2
    eps = c.eps
    tanh = ns.tanh
    a0 = xi0 + tanh(e0 / eps) * psi[0]
    a1 = xi1 + tanh(e1 / eps) * psi[1]
    a2 = xi2 + tanh(e2 / eps) * psi[2]
    om = c.om
    mn, mx = ns.minimum, ns.maximum
    s0 = mn(om, mx(-om, o0))
    s1 = mn(om, mx(-om, o1))
    w = (r00 * a0 + r10 * a1 + r20 * a2 - c.kd0 * s1,
         r01 * a0 + r11 * a1 + r21 * a2 + c.kd1 * s0,
         r02 * a0 + r12 * a1 + r22 * a2)
    return w, (e0, e1, e2)


def saturate(x: Any, ns: Ops) -> Any:
    """``x`` clipped to ``+-ABSURD``, NaN to ``-ABSURD`` (what the laws feed absurd inputs)."""
    return ns.where(x != x, -ABSURD, ns.minimum(ABSURD, ns.maximum(-ABSURD, x)))


def theta_update(k: AdaptConstants, xx: Any, e: Any, dh: Any, ww: Any, h: Any, ns: Ops
                 ) -> tuple[Any, Any, Any, Any, Any]:
    """One explicit-Euler step of eqs. (15)-(16) for one column ``theta_i``, fused.

    ``theta_i <- a theta_i + b W`` with ``xx = ||theta_i||^2``, ``e = e_i``, ``dh = d_hat_i``,
    ``ww = W.W``, ``h = dt K_theta``: the projection (19) and the radial guard only rescale
    (``theta_i^T Lambda_i = e dh - k1 xx``). Returns ``(a, b, ||new||^2, projected, guarded)``.
    """
    act = xx > k.thB2
    scale = 0.0
    sc = ns.scalar
    if act if sc else ns.any(act):  # eq. (19) projection (Cai et al. 2006)
        xy = e * dh - k.k1 * xx
        scale = projection_scale(xx, xy, k.thB2, k.c_th, k.th_eps2sq, ns.sqrt)
        if not sc:
            scale = ns.where(act, scale, 0.0)
    a = 1.0 - h * (k.k1 + scale)
    b = h * e
    new2 = a * a * xx + 2.0 * a * b * dh + b * b * ww
    guard = new2 > k.lim2
    if guard if sc else ns.any(guard):  # radial guard back onto ||theta_i|| = B + eps1
        f = ns.sqrt(k.lim2 / new2)
        if sc:
            new2 = k.lim2
        else:
            f = ns.where(guard, f, 1.0)
            new2 = ns.where(guard, k.lim2, new2)
        a, b = a * f, b * f
    return a, b, new2, act, guard


def psi_update(k: AdaptConstants, psi: Comps, e: Comps, th: Comps,
               hK: Any, ns: Ops) -> tuple[Any, Any, Any, Any]:
    """One explicit-Euler step of eqs. (17)-(18) with the radial guard; ``th = tanh(e/eps)``,
    ``hK = dt K_psi``. Returns the new ``psi_hat`` (m/s^2) and whether the guard acted."""
    p0, p1, p2 = psi
    k2 = k.k2
    lam0 = th[0] * e[0] - k2 * p0
    lam1 = th[1] * e[1] - k2 * p1
    lam2 = th[2] * e[2] - k2 * p2
    pp = p0 * p0 + p1 * p1 + p2 * p2
    proj = pp > k.Bp2
    sc = ns.scalar
    if proj if sc else ns.any(proj):
        py = p0 * lam0 + p1 * lam1 + p2 * lam2
        sp = projection_scale(pp, py, k.Bp2, k.cp, k.p_eps2sq, ns.sqrt)
        if not sc:
            sp = ns.where(proj, sp, 0.0)
        lam0, lam1, lam2 = lam0 - sp * p0, lam1 - sp * p1, lam2 - sp * p2
    n0, n1, n2 = p0 + hK * lam0, p1 + hK * lam1, p2 + hK * lam2
    pn = ns.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    clip = pn > k.psi_lim
    if clip if sc else ns.any(clip):
        f = k.psi_lim / pn if sc else ns.where(clip, k.psi_lim / pn, 1.0)
        n0, n1, n2 = n0 * f, n1 * f, n2 * f
    return n0, n1, n2, clip


def yaw_rate_term(R: Comps, Om: Comps, yaw_d: Any, yaw_hold: Any, k_yaw: Any,
                  ns: Ops) -> Any:
    """The yaw term of eq. (9): ``Omega_3`` (+ ``k_yaw`` wrapped yaw error with yaw hold)."""
    if not (yaw_hold if ns.scalar else ns.any(yaw_hold)):
        return Om[2]
    err = ns.atan2(R[3], R[0]) - yaw_d
    return ns.where(yaw_hold, Om[2] + k_yaw * ns.wrap_pi(err), Om[2])


#: The update a sample leaves pending: ``(e, W, d_hat)`` of eqs. (15)-(18) at that sample.
Pending = tuple[FloatArray, FloatArray, FloatArray]


@dataclass
class NNAdaptiveState:
    """Adaptive state: ``theta_hat^T`` (3, n) (row i = column i of the paper's theta_hat) and
    ``psi_hat`` (3,), both in m/s^2, the update pending from the last sample, and counters."""

    theta_hat_T: FloatArray
    psi_hat: FloatArray
    guard_clips: int = 0
    steps: int = 0
    pending: Pending | None = None  # its arrays are never written in place

    def copy(self) -> NNAdaptiveState:
        """Independent deep copy."""
        return NNAdaptiveState(
            self.theta_hat_T.copy(), self.psi_hat.copy(), self.guard_clips, self.steps,
            self.pending,
        )


@dataclass
class NNDiagnostics:
    """What the last :meth:`NNAdaptiveController.step` computed (all NED, SI)."""

    z_p: FloatArray = field(default_factory=lambda: np.zeros(3))
    z_v: FloatArray = field(default_factory=lambda: np.zeros(3))
    d_hat: FloatArray = field(default_factory=lambda: np.zeros(3))
    theta_norms: FloatArray = field(default_factory=lambda: np.zeros(3))
    psi_norm: float = 0.0
    projection_active: bool = False


class NNAdaptiveController:
    """Adaptive NN controller of the paper (eqs. (6)-(18)); ``adaptation.enabled = False`` gives
    the "NN off" controller (weights frozen at their initial value, zero by default).

    Parameters
    ----------
    config : gains, nominal model, network and adaptation settings.
    """

    def __init__(self, config: NNControllerConfig | None = None) -> None:
        self.config = config if config is not None else NNControllerConfig()
        cfg = self.config
        self.name = "nn" if cfg.adaptation.enabled else "nn_off"
        m = cfg.model.mass
        j1, j2, j3 = cfg.model.inertia
        d = cfg.model.delta
        self._m, self._g, self._delta = m, cfg.model.gravity, d
        self._J = np.array([j1, j2, j3])
        self._J_inv = 1.0 / self._J
        # A = -[e3/m, delta S(e3) J^-1] (3x4); u = -A^T (A A^T)^-1 R^T [...]   eq. (12)
        S_e3 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
        self.A = -np.hstack([np.array([[0.0], [0.0], [1.0 / m]]), d * S_e3 @ np.diag(self._J_inv)])
        self.AAT_inv = np.linalg.inv(self.A @ self.A.T)
        self._M = -self.A.T @ self.AAT_inv  # (4, 3)
        g = cfg.gains
        self._Kp = np.array(g.K_p)
        self._Kv = np.array(g.K_v)
        self._Kd = np.array(g.K_d)
        self.rbf: CollinearRBF | ConstantFeature = (
            CollinearRBF(cfg.network.centre_direction(), cfg.network.n, cfg.network.sigma)
            if cfg.network.kind == "rbf" else ConstantFeature()
        )
        self.state = self.initial_state()
        self.last = NNDiagnostics()
        self._norms2: list[float] | None = None  # squared row norms after the last integration
        B = cfg.theta_bound()
        self._bounds: Vec3 = (B, B, B)
        self._c = law_constants(cfg, self._J.tolist())
        self._k = adapt_constants(cfg)

    @property
    def model(self) -> VehicleModel:
        return self.config.model

    @property
    def board_damping(self) -> Vec3:
        g = self.config.gains
        return g.board_damping(self.config.model) if g.damping == "onboard" else (0.0, 0.0, 0.0)

    def diagnostics(self) -> Diagnostics:
        last = self.last
        return Diagnostics(last.d_hat, last.z_p, last.theta_norms, self._bounds, last.psi_norm,
                           self.config.adaptation.psi_B, last.projection_active)

    def discard_pending(self) -> None:
        self.state.pending = None

    def initial_state(self) -> NNAdaptiveState:
        """Zero weights and bounds (the paper's initial condition)."""
        return NNAdaptiveState(np.zeros((3, self.config.network.n_features)), np.zeros(3))

    # -- Controller protocol -------------------------------------------------------------------
    def reset(self) -> None:
        """Zero the adaptive state."""
        self.state = self.initial_state()

    def snapshot(self) -> NNAdaptiveState:
        """Deep copy of the adaptive state."""
        return self.state.copy()

    def restore(self, snapshot: NNAdaptiveState) -> None:
        """Set the adaptive state from a snapshot (copied)."""
        if snapshot.theta_hat_T.shape != (3, self.config.network.n_features):
            raise ValueError(
                f"snapshot theta_hat has shape {snapshot.theta_hat_T.shape}, expected "
                f"(3, {self.config.network.n_features})"
            )
        self.state = snapshot.copy()

    def network_input(self, z_p: FloatArray, z_v: FloatArray, x: VehicleState) -> FloatArray:
        """NN input ``nu = [R^T z_p, R^T z_v, p_z, v_Q, Omega]`` (13,), Sec. V-C."""
        RT = x.R.T
        return np.concatenate((RT @ z_p, RT @ z_v, (-x.p[2],), x.v, x.Omega))

    def _terms(self, state: VehicleState, reference: ReferenceSample) -> tuple[
        list[float], list[float], tuple[float, ...], tuple[float, ...], FloatArray, FloatArray,
        tuple[float, ...], tuple[float, ...]
    ]:
        """``(R, Omega, z_p, z_v, W, d_hat, w, e)`` of eqs. (6)-(12): the kernels on floats."""
        c = self._c
        R = state.R.ravel().tolist()
        Om = state.Omega.tolist()
        zp, zv, nu = tracking_errors(c, R, state.p.tolist(), state.v.tolist(), Om,
                                     reference.p.tolist(), reference.v.tolist())
        W = self.rbf(np.array(nu))
        d_hat = self.state.theta_hat_T @ W
        w, e = bracket_terms(c, R, Om, zp, zv, d_hat.tolist(), self.state.psi_hat.tolist(),
                             reference.a.tolist(), SCALAR)
        return R, Om, zp, zv, W, d_hat, w, e

    def bracket(self, state: VehicleState, reference: ReferenceSample) -> tuple[
        FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray
    ]:
        """The body-frame vector ``w`` of eq. (12) at the current adaptive state.

        ``w := R^T [xi + R K_d S(e3) sat(Omega) + T(beta z_p + z_v) psi_hat]``, with ``xi`` of
        eq. (11). Returns ``(w, z_p, z_v, e, W, d_hat)`` where ``e = beta z_p + z_v`` and
        ``W = W(nu)``.
        """
        _, _, zp, zv, W, d_hat, w, e = self._terms(state, reference)
        return np.array(w), np.array(zp), np.array(zv), np.array(e), W, d_hat

    def gammadot(self, state: VehicleState, reference: ReferenceSample) -> float:
        """The yaw term of eq. (9): ``Omega_3`` (+ ``k_yaw`` yaw error with yaw hold), rad/s."""
        g = self.config.gains
        return float(yaw_rate_term(state.R.ravel().tolist(), state.Omega.tolist(),
                                   reference.yaw, g.yaw_hold, g.k_yaw, SCALAR))

    def step(self, state: VehicleState, reference: ReferenceSample,
             dt: float | None) -> Command:
        """Integrate the pending update over ``dt`` s (None: not), then thrust (N) and body
        torque (N m) for this sample (:mod:`quadnn_core.controllers.base`)."""
        ad = self.state
        active = False
        self._norms2 = None
        if ad.pending is not None and dt is not None and math.isfinite(dt):
            active = self._adapt(*ad.pending, dt)
        ad.pending = None
        R, Om, zp, zv, W, d_hat, w, e_t = self._terms(state, reference)
        # eq. (12): u = -A^T (A A^T)^-1 w, then eqs. (13)-(14)
        u = self._M @ np.array(w)
        tau = u[1:].copy()
        g = self.config.gains
        tau[2] -= g.k_gamma * yaw_rate_term(R, Om, reference.yaw, g.yaw_hold, g.k_yaw,
                                            SCALAR) * self._J[2]
        cmd = Command(T=float(u[0]), tau=tau)
        e = np.array(e_t)
        if self.config.adaptation.enabled:
            ad.pending = (e, W, d_hat)
        last = self.last
        last.z_p, last.z_v, last.d_hat = np.array(zp), np.array(zv), d_hat
        if self._norms2 is not None:  # the integration's own (exact-arithmetic) row norms
            last.theta_norms = np.sqrt(np.array(self._norms2))
        else:
            th = self.state.theta_hat_T
            last.theta_norms = np.sqrt(np.einsum("ij,ij->i", th, th))
        last.psi_norm = float(np.sqrt(self.state.psi_hat @ self.state.psi_hat))
        last.projection_active = active
        return cmd

    def _adapt(self, e: FloatArray, W: FloatArray, d_hat: FloatArray, dt: float) -> bool:
        """Integrate eqs. (15)-(18) over ``dt`` (explicit Euler + radial guard).

        Fused form of ``theta_i += dt K_theta Proj(W e_i - k1 theta_i, theta_i)``: the
        projection only rescales ``theta_i``, and ``theta_i^T Lambda_i = e_i d_hat_i - k1
        ||theta_i||^2`` is known from ``d_hat = theta_hat^T W``, so one update costs three
        passes over the (3, n) weights. Equal to the row-wise reference
        :func:`smooth_projection_rows` to rounding (tested). Returns whether the theta
        projection was active.
        """
        ac = self.config.adaptation
        ad = self.state
        if not ac.enabled or dt <= 0.0:
            return False
        e_s = e.tolist()
        S = ABSURD
        if dt > S or not (-S < e_s[0] < S and -S < e_s[1] < S and -S < e_s[2] < S):
            # absurd inputs (a state ~1e300 m, dt ~1e300 s) would overflow the squares below:
            # saturate them at ABSURD (NaN stays NaN); the radial guards then bound the weights
            dt = min(dt, S)
            e_s = [saturate(x, SCALAR) for x in e_s]

        th = ad.theta_hat_T
        xx = np.einsum("ij,ij->i", th, th).tolist()
        ww = float(W @ W)
        h = dt * ac.K_theta
        dh = d_hat.tolist()
        keep = [0.0, 0.0, 0.0]
        norms2 = [0.0, 0.0, 0.0]
        b_l = [0.0, 0.0, 0.0]
        active = False
        k = self._k
        for i in range(3):
            a, b, new2, act, clip = theta_update(k, xx[i], e_s[i], dh[i], ww, h, SCALAR)
            active |= act
            ad.guard_clips += clip
            keep[i], norms2[i], b_l[i] = a, new2, b
        th *= np.array(keep)[:, None]
        th += np.multiply.outer(np.array(b_l), W)  # eqs. (15)-(16)
        self._norms2 = norms2
        psi = ad.psi_hat.tolist()
        eps = self.config.gains.eps_tanh
        th_e = [math.tanh(ei / eps) for ei in e_s]
        p0, p1, p2, clip = psi_update(k, psi, e_s, th_e, dt * ac.K_psi, SCALAR)
        ad.guard_clips += clip
        ad.psi_hat = np.array([p0, p1, p2])
        ad.steps += 1
        return active

    def closed_form(self, state: VehicleState, reference: ReferenceSample) -> Command:
        """docs/design.md section 2 closed form of (12)-(14) at the current adaptive state.

        ``T = m w3, tau1 = j1 w2 / delta, tau2 = -j2 w1 / delta, tau3 = -k_gamma gammadot j3``.
        Does not adapt; used to test the literal pseudo-inverse of eq. (12).
        """
        w = self.bracket(state, reference)[0]
        j1, j2, j3 = self._J
        d = self._delta
        tau3 = -self.config.gains.k_gamma * self.gammadot(state, reference) * j3
        return Command(
            T=self._m * float(w[2]),
            tau=np.array([j1 * w[1] / d, -j2 * w[0] / d, tau3]),
        )
