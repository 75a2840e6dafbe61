"""Mocap frames and pose differencing of :mod:`quadnn_core.sim.batch`, batch on the last axis.

The sensor model (:func:`~quadnn_core.sensing.measure_pose`) and the estimator
(:func:`~quadnn_core.estimation.estimator_kernel`) are the sequential kernels on rows; here
live only the batch's containers: the per-run random draws, the queue of
:class:`~quadnn_core.sim.session.VehicleSession` (``pending`` / ``frames_available``) as a ring,
and the estimators' states. Frames as in :mod:`quadnn_core`: inertial NED, body FRD,
quaternions ``[x, y, z, w]``.

Randomness: ``measure`` draws exactly ``random(2)`` then ``standard_normal(11)`` from the run's
sensor generator per frame, whatever the state (also for a dropped frame). The draws do not
depend on the flight, so :class:`SensorDraws` takes them ahead, ``block`` frames at a time, with
the same calls in the same order: the stream each run consumes is the sequential one.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from quadnn_core.estimation import REASONS, EstimatorConstants, EstimatorParams, estimator_kernel
from quadnn_core.ops import ROWS, rows_of
from quadnn_core.sensing import MocapParams, SensorConstants, measure_pose

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.intp]

_DRAWS = 13  # 2 uniforms + 11 normals per frame


@dataclass(frozen=True)
class SensingParams:
    """Mocap and estimator constants of every run, each ``(B,)``."""

    sensor: SensorConstants
    est: EstimatorConstants

    @staticmethod
    def build(mocap: Sequence[MocapParams], est: Sequence[EstimatorParams]) -> SensingParams:
        return SensingParams(rows_of([SensorConstants.of(m) for m in mocap]),
                             rows_of([EstimatorConstants.of(e) for e in est]))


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


def measure(P: SensingParams, tf: float, p: FloatArray, R: FloatArray, u: FloatArray
            ) -> tuple[BoolArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """:func:`~quadnn_core.sensing.measure_pose` of every run at capture time ``tf``.

    ``p`` (3, B) and ``R`` (9, B) the true pose, ``u`` (13, B) the frame's draws. Returns
    ``(delivered, stamp, available_at, p_meas (3, B), R_meas (9, B))``.
    """
    delivered, stamp, arrival, p_m, R_m = measure_pose(P.sensor, tf, p, R, u[0:2], u[2:], ROWS)
    return delivered, stamp, arrival, np.array(p_m), np.array(R_m)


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
    """:func:`~quadnn_core.estimation.estimator_kernel` for the runs ``m`` (one frame each).

    Returns the new state and which runs accepted the frame (used, possibly after a reset).
    """
    u = estimator_kernel(P.est, E.stamp, E.p, E.R, E.v, E.Omega, E.valid, stamp, p, q, ROWS)
    counts = E.counts.copy()
    for i in range(len(REASONS)):
        counts[i] += m & (u.code == i)
    acc = m & u.accepted
    new = EstimatorRows(
        stamp=np.where(acc, u.stamp, E.stamp),
        p=np.where(acc, np.array(u.p), E.p),
        R=np.where(acc, np.array(u.R), E.R),
        v=np.where(m, np.array(u.v), E.v),
        Omega=np.where(m, np.array(u.Omega), E.Omega),
        valid=np.where(m, u.valid, E.valid),
        counts=counts,
    )
    return new, acc
