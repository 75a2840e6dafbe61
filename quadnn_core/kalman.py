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
(:func:`quadnn_core.failsafe.propagate_attitude`).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from quadnn_core.estimation import (
    RESET_REASONS,
    EstimateResult,
    EstimatorParams,
    EstimatorState,
    PoseEstimator,
)
from quadnn_core.failsafe import Vec3, propagate_attitude
from quadnn_core.so3 import logm_so3
from quadnn_core.types import Command, FloatArray, VehicleState

#: Variances a (re)started filter begins with: velocity (m/s)^2, disturbance (m/s^2)^2, body
#: rate (rad/s)^2 and its disturbance (rad/s^2)^2.
V_VAR0, D_VAR0, W_VAR0, B_VAR0 = 1.0, 25.0, 1.0, 100.0
_E3 = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class KalmanModel:
    """What the filter knows of the vehicle: the law's model and the board's damping."""

    mass: float  # kg
    gravity: float  # m/s^2
    inertia: Vec3  # diag(J), kg m^2
    board_damping: Vec3  # D, N m s (zeros: no board damping)


def _q_translation(tau: float, q_a: float, q_d: float) -> FloatArray:
    """Process noise of [p, v, d] over ``tau`` s (white accel ``q_a``, random-walk ``q_d``)."""
    t2, t3 = tau * tau, tau * tau * tau
    return np.array([
        [q_a * t3 / 3 + q_d * t3 * t2 / 20, q_a * t2 / 2 + q_d * t2 * t2 / 8, q_d * t3 / 6],
        [q_a * t2 / 2 + q_d * t2 * t2 / 8, q_a * tau + q_d * t3 / 3, q_d * t2 / 2],
        [q_d * t3 / 6, q_d * t2 / 2, q_d * tau],
    ])


class KalmanEstimator:
    """Gated poses (a :class:`PoseEstimator`) plus the filters of the module docstring.

    Same interface as :class:`PoseEstimator` (``update``, ``estimate``, ``state``, ``counts``,
    ``snapshot``/``restore``/``reset``) and :meth:`observe_command`, which the control loop
    calls with every command it sends.
    """

    def __init__(self, params: EstimatorParams, model: KalmanModel) -> None:
        self.params = params
        self.model = model
        self.gate = PoseEstimator(params)
        self._sent: deque[tuple[float, float, FloatArray]] = deque()  # (t, T, tau)
        self._in_force: tuple[float, FloatArray] = (0.0, np.zeros(3))
        j = np.array(model.inertia, dtype=np.float64)
        self._j = j
        self._a = -np.array(model.board_damping, dtype=np.float64) / j  # rate decay, 1/s
        self._t: float | None = None  # capture time the filters refer to, s
        self._x = np.zeros((3, 3))  # rows p (m), v (m/s), d (m/s^2); columns NED axes
        self._P = np.eye(3)  # their covariance, shared by the axes
        self._w = np.zeros((2, 3))  # rows Omega (rad/s), b (rad/s^2); columns FRD axes
        self._Pw = np.tile(np.eye(2), (3, 1, 1))  # (3, 2, 2) per-axis covariances
        self._R = np.eye(3)  # attitude at the filters' time, body FRD -> NED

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
        self._t = None

    def reset(self) -> None:
        """Forget everything, counts included."""
        self.gate.reset()
        self._t = None
        self._sent.clear()

    def observe_command(self, t: float, cmd: Command) -> None:
        """The command sent at ``t`` (s), held until the next: the filters' input."""
        T = float(cmd.T)
        tau = np.asarray(cmd.tau, dtype=np.float64)
        if not (math.isfinite(T) and math.isfinite(float(tau.sum()))):
            return
        self._sent.append((float(t), T, tau))

    def update(self, stamp: float, p: FloatArray, q_xyzw: FloatArray) -> EstimateResult:
        """Gate one stamped pose, then correct the filters with it (module docstring)."""
        R_prev = self.gate.state.R
        s_prev = self.gate.state.stamp
        result = self.gate.update(stamp, p, q_xyzw)
        if not result.accepted:
            return result
        st = self.gate.state
        s = float(stamp) - self.params.latency
        if (self._t is None or result.reason in RESET_REASONS or s_prev is None
                or not st.velocity_valid):
            self._start(s, st)
            return result
        dt = float(stamp) - s_prev
        self._predict_to(s - 0.5 * dt)
        self._correct_rate(logm_so3(R_prev.T @ st.R) / dt, dt)
        self._predict_to(s)
        self._correct_position(st.p)
        self._R = st.R
        return result

    def estimate(self, t: float | None = None) -> VehicleState | None:
        """The state predicted to time ``t`` (s; None: the newest capture time)."""
        if self._t is None:
            return self.gate.estimate()
        if t is None or t <= self._t:
            return VehicleState(self._x[0].copy(), self._x[1].copy(), self._R.copy(),
                                self._w[0].copy())
        x, w, R, tc = self._x.copy(), self._w.copy(), self._R, self._t
        for t_i, T_i, tau_i in self._pieces(tc, t):
            x, w, R = self._propagate_mean(x, w, R, T_i, tau_i, t_i - tc)
            tc = t_i
        return VehicleState(x[0], x[1], R, w[0])

    # -- the filters ---------------------------------------------------------------------------
    def _start(self, s: float, st: EstimatorState) -> None:
        """(Re)start at an accepted pose: its position and attitude, zero velocity and rate
        (the disturbance estimate is kept across a gap, with its variance reset)."""
        d = self._x[2].copy() if self._t is not None else np.zeros(3)
        self._x = np.array([st.p, st.v, d])
        self._P = np.diag([self._r_p(), V_VAR0, D_VAR0])
        self._w = np.array([st.Omega, np.zeros(3)])
        self._Pw = np.tile(np.diag([W_VAR0, B_VAR0]), (3, 1, 1))
        self._R = st.R
        self._t = s
        while len(self._sent) > 1 and self._sent[1][0] <= s:
            self._sent.popleft()

    def _r_p(self) -> float:
        """Position measurement variance per axis, m^2 (noise plus the stamp jitter's share)."""
        p = self.params
        v = self._x[1]
        return p.position_noise ** 2 + p.stamp_jitter ** 2 * float(v @ v) / 3.0

    def _pieces(self, t0: float, t1: float) -> list[tuple[float, float, FloatArray]]:
        """``(end, T, tau)`` of the held commands covering ``(t0, t1]``."""
        out: list[tuple[float, float, FloatArray]] = []
        T, tau = 0.0, np.zeros(3)
        for t_i, T_i, tau_i in self._sent:
            if t_i <= t0:
                T, tau = T_i, tau_i
                continue
            if t_i >= t1:
                break
            out.append((t_i, T, tau))
            T, tau = T_i, tau_i
        out.append((t1, T, tau))
        return out

    def _propagate_mean(self, x: FloatArray, w: FloatArray, R: FloatArray, T: float,
                        tau: FloatArray, h: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Means of both filters over ``h`` s under a held command."""
        m = self.model
        u = m.gravity * _E3 - (T / m.mass) * (R @ _E3)
        acc = u + x[2]
        x = np.array([x[0] + h * x[1] + 0.5 * h * h * acc, x[1] + h * acc, x[2]])
        R2, Om = propagate_attitude(R, w[0], tau + self._j * w[1], h, m.inertia,
                                    m.board_damping)
        return x, np.array([Om, w[1]]), R2

    def _predict_to(self, t: float) -> None:
        """Advance both filters (means and covariances) to capture time ``t``."""
        assert self._t is not None
        if t <= self._t:
            return
        p = self.params
        tc = self._t
        for t_i, T_i, tau_i in self._pieces(tc, t):
            h = t_i - tc
            self._x, self._w, self._R = self._propagate_mean(self._x, self._w, self._R, T_i,
                                                             tau_i, h)
            F = np.array([[1.0, h, 0.5 * h * h], [0.0, 1.0, h], [0.0, 0.0, 1.0]])
            self._P = F @ self._P @ F.T + _q_translation(h, p.accel_noise ** 2,
                                                         p.disturbance_noise ** 2)
            for i in range(3):
                a = self._a[i]
                e = math.exp(a * h)
                phi = h if a == 0.0 else (e - 1.0) / a
                Fw = np.array([[e, phi], [0.0, 1.0]])
                qb = p.angular_disturbance_noise ** 2
                Qw = np.array([[p.angular_accel_noise ** 2 * h + qb * h ** 3 / 3, qb * h * h / 2],
                               [qb * h * h / 2, qb * h]])
                self._Pw[i] = Fw @ self._Pw[i] @ Fw.T + Qw
            tc = t_i
        self._t = t
        while len(self._sent) > 1 and self._sent[1][0] <= t:
            self._sent.popleft()

    def _correct_position(self, z: FloatArray) -> None:
        P = self._P
        k = P[:, 0] / (P[0, 0] + self._r_p())
        self._x = self._x + np.outer(k, z - self._x[0])
        self._P = P - np.outer(k, P[0, :])

    def _correct_rate(self, z: FloatArray, dt: float) -> None:
        r = 2.0 * math.radians(self.params.attitude_noise) ** 2 / (dt * dt)
        for i in range(3):
            P = self._Pw[i]
            k = P[:, 0] / (P[0, 0] + r)
            self._w[:, i] += k * (z[i] - self._w[0, i])
            self._Pw[i] = P - np.outer(k, P[0, :])
