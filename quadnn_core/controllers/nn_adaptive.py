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
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from quadnn_core.controllers.base import Diagnostics, Vec3
from quadnn_core.controllers.nn_config import NNControllerConfig, VehicleModel
from quadnn_core.controllers.rbf import CollinearRBF, ConstantFeature
from quadnn_core.types import Command, ReferenceSample, VehicleState

FloatArray = NDArray[np.float64]

#: Bound (m/s on ``e``, s on ``dt``) beyond which the adaptive laws saturate their inputs: far
#: outside any physical value, and small enough that no square in ``_adapt`` overflows for
#: gains of any plausible size (the products stay below ~1e130 with the shipped ones).
ABSURD = 1e30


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
        a = cfg.adaptation
        self._bounds: Vec3 = (a.theta_B, a.theta_B, a.theta_B)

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

    def bracket(self, state: VehicleState, reference: ReferenceSample) -> tuple[
        FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray
    ]:
        """The body-frame vector ``w`` of eq. (12) at the current adaptive state.

        ``w := R^T [xi + R K_d S(e3) sat(Omega) + T(beta z_p + z_v) psi_hat]``, with ``xi`` of
        eq. (11). Returns ``(w, z_p, z_v, e, W, d_hat)`` where ``e = beta z_p + z_v`` and
        ``W = W(nu)``. Written on Python floats: the 3-vector algebra is call-overhead bound
        in numpy, and this runs at up to 1 kHz.
        """
        g = self.config.gains
        dl = self._delta
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = state.R.tolist()
        px, py, pz = state.p.tolist()
        vx, vy, vz = state.v.tolist()
        o0, o1, o2 = state.Omega.tolist()
        pdx, pdy, pdz = reference.p.tolist()
        vdx, vdy, vdz = reference.v.tolist()
        adx, ady, adz = reference.a.tolist()
        kl = g.k_lambda
        # eq. (6): z_p = p_Q + delta R e3 - p_d
        zp0 = px + dl * r02 - pdx
        zp1 = py + dl * r12 - pdy
        zp2 = pz + dl * r22 - pdz
        # eq. (7): z_v = v_Q + delta R S(Omega) e3 + k_L z_p - pdot_d;  S(Omega) e3 = [o1, -o0, 0]
        zv0 = vx + dl * (r00 * o1 - r01 * o0) + kl * zp0 - vdx
        zv1 = vy + dl * (r10 * o1 - r11 * o0) + kl * zp1 - vdy
        zv2 = vz + dl * (r20 * o1 - r21 * o0) + kl * zp2 - vdz
        # NN input nu = [R^T z_p, R^T z_v, p_z, v_Q, Omega]   (Sec. V-C)
        nu = np.array([
            r00 * zp0 + r10 * zp1 + r20 * zp2, r01 * zp0 + r11 * zp1 + r21 * zp2,
            r02 * zp0 + r12 * zp1 + r22 * zp2,
            r00 * zv0 + r10 * zv1 + r20 * zv2, r01 * zv0 + r11 * zv1 + r21 * zv2,
            r02 * zv0 + r12 * zv1 + r22 * zv2,
            -pz, vx, vy, vz, o0, o1, o2,
        ])
        W = self.rbf(nu)
        d_hat = self.state.theta_hat_T @ W
        dh0, dh1, dh2 = d_hat.tolist()
        # delta R [S(Omega)^2 e3 + S(e3) J^-1 S(Omega) J Omega], body vector q first
        j1, j2, j3 = self._J.tolist()
        jo0, jo1, jo2 = j1 * o0, j2 * o1, j3 * o2
        gy0 = (o1 * jo2 - o2 * jo1) / j1
        gy1 = (o2 * jo0 - o0 * jo2) / j2
        q0 = o0 * o2 - gy1  # S(Omega)^2 e3 = [o0 o2, o1 o2, -(o0^2 + o1^2)]
        q1 = o1 * o2 + gy0
        q2 = -(o0 * o0 + o1 * o1)
        kp0, kp1, kp2 = g.K_p
        kv0, kv1, kv2 = g.K_v
        kl2 = kl * kl
        # eq. (11): xi (inertial)
        xi0 = (kp0 - kl2) * zp0 + (kv0 + kl) * zv0 + dl * (r00 * q0 + r01 * q1 + r02 * q2) \
            + dh0 - adx
        xi1 = (kp1 - kl2) * zp1 + (kv1 + kl) * zv1 + dl * (r10 * q0 + r11 * q1 + r12 * q2) \
            + dh1 - ady
        xi2 = (kp2 - kl2) * zp2 + (kv2 + kl) * zv2 + dl * (r20 * q0 + r21 * q1 + r22 * q2) \
            + dh2 - adz + self._g
        # eq. (12) bracket: + T(beta z_p + z_v) psi_hat, then R^T, + K_d S(e3) sat(Omega)
        b = g.beta
        e0, e1, e2 = b * zp0 + zv0, b * zp1 + zv1, b * zp2 + zv2
        eps = g.eps_tanh
        ps0, ps1, ps2 = self.state.psi_hat.tolist()
        a0 = xi0 + math.tanh(e0 / eps) * ps0
        a1 = xi1 + math.tanh(e1 / eps) * ps1
        a2 = xi2 + math.tanh(e2 / eps) * ps2
        om = g.Omega_max
        s0 = min(om, max(-om, o0))
        s1 = min(om, max(-om, o1))
        kd0, kd1, _ = g.K_d if g.damping == "controller" else (0.0, 0.0, 0.0)
        w = np.array([
            r00 * a0 + r10 * a1 + r20 * a2 - kd0 * s1,
            r01 * a0 + r11 * a1 + r21 * a2 + kd1 * s0,
            r02 * a0 + r12 * a1 + r22 * a2,
        ])
        return (w, np.array([zp0, zp1, zp2]), np.array([zv0, zv1, zv2]), np.array([e0, e1, e2]),
                W, d_hat)

    def gammadot(self, state: VehicleState, reference: ReferenceSample) -> float:
        """The yaw term of eq. (9): ``Omega_3`` (+ ``k_yaw`` yaw error with yaw hold), rad/s."""
        g = self.config.gains
        gd = float(state.Omega[2])
        if g.yaw_hold:
            yaw = math.atan2(float(state.R[1, 0]), float(state.R[0, 0]))
            err = yaw - reference.yaw
            # remainder(inf) raises; a non-finite error gives a non-finite command instead
            gd += g.k_yaw * (math.remainder(err, 2.0 * math.pi) if math.isfinite(err) else err)
        return gd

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
        w, z_p, z_v, e, W, d_hat = self.bracket(state, reference)
        # eq. (12): u = -A^T (A A^T)^-1 w, then eqs. (13)-(14)
        u = self._M @ w
        tau = u[1:].copy()
        tau[2] -= self.config.gains.k_gamma * self.gammadot(state, reference) * self._J[2]
        cmd = Command(T=float(u[0]), tau=tau)
        if self.config.adaptation.enabled:
            ad.pending = (e, W, d_hat)
        last = self.last
        last.z_p, last.z_v, last.d_hat = z_p, z_v, d_hat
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
            e_s = [min(S, max(-S, x)) for x in e_s]
        th = ad.theta_hat_T
        xx = np.einsum("ij,ij->i", th, th).tolist()
        ww = float(W @ W)
        h = dt * ac.K_theta
        B, B2 = ac.theta_B, ac.theta_B * ac.theta_B
        c = 1.0 / (2.0 * (ac.theta_eps1**2 + 2.0 * ac.theta_eps1 * B) ** 4 * B2)
        e_l, dh = list(e_s), d_hat.tolist()
        lim2 = (B + ac.theta_eps1) ** 2
        keep = [0.0, 0.0, 0.0]
        norms2 = [0.0, 0.0, 0.0]
        active = False
        for i in range(3):
            scale = 0.0
            if xx[i] > B2:  # eq. (19) projection (Cai et al. 2006)
                active = True
                xy = e_l[i] * dh[i] - ac.k1 * xx[i]
                scale = c * (xx[i] - B2) ** 4 * (xy + math.sqrt(xy * xy + ac.theta_eps2**2))
            a = 1.0 - h * (ac.k1 + scale)
            b = h * e_l[i]
            new2 = a * a * xx[i] + 2.0 * a * b * dh[i] + b * b * ww
            if new2 > lim2:  # radial guard back onto ||theta_i|| = B + eps1
                f = math.sqrt(lim2 / new2)
                a, b = a * f, b * f
                ad.guard_clips += 1
                new2 = lim2
            keep[i] = a
            norms2[i] = new2
            e_l[i] = b
        th *= np.array(keep)[:, None]
        th += np.multiply.outer(np.array(e_l), W)  # eqs. (15)-(16)
        self._norms2 = norms2
        # eqs. (17)-(18) on three scalars
        eps = self.config.gains.eps_tanh
        psi = ad.psi_hat.tolist()
        lam = [math.tanh(ei / eps) * ei - ac.k2 * pi for ei, pi in zip(e_s, psi, strict=True)]
        pp = psi[0] ** 2 + psi[1] ** 2 + psi[2] ** 2
        Bp2 = ac.psi_B**2
        if pp > Bp2:
            py = psi[0] * lam[0] + psi[1] * lam[1] + psi[2] * lam[2]
            cp = 1.0 / (2.0 * (ac.psi_eps1**2 + 2.0 * ac.psi_eps1 * ac.psi_B) ** 4 * Bp2)
            sp = cp * (pp - Bp2) ** 4 * (py + math.sqrt(py * py + ac.psi_eps2**2))
            lam = [li - sp * pi for li, pi in zip(lam, psi, strict=True)]
        new_psi = [pi + dt * ac.K_psi * li for pi, li in zip(psi, lam, strict=True)]
        pn = math.sqrt(new_psi[0] ** 2 + new_psi[1] ** 2 + new_psi[2] ** 2)
        psi_lim = ac.psi_B + ac.psi_eps1
        if pn > psi_lim:
            new_psi = [x * (psi_lim / pn) for x in new_psi]
            ad.guard_clips += 1
        ad.psi_hat = np.array(new_psi)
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
