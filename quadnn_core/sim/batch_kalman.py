"""The model-based estimator (``estimator.kind: kalman``) of :mod:`quadnn_core.sim.batch`.

The filters are :mod:`quadnn_core.kalman`'s kernels on ``(B,)`` rows (:mod:`quadnn_core.ops`),
called in the order :class:`~quadnn_core.kalman.KalmanEstimator` calls them; here live only
the batch's containers: the filters' states, the commands every run has seen (the runs tick
together, so one list of tick times serves all) and which runs fly the filter. A run's pose
stamps, hence the pieces between a capture and a tick, are its own: the kernels take them per
row, a piece of zero length leaving a row as it is. The gate is the finite differences'
(:func:`~quadnn_core.sim.batch_sensing.estimator_update`), as ``KalmanEstimator.gate``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from quadnn_core.controllers.base import Controller
from quadnn_core.estimation import EstimatorParams
from quadnn_core.kalman import (
    KalmanConstants,
    KalmanModel,
    KalmanState,
    advance,
    filter_update,
)
from quadnn_core.ops import ROWS, rows_of
from quadnn_core.sim.batch_sensing import EstimatorRows

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.intp]

#: :attr:`CommandRows.lo` of a run that has seen no command.
NONE = np.iinfo(np.intp).max


class CommandRows:
    """Every run's held commands (:class:`~quadnn_core.kalman.HeldCommands` on rows).

    Entry ``i`` (global index ``base + i``) is the command of the tick at ``t[i]`` s: ``T[i]``
    (B,) N and ``tau[i]`` (3, B) N m. Run ``b`` holds the entries from ``lo[b]`` on (the one in
    force at its filters' time, then those sent since), as its ``SentCommands`` deque would.
    """

    def __init__(self, nb: int) -> None:
        self.t: list[float] = []
        self.T: list[FloatArray] = []
        self.tau: list[FloatArray] = []
        self.base = 0
        self.lo: IntArray = np.full(nb, NONE, dtype=np.intp)

    def observe(self, t: float, T: FloatArray, tau: FloatArray, m: BoolArray) -> None:
        """The command every run sends at tick ``t`` (s); the runs ``m`` observe it."""
        g = self.base + len(self.t)
        self.t.append(t)
        self.T.append(np.array(T, dtype=np.float64))
        self.tau.append(np.array(tau, dtype=np.float64))
        self.lo = np.where(m & (self.lo == NONE), g, self.lo)
        drop = min(int(self.lo.min()), g) - self.base  # entries no run holds any more
        if drop > 0:
            del self.t[:drop], self.T[:drop], self.tau[:drop]
            self.base += drop

    def entries(self) -> Iterator[tuple[float, Any, Any, Any]]:
        lo = self.lo
        for i in range(max(0, int(lo.min()) - self.base), len(self.t)):
            yield self.t[i], self.T[i], self.tau[i], lo <= self.base + i

    def prune(self, t: Any, m: Any) -> None:
        if not self.t:
            return
        latest = np.searchsorted(np.array(self.t), t, side="right") - 1 + self.base
        newer = np.minimum(latest, self.base + len(self.t) - 1)  # the last entry stays
        self.lo = np.where(m & (self.lo != NONE) & (newer > self.lo), newer, self.lo)

    def take(self, idx: IntArray) -> CommandRows:
        out = CommandRows(0)
        out.t, out.base, out.lo = list(self.t), self.base, self.lo[idx]
        out.T = [a[idx] for a in self.T]
        out.tau = [a[:, idx] for a in self.tau]
        return out


def _take_state(f: KalmanState, idx: IntArray) -> KalmanState:
    """``f`` restricted to the runs ``idx``."""
    return KalmanState(f.t[idx], *([c[idx] for c in comps] for comps in f[1:]))


@dataclass
class KalmanRows:
    """The filters of the runs that fly them (``on``), their constants and commands."""

    k: KalmanConstants  # (B,) rows
    on: BoolArray  # (B,) estimator.kind == "kalman"
    f: KalmanState  # (B,) rows; NaN time: not started
    held: CommandRows

    @staticmethod
    def build(estimators: Sequence[EstimatorParams],
              controllers: Sequence[Callable[[], Controller]]) -> KalmanRows | None:
        """The rows of a batch (None: no run flies the filter); each run's model is the one
        its law believes, as ``ControlLoop`` gives it (``controllers``: each run's factory,
        called only when some run flies the filter)."""
        on = np.array([e.kind == "kalman" for e in estimators])
        if not on.any():
            return None
        nb = on.size
        k = rows_of([KalmanConstants.of(e, KalmanModel.for_controller(c()))
                     for e, c in zip(estimators, controllers, strict=True)])
        idle = KalmanState.idle()
        f = KalmanState(np.full(nb, idle.t), *([np.full(nb, c) for c in comps]
                                                for comps in idle[1:]))
        return KalmanRows(k, on, f, CommandRows(nb))

    def take(self, idx: IntArray) -> KalmanRows:
        return KalmanRows(_take_constants(self.k, idx), self.on[idx], _take_state(self.f, idx),
                          self.held.take(idx))

    def update(self, E0: EstimatorRows, E: EstimatorRows, acc: BoolArray,
               stamp: FloatArray) -> None:
        """``KalmanEstimator.update`` after the gate went from ``E0`` to ``E`` (the runs
        ``acc`` accepted a pose stamped ``stamp``)."""
        mine = acc & self.on
        if not mine.any():
            return
        f = self.f
        restart = mine & ((f.t != f.t) | ~E.valid)  # not started, first pose or a reset
        self.f = filter_update(self.k, f, self.held, restart, mine & ~restart, stamp,
                               E0.stamp, E.p, E0.R, E.R, E.v, E.Omega, ROWS)

    def estimate(self, t: float, E: EstimatorRows
                 ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """``estimate(t)`` of every run: ``(p (3, B), v, R (9, B), Omega)``, the filters
        predicted to the tick for the runs that fly them, the gate's differences else."""
        f = advance(self.k, self.f, self.held, t, self.on & (self.f.t == self.f.t), ROWS,
                    covariance=False)
        on = self.on
        if on.all():
            return np.array(f.x[0:3]), np.array(f.x[3:6]), np.array(f.R), np.array(f.w[0:3])
        return (np.where(on, f.x[0:3], E.p), np.where(on, f.x[3:6], E.v),
                np.where(on, f.R, E.R), np.where(on, f.w[0:3], E.Omega))

    def observe(self, t: float, T: FloatArray, tau: FloatArray, has: BoolArray | None) -> None:
        """The tick's command (``ControlLoop._emit``): sent by the runs with an estimate."""
        self.held.observe(t, T, tau, self.on if has is None else self.on & has)


def _take_constants(k: KalmanConstants, idx: IntArray) -> KalmanConstants:
    """``k`` restricted to the runs ``idx`` (its 3-vectors component by component)."""
    return KalmanConstants(*(tuple(c[idx] for c in v) if isinstance(v, tuple) else v[idx]
                             for v in k))
