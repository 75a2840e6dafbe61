"""Motion-capture sensor model used by the simulator (docs/design.md section 4, "Mocap sensor").

A frame is captured at each multiple of ``1 / rate`` (see :meth:`MocapSensor.next_frame_time` and
:meth:`MocapSensor.frame_after`).
:meth:`MocapSensor.measure` turns the true pose at capture time ``t`` into a :class:`PoseSample`
(or ``None`` for a dropped frame):

- position ``p_meas = p + n_p`` (``n_p ~ N(0, position_noise^2 I)``, NED, m);
- attitude ``R_meas = R expm(S(n_R))`` (``n_R ~ N(0, attitude_noise^2 I)``, a small body-frame
  (FRD) rotation vector; ``attitude_noise`` is given in degrees);
- with probability ``outlier_prob`` the position is displaced by ``outlier_magnitude`` along a
  uniformly random direction (a marker swap or ghost marker; the attitude is left alone);
- with probability ``dropout_prob`` the frame is lost;
- the stamp is the capture time as the mocap reports it, ``t + e_s`` with ``e_s ~ N(0, jitter^2)``
  (``t`` exactly when ``jitter = 0``); the sample reaches the consumer at
  ``available_at = t + latency + |e_a|``, ``e_a ~ N(0, jitter^2)`` (transport jitter only delays).

Every call draws the same fixed set of random numbers from the caller's
:class:`numpy.random.Generator` whatever the parameters, so two sensors with different noise or
dropout settings fed the same generator state see common random numbers. Frames as in
:mod:`quadnn_core`: inertial NED, body FRD.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from quadnn_core.config import param
from quadnn_core.ops import SCALAR, Comps, Ops
from quadnn_core.so3 import expm_c, matmul_c

FloatArray = NDArray[np.float64]

#: A frame whose time lies within this fraction of a period before ``t`` counts as due at ``t``
#: (absorbs the rounding of a simulator clock built by repeated addition).
FRAME_TIME_TOLERANCE = 1e-6


@dataclass(frozen=True)
class MocapParams:
    """Motion-capture stream: rate, noise, timing and faults (docs/design.md section 4)."""

    rate: float = param(100.0, unit="Hz", lo=0.0, lo_open=True, doc="Frame rate of the mocap.")
    position_noise: float = param(
        0.0002, unit="m", lo=0.0, doc="Std of the white position noise, per NED axis.",
    )
    attitude_noise: float = param(
        0.1, unit="deg", lo=0.0,
        doc="Std of each component of the small body-frame rotation vector applied as noise.",
    )
    latency: float = param(
        0.0, unit="s", lo=0.0, doc="Delay from capture to availability of a frame.",
    )
    jitter: float = param(
        0.0, unit="s", lo=0.0,
        doc="Std of the stamp error and of the (non-negative) extra transport delay.",
    )
    dropout_prob: float = param(
        0.0, lo=0.0, hi=1.0, doc="Probability that a frame is lost.",
    )
    outlier_prob: float = param(
        0.0, lo=0.0, hi=1.0, doc="Probability that a delivered frame carries a position outlier.",
    )
    outlier_magnitude: float = param(
        1.0, unit="m", lo=0.0, doc="Size of the position jump of an outlier frame.",
    )


@dataclass(frozen=True)
class PoseSample:
    """One mocap frame.

    Attributes
    ----------
    stamp : capture time as reported by the mocap, s (sim time).
    p : (3,) measured position in {I} (NED), m.
    R : (3, 3) measured rotation body (FRD) -> inertial (NED), orthonormal.
    available_at : sim time at which the frame reaches the consumer, s (``>= stamp`` unless the
        stamp jitter is larger than latency plus transport jitter).
    """

    stamp: float
    p: FloatArray
    R: FloatArray
    available_at: float


class MocapSensor:
    """Motion-capture sensor; stateless apart from its (frozen) parameters.

    Parameters
    ----------
    params : MocapParams
    """

    def __init__(self, params: MocapParams) -> None:
        self.params = params
        self.consts = SensorConstants.of(params)

    @property
    def period(self) -> float:
        """Frame period ``1 / rate``, s."""
        return 1.0 / self.params.rate

    def frame_time(self, k: int) -> float:
        """Capture time of frame ``k``: ``k / rate`` (s), computed by one division."""
        return k / self.params.rate

    def next_frame_time(self, t: float) -> float:
        """Earliest frame time ``k / rate >= t`` (s).

        A frame at most ``FRAME_TIME_TOLERANCE`` periods before ``t`` still counts as due at
        ``t`` (and is returned), so a simulator whose clock carries rounding error does not skip
        it. Frame times are always exact ``k / rate`` values, never accumulated sums.
        """
        k = math.ceil(t * self.params.rate - FRAME_TIME_TOLERANCE)
        return self.frame_time(k)

    def frame_after(self, t: float) -> float:
        """Earliest frame time more than ``FRAME_TIME_TOLERANCE`` periods after ``t`` (s).

        A simulator keeps ``t_next = next_frame_time(t0)``; when its clock reaches ``t_next`` it
        measures and moves on with ``t_next = frame_after(t_next)``, which never drifts.
        """
        k = math.floor(t * self.params.rate + FRAME_TIME_TOLERANCE) + 1
        return self.frame_time(k)

    def available_at(self, sample: PoseSample) -> float:
        """Sim time at which ``sample`` reaches the consumer, s."""
        return sample.available_at

    def measure(
        self, t: float, p: FloatArray, R: FloatArray, rng: np.random.Generator
    ) -> PoseSample | None:
        """Measure the true pose ``(p, R)`` captured at sim time ``t``.

        Parameters
        ----------
        t : capture time, s.
        p : (3,) true position in {I} (NED), m.
        R : (3, 3) true rotation body (FRD) -> inertial (NED).
        rng : the only source of randomness; exactly 2 uniforms and 11 normals are drawn per
            call (also for a dropped frame).

        Returns
        -------
        PoseSample, or ``None`` when the frame is dropped.
        """
        p_true = np.asarray(p, dtype=np.float64)
        R_true = np.asarray(R, dtype=np.float64)
        if p_true.shape != (3,) or R_true.shape != (3, 3):
            raise ValueError(f"expected p (3,) and R (3, 3), got {p_true.shape}, {R_true.shape}")
        u = rng.random(2).tolist()
        n = rng.standard_normal(11).tolist()
        if not u[0] >= self.params.dropout_prob:
            return None
        _, stamp, arrival, p_meas, R_meas = measure_pose(
            self.consts, t, p_true.tolist(), R_true.ravel().tolist(), u, n)
        return PoseSample(stamp=stamp, p=np.array(p_meas), R=np.array(R_meas).reshape(3, 3),
                          available_at=arrival)


class SensorConstants(NamedTuple):
    """:class:`MocapParams` as :func:`measure_pose` takes them (floats or ``(B,)`` rows)."""

    pos_noise: Any  # m
    att_noise: Any  # rad
    latency: Any  # s
    jitter: Any  # s
    dropout: Any
    outlier_prob: Any
    outlier_mag: Any  # m

    @staticmethod
    def of(p: MocapParams) -> SensorConstants:
        return SensorConstants(p.position_noise, math.radians(p.attitude_noise), p.latency,
                               p.jitter, p.dropout_prob, p.outlier_prob, p.outlier_magnitude)


def measure_pose(k: SensorConstants, t: Any, p: Comps, R: Comps,
                 u: Comps, n: Comps, ns: Ops = SCALAR
                 ) -> tuple[Any, Any, Any, list[Any], list[Any]]:
    """The sensor model on one frame's draws ``u`` (2 uniforms), ``n`` (11 normals).

    ``p`` NED (3), ``R`` row-major (9), floats or rows. Returns ``(delivered, stamp,
    available_at, p_meas (3), R_meas (9))``; a dropped frame's other values are meaningless.
    """
    delivered = u[0] >= k.dropout
    pn = k.pos_noise
    p_meas = [p[0] + pn * n[0], p[1] + pn * n[1], p[2] + pn * n[2]]
    an = k.att_noise
    R_meas = matmul_c(R, expm_c(an * n[3], an * n[4], an * n[5], ns))
    out = u[1] < k.outlier_prob
    if ns.any(out):  # a position outlier along a uniformly random direction
        d0, d1, d2 = n[6], n[7], n[8]
        norm = ns.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        pos = norm > 0.0
        safe = ns.where(pos, norm, 1.0)
        unit = (ns.where(pos, d0 / safe, 1.0), ns.where(pos, d1 / safe, 0.0),
                ns.where(pos, d2 / safe, 0.0))
        mag = k.outlier_mag
        p_meas = [ns.where(out, p_meas[i] + mag * unit[i], p_meas[i]) for i in range(3)]
    stamp = t + k.jitter * n[9]
    arrival = t + k.latency + k.jitter * ns.abs(n[10])
    return delivered, stamp, arrival, p_meas, R_meas
