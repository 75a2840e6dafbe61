"""Model-based state estimate from mocap poses and the commands sent (``estimator.kind: kalman``).

Frames and units as in :mod:`quadnn_core`: inertial NED, body FRD, SI. The poses are gated and
counted by the finite-difference estimator (:mod:`quadnn_core.estimation`, same reason codes,
same resets); an accepted pose then updates two linear Kalman filters driven by the commands:

Translation, per NED axis ``i`` (eq. (1) with the lumped disturbance as a state)::

    p' = v,   v' = u_i + d,   d' = w_d,        u = g e3 - (T / m) R e3

with the commanded collective thrust ``T``, the pose's attitude ``R``, the model mass ``m``; a
white acceleration ``w_a`` on ``v'`` (``accel_noise``) and a random walk ``w_d`` on ``d``
(``disturbance_noise``). The three axes share one 3 x 3 covariance (same model and noise).

Rotation, per body axis ``i`` (eq. (5) with the board's damping ``D``, gyroscopic term left to
the disturbance)::

    Omega_i' = (tau_i - D_i Omega_i) / j_i + b_i,   b_i' = w_b

measured by the mean rate ``logm(R_prev^T R) / dt`` over the frame interval, applied at its
mid-point. Measurement noise comes from the mocap model (``position_noise`` m,
``attitude_noise`` deg per axis; the difference of two attitudes has ``sqrt(2)`` of it;
``stamp_jitter`` s adds ``(jitter |v|)^2 / 3`` per axis: the isotropic share of the error
``v dt`` a stamp off by ``dt`` makes, which keeps the axes' shared covariance).

A pose stamped ``s`` was captured at ``s - latency``; the filters sit at the newest capture
time and :meth:`KalmanEstimator.estimate` predicts from there to the tick time through every
command sent since (the latency compensation), attitude included
(:func:`quadnn_core.failsafe.propagate_attitude_c`).

The maths are kernels on components, Python floats for one run or ``(B,)`` rows for a batch
(:mod:`quadnn_core.ops`): :class:`KalmanEstimator` calls them on floats, the batched simulator
on rows (:mod:`quadnn_core.sim.batch_kalman`), in the same order.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import numpy as np

from quadnn_core.controllers.base import Controller
from quadnn_core.estimation import (
    RESET_REASONS,
    EstimateResult,
    EstimatorParams,
    EstimatorState,
    PoseEstimator,
)
from quadnn_core.failsafe import Vec3, propagate_attitude_c, rate_response
from quadnn_core.ops import SCALAR, Comps, Ops
from quadnn_core.so3 import logm_any, matmul_c
from quadnn_core.types import Command, FloatArray, VehicleState

#: Variances a (re)started filter begins with: velocity (m/s)^2, disturbance (m/s^2)^2, body
#: rate (rad/s)^2 and its disturbance (rad/s^2)^2.
V_VAR0, D_VAR0, W_VAR0, B_VAR0 = 1.0, 25.0, 1.0, 100.0


@dataclass(frozen=True)
class KalmanModel:
    """What the filter knows of the vehicle: the law's model and the board's damping."""

    mass: float  # kg
    gravity: float  # m/s^2
    inertia: Vec3  # diag(J), kg m^2
    board_damping: Vec3  # D, N m s (zeros: no board damping)

    @staticmethod
    def for_controller(controller: Controller) -> KalmanModel:
        """The model a law believes (its ``model`` and ``board_damping``), as its failsafe's."""
        m = controller.model
        return KalmanModel(m.mass, m.gravity, m.inertia, controller.board_damping)


class KalmanConstants(NamedTuple):
    """:class:`EstimatorParams` and :class:`KalmanModel` as the kernels take them (floats or
    rows): variances in SI units squared, spectral densities of the process noises."""

    mass: Any  # kg
    gravity: Any  # m/s^2
    inertia: tuple[Any, Any, Any]  # kg m^2
    damping: tuple[Any, Any, Any]  # N m s
    latency: Any  # s
    r_p: Any  # position noise variance, m^2
    jitter2: Any  # stamp jitter variance, s^2
    r_att: Any  # variance of the difference of two attitudes, rad^2
    q_a: Any  # white acceleration, (m/s^2)^2 / Hz
    q_d: Any  # disturbance random walk, (m/s^3)^2 / Hz
    q_w: Any  # white angular acceleration, (rad/s^2)^2 / Hz
    q_b: Any  # angular disturbance random walk, (rad/s^3)^2 / Hz

    @staticmethod
    def of(p: EstimatorParams, m: KalmanModel) -> KalmanConstants:
        return KalmanConstants(
            m.mass, m.gravity, tuple(m.inertia), tuple(m.board_damping),  # type: ignore[arg-type]
            p.latency, p.position_noise ** 2, p.stamp_jitter ** 2,
            2.0 * math.radians(p.attitude_noise) ** 2, p.accel_noise ** 2,
            p.disturbance_noise ** 2, p.angular_accel_noise ** 2,
            p.angular_disturbance_noise ** 2)


class KalmanState(NamedTuple):
    """Both filters at capture time ``t`` (s; NaN: not started), floats or rows.

    ``x`` 9: p (m), v (m/s), d (m/s^2), NED, axis by axis; ``P`` 6: their covariance shared by
    the axes, upper triangle ``[pp, pv, pd, vv, vd, dd]``; ``w`` 6: Omega (rad/s), b
    (rad/s^2), FRD; ``Pw`` 9: per body axis ``[ww, wb, bb]``; ``R`` 9: attitude body FRD ->
    NED, row-major.
    """

    t: Any
    x: list[Any]
    P: list[Any]
    w: list[Any]
    Pw: list[Any]
    R: list[Any]

    @staticmethod
    def idle() -> KalmanState:
        """A filter that has not started (one run)."""
        eye = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        return KalmanState(math.nan, [0.0] * 9, [1.0, 0.0, 0.0, 1.0, 0.0, 1.0], [0.0] * 6,
                           [1.0, 0.0, 1.0] * 3, eye)


class HeldCommands(Protocol):
    """The commands a filter has seen, oldest first (one run's, or every run's as rows)."""

    def entries(self) -> Iterable[tuple[float, Any, Any, Any]]:
        """``(t s, T N, tau (3) N m, kept)``: sent at ``t`` and held until the next;
        ``kept`` says for which runs (rows) the entry is one of theirs."""
        ...

    def prune(self, t: Any, m: Any) -> None:
        """Drop, for the runs ``m``, the entries before the one in force at ``t`` (s)."""
        ...


class SentCommands:
    """One run's :class:`HeldCommands`: a deque of ``(t, T, tau, True)``."""

    def __init__(self) -> None:
        self.q: deque[tuple[float, float, tuple[float, float, float], bool]] = deque()

    def __len__(self) -> int:
        return len(self.q)

    def append(self, t: float, T: float, tau: tuple[float, float, float]) -> None:
        self.q.append((t, T, tau, True))

    def clear(self) -> None:
        self.q.clear()

    def entries(self) -> Iterable[tuple[float, Any, Any, Any]]:
        return self.q

    def prune(self, t: Any, m: Any) -> None:
        q = self.q
        if m:
            while len(q) > 1 and q[1][0] <= t:
                q.popleft()


# -- the kernels (floats for one run, rows for a batch: quadnn_core.ops) ---------------------

def _select(c: Any, a: Comps, b: Comps, ns: Ops) -> list[Any]:
    """``a`` where ``c``, else ``b``, component by component."""
    where = ns.where
    return [where(c, u, v) for u, v in zip(a, b, strict=True)]


def _select_state(c: Any, a: KalmanState, b: KalmanState, ns: Ops) -> KalmanState:
    return KalmanState(ns.where(c, a.t, b.t), *(_select(c, u, v, ns) for u, v in
                                                 zip(a[1:], b[1:], strict=True)))


def position_variance(k: KalmanConstants, v: Comps) -> Any:
    """Position measurement variance per axis, m^2: the noise plus the stamp jitter's
    isotropic share ``(jitter |v|)^2 / 3`` at the velocity ``v`` (m/s, NED)."""
    return k.r_p + k.jitter2 * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) / 3.0


def predict_mean(k: KalmanConstants, x: Comps, w: Comps, R: Comps, T: Any, tau: Comps, h: Any,
                 ns: Ops = SCALAR) -> tuple[list[Any], list[Any], list[Any]]:
    """Means ``(x, w, R)`` of both filters after ``h`` s under the held command ``(T, tau)``;
    ``h = 0`` changes nothing."""
    c = T / k.mass
    # eq. (1): v' = g e3 - (T / m) R e3 + d
    acc = (x[6] - c * R[2], x[7] - c * R[5], (k.gravity - c * R[8]) + x[8])
    hh = 0.5 * h * h
    j = k.inertia
    R2, Om = propagate_attitude_c(R, w[0:3], [tau[i] + j[i] * w[3 + i] for i in range(3)], h,
                                  j, k.damping, ns)
    return ([x[0] + h * x[3] + hh * acc[0], x[1] + h * x[4] + hh * acc[1],
             x[2] + h * x[5] + hh * acc[2], x[3] + h * acc[0], x[4] + h * acc[1],
             x[5] + h * acc[2], x[6], x[7], x[8]], [*Om, w[3], w[4], w[5]], R2)


def predict_covariance(k: KalmanConstants, P: Comps, Pw: Comps, h: Any, ns: Ops = SCALAR
                       ) -> tuple[list[Any], list[Any]]:
    """Covariances after ``h`` s: ``F P F^T + Q`` of both filters (``h = 0``: unchanged)."""
    a, b, c, e, f, i = P
    hh = 0.5 * h * h
    # F = [[1, h, h^2/2], [0, 1, h], [0, 0, 1]]: rows of F P, then of F P F^T
    r00, r01, r02 = a + h * b + hh * c, b + h * e + hh * f, c + h * f + hh * i
    r11, r12 = e + h * f, f + h * i
    t2, t3 = h * h, h * h * h
    q_a, q_d = k.q_a, k.q_d
    # process noise of [p, v, d] (white acceleration q_a, random-walk disturbance q_d)
    out = [r00 + h * r01 + hh * r02 + (q_a * t3 / 3 + q_d * t3 * t2 / 20),
           r01 + h * r02 + (q_a * t2 / 2 + q_d * t2 * t2 / 8), r02 + q_d * t3 / 6,
           r11 + h * r12 + (q_a * h + q_d * t3 / 3), r12 + q_d * t2 / 2, i + q_d * h]
    if ns.scalar:
        out_w: list[Any] = []
        for ax in range(3):
            out_w += _rate_covariance(k, Pw[3 * ax], Pw[3 * ax + 1], Pw[3 * ax + 2],
                                      k.damping[ax], k.inertia[ax], h, ns)
        return out, out_w
    # rows: the three axes stacked (3, B), then interleaved back
    ww, wb, bb = _rate_covariance(k, np.array(Pw[0::3]), np.array(Pw[1::3]),
                                  np.array(Pw[2::3]), np.array(k.damping),
                                  np.array(k.inertia), h, ns)
    return out, [c[ax] for ax in range(3) for c in (ww, wb, bb)]


def _rate_covariance(k: KalmanConstants, p: Any, q: Any, s: Any, D: Any, j: Any, h: Any,
                     ns: Ops) -> list[Any]:
    """``[ww, wb, bb]`` of one rotation filter after ``h`` s (elementwise: one axis, or the
    three stacked): ``Omega' = -a Omega + b``, ``F = [[e^{-a h}, (1 - e^{-a h}) / a], [0, 1]]``
    with the board's ``a = D / j`` (:func:`rate_response`)."""
    decay, gain = rate_response(D, j, h, ns)
    q_w, q_b = k.q_w, k.q_b
    f0, f1 = decay * p + gain * q, decay * q + gain * s
    return [f0 * decay + f1 * gain + (q_w * h + q_b * (h * h * h) / 3), f1 + q_b * (h * h) / 2,
            s + q_b * h]


def advance(k: KalmanConstants, f: KalmanState, held: HeldCommands, t1: Any, m: Any,
            ns: Ops = SCALAR, *, covariance: bool) -> KalmanState:
    """Predict ``f`` from ``f.t`` to ``t1`` (s) through the commands held in between.

    One run: ``m`` True and ``t1 > f.t``. Rows: the runs ``m`` with ``t1 > f.t``; the others
    stay as they are (their pieces have zero length). ``covariance``: the covariances too (an
    update), and the entries before the one now in force are pruned; else the means only (an
    estimate for a tick).
    """
    t0 = f.t
    scalar = ns.scalar
    if not scalar:
        m = m & (t1 > t0)
        if not ns.any(m):
            return f
        t_last = float(np.max(np.where(m, t1, -np.inf)))
    where = ns.where
    x, P, w, Pw, R = f.x, f.P, f.w, f.Pw, f.R
    T_c: Any = 0.0
    tau_c: Sequence[Any] = (0.0, 0.0, 0.0)
    tc = t0
    for t_i, T_i, tau_i, kept in held.entries():
        if scalar:
            if t_i <= t0:
                T_c, tau_c = T_i, tau_i
                continue
            if t_i >= t1:
                break
            h = t_i - tc
            x, w, R = predict_mean(k, x, w, R, T_c, tau_c, h, ns)
            if covariance:
                P, Pw = predict_covariance(k, P, Pw, h, ns)
            tc, T_c, tau_c = t_i, T_i, tau_i
            continue
        if t_i >= t_last:
            break
        before = kept & (t_i <= t0)
        mid = m & kept & (t_i > t0) & (t_i < t1)
        if ns.any(mid):  # a piece ends at t_i
            h = where(mid, t_i - tc, 0.0)
            x, w, R = predict_mean(k, x, w, R, T_c, tau_c, h, ns)
            if covariance:
                P, Pw = predict_covariance(k, P, Pw, h, ns)
            tc = where(mid, t_i, tc)
        new = before | mid
        if ns.any(new):
            T_c = where(new, T_i, T_c)
            tau_c = [where(new, tau_i[ax], tau_c[ax]) for ax in range(3)]
    h = t1 - tc if scalar else where(m, t1 - tc, 0.0)
    x, w, R = predict_mean(k, x, w, R, T_c, tau_c, h, ns)
    if covariance:
        P, Pw = predict_covariance(k, P, Pw, h, ns)
    t_new = t1 if scalar else where(m, t1, t0)
    if covariance:
        held.prune(t_new, m)
    return KalmanState(t_new, x, P, w, Pw, R)


def correct_rate(k: KalmanConstants, w: Comps, Pw: Comps, z: Comps, dt: Any
                 ) -> tuple[list[Any], list[Any]]:
    """Rotation filters corrected by the mean rate ``z`` (rad/s, FRD) over ``dt`` s."""
    r = k.r_att / (dt * dt)
    w_new, Pw_new = list(w), []
    for ax in range(3):
        p, q, s = Pw[3 * ax:3 * ax + 3]
        den = p + r
        k0, k1 = p / den, q / den
        e = z[ax] - w[ax]
        w_new[ax] = w[ax] + k0 * e
        w_new[3 + ax] = w[3 + ax] + k1 * e
        Pw_new += [p - k0 * p, q - k0 * q, s - k1 * q]
    return w_new, Pw_new


def correct_position(k: KalmanConstants, x: Comps, P: Comps, z: Comps
                     ) -> tuple[list[Any], list[Any]]:
    """Translation filter corrected by the measured position ``z`` (m, NED)."""
    a, b, c, e, f, i = P
    den = a + position_variance(k, x[3:6])
    k0, k1, k2 = a / den, b / den, c / den
    x_new = list(x)
    for ax in range(3):
        err = z[ax] - x[ax]
        x_new[ax] = x[ax] + k0 * err
        x_new[3 + ax] = x[3 + ax] + k1 * err
        x_new[6 + ax] = x[6 + ax] + k2 * err
    return x_new, [a - k0 * a, b - k0 * b, c - k0 * c, e - k1 * b, f - k1 * c, i - k2 * c]


def start(k: KalmanConstants, f: KalmanState, s: Any, p: Comps, v: Comps, Omega: Comps,
          R: Comps, ns: Ops = SCALAR) -> KalmanState:
    """(Re)start at an accepted pose captured at ``s``: its position, attitude, velocity and
    rate (zero after a reset); a started filter keeps its disturbance estimate (variance
    reset)."""
    started = f.t == f.t
    d = [ns.where(started, f.x[6 + ax], 0.0) for ax in range(3)]
    return KalmanState(s, [*p, *v, *d], [position_variance(k, v), 0.0, 0.0, V_VAR0, 0.0, D_VAR0],
                       [*Omega, 0.0, 0.0, 0.0], [W_VAR0, 0.0, B_VAR0] * 3, list(R))


def filter_update(k: KalmanConstants, f: KalmanState, held: HeldCommands, restart: Any,
                  upd: Any, stamp: Any, s_prev: Any, p: Comps, R_prev: Comps, R: Comps,
                  v: Comps, Omega: Comps, ns: Ops = SCALAR) -> KalmanState:
    """Both filters after an accepted pose (module docstring): restart (``restart``), or
    predict to the frame interval's mid-point, correct the rate, predict to the capture and
    correct the position (``upd``).

    ``stamp`` and ``s_prev`` the pose's and the previous accepted pose's stamps (s), ``p``
    (3) and ``R`` (9) the accepted pose, ``R_prev`` (9) the previous one, ``v``/``Omega`` the
    gate's differences. One run: exactly one of ``restart``/``upd``; rows: the others stay.
    """
    s = stamp - k.latency
    if ns.scalar and restart:
        held.prune(s, True)
        return start(k, f, s, p, v, Omega, R, ns)
    dt = stamp - s_prev
    f1 = advance(k, f, held, s - 0.5 * dt, upd, ns, covariance=True)
    phi = logm_any(matmul_c(R_prev, R, transpose_a=True), ns)
    w, Pw = correct_rate(k, f1.w, f1.Pw, [phi[0] / dt, phi[1] / dt, phi[2] / dt], dt)
    every = ns.scalar or ns.all(upd)
    if not every:
        w, Pw = _select(upd, w, f1.w, ns), _select(upd, Pw, f1.Pw, ns)
    f2 = advance(k, f1._replace(w=w, Pw=Pw), held, s, upd, ns, covariance=True)
    x, P = correct_position(k, f2.x, f2.P, p)
    out = f2._replace(x=x, P=P, R=list(R)) if every else f2._replace(
        x=_select(upd, x, f2.x, ns), P=_select(upd, P, f2.P, ns), R=_select(upd, R, f2.R, ns))
    if ns.scalar or not ns.any(restart):
        return out
    held.prune(s, restart)
    return _select_state(restart, start(k, f, s, p, v, Omega, R, ns), out, ns)


# -- one run -----------------------------------------------------------------------------------

class KalmanEstimator:
    """Gated poses (a :class:`PoseEstimator`) plus the filters of the module docstring.

    Same interface as :class:`PoseEstimator` (``update``, ``estimate``, ``state``, ``counts``,
    ``snapshot``/``restore``/``reset``) and :meth:`observe_command`, which the control loop
    calls with every command it sends. The maths are the kernels above on floats.
    """

    def __init__(self, params: EstimatorParams, model: KalmanModel) -> None:
        self.params = params
        self.model = model
        self.gate = PoseEstimator(params)
        self.k = KalmanConstants.of(params, model)
        self._sent = SentCommands()
        self._f = KalmanState.idle()

    @property
    def _x(self) -> FloatArray:
        """(3, 3) rows p (m), v (m/s), d (m/s^2); columns NED axes."""
        return np.array(self._f.x).reshape(3, 3)

    @property
    def _P(self) -> FloatArray:
        """(3, 3) covariance of [p, v, d], shared by the axes."""
        a, b, c, e, f, i = self._f.P
        return np.array([[a, b, c], [b, e, f], [c, f, i]])

    # -- the PoseEstimator interface ---------------------------------------------------------
    @property
    def state(self) -> EstimatorState:
        """The gate's state (stamps, validity, counts)."""
        return self.gate.state

    @property
    def counts(self) -> dict[str, int]:
        """Samples per reason code (a copy)."""
        return self.gate.counts

    def snapshot(self) -> EstimatorState:
        """The gate's state; the filters restart from the next pose after :meth:`restore`."""
        return self.gate.snapshot()

    def restore(self, state: EstimatorState) -> None:
        """Continue the gate from ``state``; the filters restart at the next pose."""
        self.gate.restore(state)
        self._f = KalmanState.idle()

    def reset(self) -> None:
        """Forget everything, counts included."""
        self.gate.reset()
        self._f = KalmanState.idle()
        self._sent.clear()

    def observe_command(self, t: float, cmd: Command) -> None:
        """The command sent at ``t`` (s), held until the next: the filters' input."""
        T = float(cmd.T)
        t0, t1, t2 = (float(x) for x in cmd.tau)
        if not math.isfinite(T + t0 + t1 + t2):
            return
        self._sent.append(float(t), T, (t0, t1, t2))

    def update(self, stamp: float, p: FloatArray, q_xyzw: FloatArray) -> EstimateResult:
        """Gate one stamped pose, then correct the filters with it (module docstring)."""
        R_prev = self.gate.state.R
        s_prev = self.gate.state.stamp
        result = self.gate.update(stamp, p, q_xyzw)
        if not result.accepted:
            return result
        st = self.gate.state
        f = self._f
        restart = (f.t != f.t or result.reason in RESET_REASONS or s_prev is None
                   or not st.velocity_valid)
        self._f = filter_update(
            self.k, f, self._sent, restart, not restart, float(stamp),
            math.nan if s_prev is None else s_prev, st.p.tolist(), R_prev.ravel().tolist(),
            st.R.ravel().tolist(), st.v.tolist(), st.Omega.tolist())
        return result

    def estimate(self, t: float | None = None) -> VehicleState | None:
        """The state predicted to time ``t`` (s; None: the newest capture time)."""
        f = self._f
        if f.t != f.t:
            return self.gate.estimate()
        if t is not None and t > f.t:
            f = advance(self.k, f, self._sent, float(t), True, covariance=False)
        x = f.x
        return VehicleState(np.array(x[0:3]), np.array(x[3:6]), np.array(f.R).reshape(3, 3),
                            np.array(f.w[0:3]))
