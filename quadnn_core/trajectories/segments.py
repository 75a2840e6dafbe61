"""Planned references: degree-7 segments between two states, pieces in time, sampled paths.

Frame: inertial NED (z down), SI units, yaw about NED z. What the flight phases fly
(:mod:`quadnn_core.control.phases`): take-off, go-to and landing segments planned from the
*reference's* current state, so a switch (even mid-segment) is continuous in position,
velocity, acceleration and jerk, and only the snap jumps.

A :class:`Segment` is, per axis, the degree-7 polynomial that meets ``(p, v, a, j)`` at both
ends over ``[0, T]`` -- eight conditions, eight coefficients (the minimum-snap-rate solution
between two full states). In normalised time ``s = tau / T`` the first four coefficients are
the start state and the last four solve ``M b = r`` with the constant matrix of the end
conditions at ``s = 1``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from quadnn_core.trajectories.base import Trajectory
from quadnn_core.types import ReferenceSample

FloatArray = NDArray[np.float64]

# rows: d^m/ds^m of s^4..s^7 at s = 1, m = 0..3
_END = np.array([[1.0, 1.0, 1.0, 1.0],
                 [4.0, 5.0, 6.0, 7.0],
                 [12.0, 20.0, 30.0, 42.0],
                 [24.0, 60.0, 120.0, 210.0]])
_END_INV = np.linalg.inv(_END)
_FACT = (1.0, 1.0, 2.0, 6.0)
#: samples per segment on which the speed and acceleration limits are checked
LIMIT_SAMPLES = 64


@dataclass(frozen=True)
class State:
    """A reference state: ``p, v, a, j`` (3,) NED in m, m/s, m/s^2, m/s^3; yaw (rad) and its
    rate (rad/s)."""

    p: FloatArray
    v: FloatArray
    a: FloatArray
    j: FloatArray
    yaw: float = 0.0
    yaw_rate: float = 0.0

    @staticmethod
    def rest(p: Sequence[float] | FloatArray, yaw: float = 0.0) -> State:
        z = np.zeros(3)
        return State(np.array(p, dtype=np.float64), z, z, z, float(yaw))

    @staticmethod
    def of(r: ReferenceSample) -> State:
        return State(r.p, r.v, r.a, r.j, r.yaw, r.yaw_rate)


def _coefficients(x0: FloatArray, x1: FloatArray, T: float) -> FloatArray:
    """(8, k) coefficients in normalised time of the polynomials from ``x0`` to ``x1`` (each
    (4, k): value and 1st-3rd time derivatives) over ``T`` s."""
    scale = np.array([T**m / _FACT[m] for m in range(4)])[:, None]
    head = x0 * scale  # b_0..b_3
    # end conditions: d^m q/ds^m (1) = T^m x1_m, minus the head's contribution
    r = np.empty_like(x1)
    for m in range(4):
        contrib = sum(head[k] * (math.factorial(k) / math.factorial(k - m))
                      for k in range(m, 4))
        r[m] = T**m * x1[m] - contrib
    return np.vstack((head, _END_INV @ r))


class Segment:
    """Per axis the degree-7 polynomial from ``start`` to ``end`` over ``T`` s, held at
    ``end`` afterwards (and at ``start`` before 0). Yaw: the same form on ``(yaw, yaw_rate,
    0, 0)``.

    Parameters
    ----------
    start, end : the two states (positions NED m and derivatives).
    T : duration, s (> 0).
    """

    def __init__(self, start: State, end: State, T: float) -> None:
        if not T > 0.0 or not math.isfinite(T):
            raise ValueError(f"segment duration T = {T!r} s: expected a finite number > 0")
        self.start, self.end, self.T = start, end, float(T)
        x0 = np.column_stack([np.vstack((start.p, start.v, start.a, start.j)),
                              [start.yaw, start.yaw_rate, 0.0, 0.0]])
        x1 = np.column_stack([np.vstack((end.p, end.v, end.a, end.j)),
                              [end.yaw, end.yaw_rate, 0.0, 0.0]])
        self._b = _coefficients(x0, x1, self.T)  # (8, 4): x, y, z, yaw

    def _derivatives(self, tau: float) -> FloatArray:
        """(5, 4) value and 1st-4th time derivatives at ``tau`` in [0, T]."""
        T = self.T
        s = min(max(tau / T, 0.0), 1.0)
        out = np.zeros((5, 4))
        b = self._b
        for m in range(5):  # Horner on the m-th derivative's coefficients
            acc = np.zeros(4)
            for k in range(7, m - 1, -1):
                acc = acc * s + b[k] * (math.factorial(k) / math.factorial(k - m))
            out[m] = acc / T**m
        return out

    def sample(self, tau: float) -> ReferenceSample:
        """The reference ``tau`` s after the segment's start (before it: the start state;
        after it: the end state carried on at the end's velocity, so a segment ending in a
        constant-speed descent continues as one; ``end.a`` and ``end.j`` must then be zero)."""
        if tau >= self.T:  # the end state, moving on at its velocity (a, j zero there)
            e, dt = self.end, tau - self.T
            return ReferenceSample(p=e.p + e.v * dt, v=e.v.copy(), a=e.a.copy(), j=e.j.copy(),
                                   yaw=e.yaw + e.yaw_rate * dt, yaw_rate=e.yaw_rate)
        d = self._derivatives(tau)
        return ReferenceSample(p=d[0, :3].copy(), v=d[1, :3].copy(), a=d[2, :3].copy(),
                               j=d[3, :3].copy(), s=d[4, :3].copy(), yaw=float(d[0, 3]),
                               yaw_rate=float(d[1, 3]), yaw_acc=float(d[2, 3]))

    def peaks(self, n: int = LIMIT_SAMPLES) -> tuple[float, float]:
        """Largest speed (m/s) and acceleration norm (m/s^2) on ``n + 1`` samples."""
        v = a = 0.0
        for k in range(n + 1):
            d = self._derivatives(self.T * k / n)
            v = max(v, float(np.linalg.norm(d[1, :3])))
            a = max(a, float(np.linalg.norm(d[2, :3])))
        return v, a


def plan(start: State, end: State, v_max: float, a_max: float, T_min: float = 0.2) -> Segment:
    """The shortest segment (within 5 %) from ``start`` to ``end`` whose speed and acceleration
    stay within ``v_max`` (m/s) and ``a_max`` (m/s^2), or within the ends' own when those are
    larger (a switch from a faster reference slows it down)."""
    if not (v_max > 0.0 and a_max > 0.0):
        raise ValueError(f"limits v_max = {v_max!r} m/s, a_max = {a_max!r} m/s^2: "
                         "expected > 0")
    D = float(np.linalg.norm(end.p - start.p))
    v_lim = max(v_max, float(np.linalg.norm(start.v)), float(np.linalg.norm(end.v)))
    a_lim = max(a_max, float(np.linalg.norm(start.a)), float(np.linalg.norm(end.a)))
    # rest to rest, degree 7: peak speed 35/16 D/T, peak acceleration 7.51 D/T^2
    T = max(T_min, 35.0 / 16.0 * D / v_lim, math.sqrt(7.52 * D / a_lim))
    for _ in range(60):
        seg = Segment(start, end, T)
        v, a = seg.peaks()
        if v <= v_lim * (1.0 + 1e-9) and a <= a_lim * (1.0 + 1e-9):
            return seg
        T *= 1.05
    raise ValueError(f"no segment within v_max = {v_max} m/s, a_max = {a_max} m/s^2 from "
                     f"{start.p.tolist()} to {end.p.tolist()} m in {T:.3g} s")


def stop_state(s: State, v_max: float, a_max: float) -> State:
    """A rest state ahead of ``s`` that a segment reaches within the limits: the position the
    current velocity carries it to while braking at about half ``a_max``."""
    speed = float(np.linalg.norm(s.v))
    T = max(0.2, 2.0 * speed / a_max)
    return State.rest(s.p + 0.5 * s.v * T + s.a * T * T / 12.0, s.yaw)


class Piecewise:
    """A reference made of pieces in time: ``(t_start, sampler)`` where ``sampler(tau)`` gives
    the reference ``tau = t - t_start`` s into the piece. The latest piece that has started
    is flown."""

    def __init__(self) -> None:
        self.pieces: list[tuple[float, Segment | Shifted]] = []

    def add(self, t: float, piece: Segment | Shifted) -> None:
        self.pieces = [(t0, pc) for t0, pc in self.pieces if t0 < t] + [(t, piece)]

    def piece_at(self, t: float) -> tuple[float, Segment | Shifted]:
        """The piece flown at ``t`` and its start (the first one before it starts)."""
        if not self.pieces:
            raise ValueError("empty reference: nothing planned")
        t0, pc = self.pieces[0]
        for t_i, p_i in self.pieces[1:]:
            if t >= t_i:
                t0, pc = t_i, p_i
        return t0, pc

    def sample(self, t: float) -> ReferenceSample:
        t0, pc = self.piece_at(t)
        return pc.sample(t - t0)


@dataclass(frozen=True)
class Shifted:
    """A trajectory flown from its own time ``t_from`` (s) on: ``sample(tau) =
    trajectory.sample(t_from + tau)``; ``duration`` s (None: forever)."""

    trajectory: Trajectory
    t_from: float = 0.0
    duration: float | None = None

    def sample(self, tau: float) -> ReferenceSample:
        return self.trajectory.sample(self.t_from + tau)


@dataclass(frozen=True)
class SampledPath:
    """A trajectory through timed waypoints, as multirotor trajectory generators publish
    (``trajectory_msgs/MultiDOFJointTrajectory``): per interval the quintic that meets
    position, velocity and acceleration at both knots (C2; jerk jumps at the knots).

    Attributes
    ----------
    t : (k,) knot times, s, strictly increasing from 0.
    p, v, a : (k, 3) NED positions (m), velocities (m/s), accelerations (m/s^2).
    yaw : (k,) rad.
    """

    t: FloatArray
    p: FloatArray
    v: FloatArray
    a: FloatArray
    yaw: FloatArray

    name = "sampled"

    def __post_init__(self) -> None:
        k = len(self.t)
        if k < 2:
            raise ValueError(f"a sampled trajectory needs at least 2 points, got {k}")
        for key in ("p", "v", "a"):
            if np.shape(getattr(self, key)) != (k, 3):
                raise ValueError(f"trajectory {key}: expected shape ({k}, 3), got "
                                 f"{np.shape(getattr(self, key))}")
        if not np.all(np.isfinite(self.p)) or not np.all(np.diff(self.t) > 0.0):
            raise ValueError("trajectory points: expected finite positions and strictly "
                             "increasing time_from_start")

    @staticmethod
    def from_points(t: Sequence[float], p: Sequence[Sequence[float]],
                    v: Sequence[Sequence[float]] | None = None,
                    a: Sequence[Sequence[float]] | None = None,
                    yaw: Sequence[float] | None = None) -> SampledPath:
        """Missing velocities come from central differences, missing accelerations are zero."""
        tt = np.asarray(t, dtype=np.float64)
        pp = np.asarray(p, dtype=np.float64)
        vv = np.gradient(pp, tt, axis=0) if v is None else np.asarray(v, dtype=np.float64)
        aa = np.zeros_like(pp) if a is None else np.asarray(a, dtype=np.float64)
        yy = np.zeros(len(tt)) if yaw is None else np.asarray(yaw, dtype=np.float64)
        return SampledPath(tt - tt[0], pp, vv, aa, yy)

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def sample(self, t: float) -> ReferenceSample:
        """The path at ``t`` s (held at its ends outside ``[0, duration]``)."""
        tt = self.t
        if t <= 0.0 or t >= tt[-1]:
            i = 0 if t <= 0.0 else len(tt) - 1
            return ReferenceSample(p=self.p[i].copy(), yaw=float(self.yaw[i]))
        i = int(np.searchsorted(tt, t, side="right")) - 1
        h = float(tt[i + 1] - tt[i])
        s = (t - float(tt[i])) / h
        # quintic Hermite basis on s in [0, 1] for (p, v h, a h^2) at both ends
        p0, v0, a0 = self.p[i], self.v[i] * h, self.a[i] * h * h
        p1, v1, a1 = self.p[i + 1], self.v[i + 1] * h, self.a[i + 1] * h * h
        c3 = 10 * (p1 - p0) - 6 * v0 - 4 * v1 - 1.5 * a0 + 0.5 * a1
        c4 = -15 * (p1 - p0) + 8 * v0 + 7 * v1 + 1.5 * a0 - a1
        c5 = 6 * (p1 - p0) - 3 * v0 - 3 * v1 - 0.5 * a0 + 0.5 * a1
        c = (p0, v0, 0.5 * a0, c3, c4, c5)
        pos = ((((c5 * s + c4) * s + c3) * s + c[2]) * s + v0) * s + p0
        vel = (((5 * c5 * s + 4 * c4) * s + 3 * c3) * s + 2 * c[2]) * s + v0
        acc = ((20 * c5 * s + 12 * c4) * s + 6 * c3) * s + 2 * c[2]
        jerk = (60 * c5 * s + 24 * c4) * s + 6 * c3
        snap = 120 * c5 * s + 24 * c4
        y0, y1 = float(self.yaw[i]), float(self.yaw[i + 1])
        dy = math.remainder(y1 - y0, 2.0 * math.pi)
        return ReferenceSample(p=pos, v=vel / h, a=acc / h**2, j=jerk / h**3, s=snap / h**4,
                               yaw=y0 + dy * s, yaw_rate=dy / h)
