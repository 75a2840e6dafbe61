"""Mocap frames and pose differencing of :mod:`quadnn_core.sim.batch`, batch on the last axis.

The vectorised counterparts of :meth:`quadnn_core.sensing.MocapSensor.measure`, of the queue of
:class:`~quadnn_core.sim.session.VehicleSession` (``pending`` / ``frames_available``) and of
:func:`quadnn_core.estimation.estimator_step`, written expression by expression in the same
order as the scalar code so that each run's numbers agree with it to rounding. Frames as in
:mod:`quadnn_core`: inertial NED, body FRD, quaternions ``[x, y, z, w]``.

Randomness: ``measure`` draws exactly ``random(2)`` then ``standard_normal(11)`` from the run's
sensor generator per frame, whatever the state (also for a dropped frame). The draws do not
depend on the flight, so :class:`SensorDraws` takes them ahead, ``block`` frames at a time, with
the same calls in the same order: the stream each run consumes is the sequential one.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from quadnn_core.estimation import REASONS, EstimatorParams
from quadnn_core.sensing import MocapParams
from quadnn_core.so3 import logm_so3

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.intp]

#: Row of each estimator reason code in :attr:`EstimatorRows.counts`.
REASON_ROW = {r: i for i, r in enumerate(REASONS)}
_DRAWS = 13  # 2 uniforms + 11 normals per frame


@dataclass(frozen=True)
class SensingParams:
    """Mocap and estimator settings of every run, each ``(B,)``."""

    pos_noise: FloatArray
    att_noise: FloatArray  # rad (math.radians of the degrees, as measure() converts them)
    latency: FloatArray
    jitter: FloatArray
    dropout: FloatArray
    outlier_prob: FloatArray
    outlier_mag: FloatArray
    max_dt: FloatArray
    min_dt: FloatArray
    max_speed: FloatArray
    max_rate: FloatArray
    max_qerr: FloatArray
    alpha: FloatArray  # velocity_filter

    @staticmethod
    def build(mocap: Sequence[MocapParams], est: Sequence[EstimatorParams]) -> SensingParams:
        def col(vals: list[float]) -> FloatArray:
            return np.array(vals, dtype=np.float64)

        return SensingParams(
            pos_noise=col([m.position_noise for m in mocap]),
            att_noise=col([math.radians(m.attitude_noise) for m in mocap]),
            latency=col([m.latency for m in mocap]),
            jitter=col([m.jitter for m in mocap]),
            dropout=col([m.dropout_prob for m in mocap]),
            outlier_prob=col([m.outlier_prob for m in mocap]),
            outlier_mag=col([m.outlier_magnitude for m in mocap]),
            max_dt=col([e.max_dt for e in est]),
            min_dt=col([e.min_dt for e in est]),
            max_speed=col([e.max_speed for e in est]),
            max_rate=col([e.max_rate for e in est]),
            max_qerr=col([e.max_quat_norm_error for e in est]),
            alpha=col([e.velocity_filter for e in est]),
        )


class SensorDraws:
    """Each run's sensor random numbers, taken ``block`` frames ahead (see the module doc).

    ``table`` is ``(block, 13, B)``: ``[u0, u1, n0..n10]`` of the frames ``base .. base +
    block - 1``. All runs of a batch measure the same frames, so one frame counter serves all.
    """

    def __init__(self, rngs: list[np.random.Generator], block: int) -> None:
        self.rngs = rngs
        self.block = block
        self.table = np.zeros((block, _DRAWS, len(rngs)))
        self.used = block  # frames of the table consumed (refill on the next draw)

    def _refill(self) -> None:
        tab = self.table
        for b, rng in enumerate(self.rngs):
            for j in range(self.block):
                tab[j, 0:2, b] = rng.random(2)
                tab[j, 2:, b] = rng.standard_normal(11)
        self.used = 0

    def next(self) -> FloatArray:
        """``(13, B)`` draws of the next frame."""
        if self.used >= self.block:
            self._refill()
        out: FloatArray = self.table[self.used]
        self.used += 1
        return out

    def keep(self, idx: IntArray) -> None:
        self.rngs = [self.rngs[int(b)] for b in idx]
        self.table = self.table[..., idx]


def expm_rows(phi: FloatArray) -> FloatArray:
    """:func:`~quadnn_core.so3.expm_so3` of each column of ``phi`` (3, B) -> (9, B) row-major."""
    a, b, c = phi[0], phi[1], phi[2]
    angle = np.sqrt(a * a + b * b + c * c)
    # K = S(phi) = [[0, -c, b], [c, 0, -a], [-b, a, 0]];  K @ K term by term
    aa, bb, cc = a * a, b * b, c * c
    ab, ac, bc = a * b, a * c, b * c
    small = angle < 1e-8
    sa = np.where(small, 1.0, np.sin(angle) / angle)
    sb = np.where(small, 0.5, (1.0 - np.cos(angle)) / (angle * angle))
    out = np.empty((9, phi.shape[1]))
    out[0] = 1.0 + sb * (-cc - bb)
    out[1] = -sa * c + sb * ab
    out[2] = sa * b + sb * ac
    out[3] = sa * c + sb * ab
    out[4] = 1.0 + sb * (-cc - aa)
    out[5] = -sa * a + sb * bc
    out[6] = -sa * b + sb * ac
    out[7] = sa * a + sb * bc
    out[8] = 1.0 + sb * (-bb - aa)
    return out


def matmul_rows(A: FloatArray, B: FloatArray) -> FloatArray:
    """``A @ B`` of (9, N) row-major 3x3 matrices."""
    out = np.empty_like(A)
    for i in range(3):
        a0, a1, a2 = A[3 * i], A[3 * i + 1], A[3 * i + 2]
        for j in range(3):
            out[3 * i + j] = a0 * B[j] + a1 * B[3 + j] + a2 * B[6 + j]
    return out


def tmatmul_rows(A: FloatArray, B: FloatArray) -> FloatArray:
    """``A^T @ B`` of (9, N) row-major 3x3 matrices."""
    out = np.empty_like(A)
    for i in range(3):
        a0, a1, a2 = A[i], A[3 + i], A[6 + i]
        for j in range(3):
            out[3 * i + j] = a0 * B[j] + a1 * B[3 + j] + a2 * B[6 + j]
    return out


def rot_to_quat_rows(R: FloatArray) -> FloatArray:
    """:func:`~quadnn_core.so3.rot_to_quat` (Shepperd, ``w >= 0``, unit) of (9, B) -> (4, B)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    t = r00 + r11 + r22
    q = np.empty((4, R.shape[1]))
    b1 = t > 0.0
    b2 = ~b1 & (r00 > r11) & (r00 > r22)
    b3 = ~b1 & ~b2 & (r11 > r22)
    b4 = ~(b1 | b2 | b3)
    if b1.all():  # the usual case: no branch arrays
        s = 2.0 * np.sqrt(t + 1.0)
        q[0] = (r21 - r12) / s
        q[1] = (r02 - r20) / s
        q[2] = (r10 - r01) / s
        q[3] = 0.25 * s
    else:
        s1 = 2.0 * np.sqrt(np.where(b1, t, 0.0) + 1.0)
        s2 = 2.0 * np.sqrt(np.abs(1.0 + r00 - r11 - r22))
        s3 = 2.0 * np.sqrt(np.abs(1.0 + r11 - r00 - r22))
        s4 = 2.0 * np.sqrt(np.abs(1.0 + r22 - r00 - r11))
        q[0] = np.select([b1, b2, b3, b4], [(r21 - r12) / s1, 0.25 * s2, (r01 + r10) / s3,
                                            (r02 + r20) / s4])
        q[1] = np.select([b1, b2, b3, b4], [(r02 - r20) / s1, (r01 + r10) / s2, 0.25 * s3,
                                            (r12 + r21) / s4])
        q[2] = np.select([b1, b2, b3, b4], [(r10 - r01) / s1, (r02 + r20) / s2,
                                            (r12 + r21) / s3, 0.25 * s4])
        q[3] = np.select([b1, b2, b3, b4], [0.25 * s1, (r21 - r12) / s2, (r02 - r20) / s3,
                                            (r10 - r01) / s4])
    neg = q[3] < 0.0
    if neg.any():
        q = np.where(neg, -q, q)
    unit: FloatArray = q / np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return unit


def quat_to_rot_rows(q: FloatArray) -> FloatArray:
    """:func:`~quadnn_core.so3.quat_to_rot` of (4, B) -> (9, B) row-major."""
    x, y, z, w = q
    return np.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    ])


def logm_rows(R: FloatArray) -> FloatArray:
    """:func:`~quadnn_core.so3.logm_so3` of (9, B) -> (3, B)."""
    cos_angle = np.minimum(1.0, np.maximum(-1.0, 0.5 * ((R[0] + R[4] + R[8]) - 1.0)))
    angle = np.arccos(cos_angle)
    w = np.stack([R[7] - R[5], R[2] - R[6], R[3] - R[1]])
    small = angle < 1e-6
    f = np.where(small, 0.5, angle / (2.0 * np.sin(angle)))
    out: FloatArray = f * w
    near_pi = np.flatnonzero(math.pi - angle < 1e-4)
    for b in near_pi.tolist():  # the symmetric-part branch, rare: the scalar code
        out[:, b] = logm_so3(R[:, b].reshape(3, 3))
    return out


def measure(P: SensingParams, tf: float, p: FloatArray, R: FloatArray, u: FloatArray
            ) -> tuple[BoolArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """:meth:`~quadnn_core.sensing.MocapSensor.measure` of every run at capture time ``tf``.

    ``p`` (3, B) and ``R`` (9, B) the true pose, ``u`` (13, B) the frame's draws. Returns
    ``(delivered, stamp, available_at, p_meas (3, B), R_meas (9, B))``; ``delivered`` is False
    for a dropped frame (whose other values are meaningless).
    """
    n = u[2:]
    delivered = ~(u[0] < P.dropout)
    p_meas = p + P.pos_noise * n[0:3]
    R_meas = matmul_rows(R, expm_rows(P.att_noise * n[3:6]))
    out = u[1] < P.outlier_prob
    if out.any():
        d = n[6:9]
        norm = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        unit = np.where(norm > 0.0, d / np.where(norm > 0.0, norm, 1.0),
                        np.array([[1.0], [0.0], [0.0]]))
        p_meas = np.where(out, p_meas + P.outlier_mag * unit, p_meas)
    stamp = tf + P.jitter * n[9]
    arrival = tf + P.latency + P.jitter * np.abs(n[10])
    return delivered, stamp, arrival, p_meas, R_meas


@dataclass(frozen=True)
class FrameQueue:
    """Frames captured and not yet handed to the estimator (``VehicleSession.pending``).

    A ring over the batch's common frame numbers: frame ``f`` lives in slot ``f % cap``.
    ``head`` (B,) is each run's next frame to hand over; dropped frames never enter the
    sequential queue, here they are slots with ``ok = False`` that every pop steps over.
    """

    ok: BoolArray  # (cap, B) delivered
    stamp: FloatArray  # (cap, B)
    avail: FloatArray  # (cap, B)
    p: FloatArray  # (cap, 3, B)
    q: FloatArray  # (cap, 4, B)
    head: IntArray  # (B,)

    @staticmethod
    def empty(cap: int, nb: int) -> FrameQueue:
        return FrameQueue(np.zeros((cap, nb), dtype=bool), np.zeros((cap, nb)),
                          np.zeros((cap, nb)), np.zeros((cap, 3, nb)), np.zeros((cap, 4, nb)),
                          np.zeros(nb, dtype=np.intp))

    @property
    def cap(self) -> int:
        return int(self.ok.shape[0])

    def grown(self, first: int, last: int) -> FrameQueue:
        """A queue twice as large holding frames ``first .. last`` at their new slots."""
        cap, new = self.cap, 2 * self.cap
        g = FrameQueue.empty(new, self.head.size)
        frames = np.arange(first, last + 1)
        for name in ("ok", "stamp", "avail", "p", "q"):
            getattr(g, name)[frames % new] = getattr(self, name)[frames % cap]
        return dataclasses.replace(g, head=self.head.copy())


@dataclass(frozen=True)
class EstimatorRows:
    """Every run's :class:`~quadnn_core.estimation.EstimatorState` (``stamp`` NaN = None)."""

    stamp: FloatArray  # (B,)
    p: FloatArray  # (3, B)
    R: FloatArray  # (9, B)
    v: FloatArray  # (3, B)
    Omega: FloatArray  # (3, B)
    valid: BoolArray  # (B,) velocity_valid
    counts: NDArray[np.int64]  # (len(REASONS), B)

    @staticmethod
    def empty(nb: int) -> EstimatorRows:
        return EstimatorRows(np.full(nb, np.nan), np.zeros((3, nb)),
                             np.tile(np.eye(3).reshape(9, 1), (1, nb)), np.zeros((3, nb)),
                             np.zeros((3, nb)), np.zeros(nb, dtype=bool),
                             np.zeros((len(REASONS), nb), dtype=np.int64))

    def counts_of(self, b: int) -> dict[str, int]:
        """Run ``b``'s rejection counts as :attr:`PoseEstimator.counts` gives them."""
        return {r: int(self.counts[i, b]) for i, r in enumerate(REASONS)}


def estimator_update(P: SensingParams, E: EstimatorRows, m: BoolArray, stamp: FloatArray,
                     p: FloatArray, q: FloatArray) -> tuple[EstimatorRows, BoolArray]:
    """:func:`~quadnn_core.estimation.estimator_step` for the runs ``m`` (one frame each).

    Returns the new state and which runs accepted the frame (used, possibly after a reset).
    """
    counts = E.counts.copy()

    def count(reason: str, mask: BoolArray) -> None:
        counts[REASON_ROW[reason]] += mask

    fin = np.isfinite(stamp) & np.isfinite(p).all(axis=0) & np.isfinite(q).all(axis=0)
    count("nonfinite", m & ~fin)
    live = m & fin
    norm = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    bad_q = live & ~(np.abs(norm - 1.0) <= P.max_qerr)
    count("quat_norm", bad_q)
    live &= ~bad_q
    Rk = quat_to_rot_rows(q / norm)
    first = live & np.isnan(E.stamp)
    has = live & ~first
    dt = stamp - E.stamp
    jump = has & (dt < -P.max_dt)
    rest = has & ~jump
    ooo = rest & (dt < 0.0)
    rest &= ~ooo
    dup = rest & (dt < P.min_dt)
    rest &= ~dup
    gap = rest & (dt > P.max_dt)
    rest &= ~gap
    count("time_jump_back", jump)
    count("out_of_order", ooo)
    count("duplicate", dup)
    count("gap", gap)
    reset = first | jump | gap
    dp = p - E.p
    speed = np.sqrt(dp[0] * dp[0] + dp[1] * dp[1] + dp[2] * dp[2]) / dt
    out_p = rest & ~(speed <= P.max_speed)
    count("outlier_position", out_p)
    rest &= ~out_p
    # relative rotation in the body frame at t_{k-1}: R_k = R_{k-1} exp(S(phi))
    phi = logm_rows(tmatmul_rows(E.R, Rk))
    rate = np.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]) / dt
    out_a = rest & ~(rate <= P.max_rate)
    count("outlier_attitude", out_a)
    ok = rest & ~out_a
    v_raw = dp / dt
    O_raw = phi / dt
    a = P.alpha
    filt = ok & E.valid
    v_k = np.where(filt, a * v_raw + (1.0 - a) * E.v, v_raw)
    O_k = np.where(filt, a * O_raw + (1.0 - a) * E.Omega, O_raw)
    acc = reset | ok
    new = EstimatorRows(
        stamp=np.where(acc, stamp, E.stamp),
        p=np.where(acc, p, E.p),
        R=np.where(acc, Rk, E.R),
        v=np.where(reset, 0.0, np.where(ok, v_k, E.v)),
        Omega=np.where(reset, 0.0, np.where(ok, O_k, E.Omega)),
        valid=np.where(reset, False, ok | E.valid),
        counts=counts,
    )
    return new, acc
