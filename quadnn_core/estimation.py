"""Velocity and body-rate estimation from stamped mocap poses (docs/design.md 4).

Used by both the ROS controller node and the simulator. Each accepted pose ``(t_k, p_k, R_k)`` is
differenced against the previous *accepted* pose, as in the paper:

- ``v_k = (p_k - p_{k-1}) / dt`` (NED, m/s);
- ``Omega_k = logm_so3(R_{k-1}^T R_k) / dt`` (body FRD, rad/s; the relative rotation is expressed
  in the body frame at ``t_{k-1}``).

Both are the exact mean over the interval, i.e. the derivative at the interval mid-point to
``O(dt^2)``: a lag of ``dt / 2`` against the latest pose. An optional first-order low-pass
``x_k = alpha x_raw + (1 - alpha) x_{k-1}`` acts on both (``alpha = 1``, the default, is the raw
first difference).

Every sample is validated first, in this order, and a rejected sample never changes the estimate:

========================  =====================================================  ============
reason code               condition                                              outcome
========================  =====================================================  ============
``"nonfinite"``           NaN or inf in the stamp, ``p`` or ``q_xyzw``           rejected
``"quat_norm"``           ``| |q| - 1 | > max_quat_norm_error`` (smaller:         rejected
                          renormalised and used)
``"time_jump_back"``      ``dt < -max_dt`` (source restarted, bag looped)        reset, used
``"out_of_order"``        ``-max_dt <= dt < 0`` (a late frame)                   rejected
``"duplicate"``           ``0 <= dt < min_dt``                                   rejected
``"gap"``                 ``dt > max_dt``                                        reset, used
``"outlier_position"``    ``|p - p_prev| / dt > max_speed``                      rejected
``"outlier_attitude"``    ``|logm(R_prev^T R)| / dt > max_rate``                 rejected
========================  =====================================================  ============

``dt`` is measured from the last accepted stamp. After a reset (and for the very first sample)
the pose is used with zero velocity and body rate and ``velocity_valid = False``; the next good
sample gives a valid difference. Outlier gating always compares with the last accepted pose, so
after a wrong pose has been accepted (the first sample after a reset cannot be gated) the good
poses are rejected until the jump back becomes physically possible in the elapsed time (which
gives one wrong difference) or, at the latest, after ``max_dt`` of rejections, through a
``"gap"`` reset.

The estimator's state is an explicit, immutable :class:`EstimatorState`;
:func:`estimator_step` is the pure update and :class:`PoseEstimator` a small holder with
snapshot/restore/reset. Frames as in :mod:`quadnn_core`: inertial NED, body FRD; quaternions
``[x, y, z, w]`` (see :mod:`quadnn_core.so3`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from quadnn_core.config import ConfigError, param
from quadnn_core.ops import SCALAR, Comps, Ops
from quadnn_core.so3 import logm_any, matmul_c, quat_to_rot_c
from quadnn_core.types import VehicleState

FloatArray = NDArray[np.float64]

#: Every reason code an :class:`EstimateResult` can carry, in the order the checks run.
REASONS: tuple[str, ...] = (
    "nonfinite",
    "quat_norm",
    "time_jump_back",
    "out_of_order",
    "duplicate",
    "gap",
    "outlier_position",
    "outlier_attitude",
)

#: Reason codes whose sample is used after a reset of the differencing (all others reject it).
RESET_REASONS: frozenset[str] = frozenset({"time_jump_back", "gap"})


@dataclass(frozen=True)
class EstimatorParams:
    """Validation limits and filtering of the pose differencing."""

    max_dt: float = param(
        0.1, unit="s", lo=0.0, lo_open=True,
        doc="A stamp more than this after the last accepted one resets the differencing "
            "('gap'); more than this before it resets the estimator ('time_jump_back').",
    )
    min_dt: float = param(
        1e-4, unit="s", lo=0.0, lo_open=True,
        doc="A stamp less than this after the last accepted one is a 'duplicate'.",
    )
    max_speed: float = param(
        20.0, unit="m/s", lo=0.0, lo_open=True,
        doc="Gate: a pose implying a faster motion from the last accepted one is an outlier.",
    )
    max_rate: float = param(
        35.0, unit="rad/s", lo=0.0, lo_open=True,
        doc="Gate: a pose implying a faster rotation from the last accepted one is an outlier.",
    )
    max_quat_norm_error: float = param(
        0.01, lo=0.0, hi=1.0, hi_open=True,
        doc="Quaternions with | |q| - 1 | up to this are renormalised, beyond it rejected.",
    )
    velocity_filter: float = param(
        1.0, lo=0.0, hi=1.0, lo_open=True,
        doc="alpha of the low-pass x = alpha x_raw + (1 - alpha) x_prev on v and Omega; "
            "1 = raw first difference (the paper). 0 would hold the estimate at zero forever.",
    )

    kind: str = param(
        "differences", choices=("differences", "kalman"), read_only=True,
        doc="'differences': the paper's finite differences (below); 'kalman': the model-based "
            "filter of quadnn_core.kalman, driven by the commands sent.",
    )
    latency: float = param(
        0.0, unit="s", lo=0.0, hi=1.0,
        doc="kalman: a pose stamped s was captured at s - latency (0: stamps are capture "
            "times); the estimate is predicted from the capture to the tick.",
    )
    position_noise: float = param(
        2e-4, unit="m", lo=0.0, lo_open=True,
        doc="kalman: mocap position noise, std per axis (the mocap model's position_noise).",
    )
    attitude_noise: float = param(
        0.1, unit="deg", lo=0.0, lo_open=True,
        doc="kalman: mocap attitude noise, std per axis (the mocap model's attitude_noise).",
    )
    stamp_jitter: float = param(
        0.0, unit="s", lo=0.0,
        doc="kalman: std of the pose stamps' error (the mocap model's jitter); a stamp off by "
            "dt puts the pose v dt off, so it adds (jitter |v|)^2 / 3 per axis to the noise.",
    )
    accel_noise: float = param(
        0.1, unit="m/s^2/sqrt(Hz)", lo=0.0, lo_open=True,
        doc="kalman: white acceleration the model misses (gusts, rotor transients).",
    )
    disturbance_noise: float = param(
        2.0, unit="m/s^3/sqrt(Hz)", lo=0.0, lo_open=True,
        doc="kalman: random walk of the lumped acceleration disturbance (wind, mass error).",
    )
    angular_accel_noise: float = param(
        5.0, unit="rad/s^2/sqrt(Hz)", lo=0.0, lo_open=True,
        doc="kalman: white angular acceleration the model misses.",
    )
    angular_disturbance_noise: float = param(
        50.0, unit="rad/s^3/sqrt(Hz)", lo=0.0, lo_open=True,
        doc="kalman: random walk of the angular acceleration disturbance.",
    )

    def __post_init__(self) -> None:
        if self.min_dt >= self.max_dt:
            raise ConfigError(
                "", "min_dt", f"must be below max_dt = {self.max_dt} s, got {self.min_dt} s"
            )


def _frozen(a: FloatArray) -> FloatArray:
    out = np.array(a, dtype=np.float64)
    out.setflags(write=False)
    return out


def _zero_counts() -> dict[str, int]:
    return dict.fromkeys(REASONS, 0)


@dataclass(frozen=True, eq=False)
class EstimatorState:
    """Everything :func:`estimator_step` remembers (immutable; arrays are read-only).

    Attributes
    ----------
    stamp : last accepted stamp, s; ``None`` before the first sample and after :meth:`reset`.
    p : (3,) last accepted position, NED, m.
    R : (3, 3) last accepted rotation body (FRD) -> NED.
    v : (3,) velocity estimate, NED, m/s (zero until ``velocity_valid``).
    Omega : (3,) body-rate estimate, FRD, rad/s (zero until ``velocity_valid``).
    velocity_valid : whether ``v`` and ``Omega`` come from a difference since the last reset.
    n_accepted : number of samples accepted (including those accepted after a reset).
    counts : number of samples per reason code (all of :data:`REASONS`, zeros included).
    """

    stamp: float | None = None
    p: FloatArray = field(default_factory=lambda: _frozen(np.zeros(3)))
    R: FloatArray = field(default_factory=lambda: _frozen(np.eye(3)))
    v: FloatArray = field(default_factory=lambda: _frozen(np.zeros(3)))
    Omega: FloatArray = field(default_factory=lambda: _frozen(np.zeros(3)))
    velocity_valid: bool = False
    n_accepted: int = 0
    counts: dict[str, int] = field(default_factory=_zero_counts)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, EstimatorState):
            return NotImplemented
        return (
            self.stamp == other.stamp
            and np.array_equal(self.p, other.p)
            and np.array_equal(self.R, other.R)
            and np.array_equal(self.v, other.v)
            and np.array_equal(self.Omega, other.Omega)
            and self.velocity_valid == other.velocity_valid
            and self.n_accepted == other.n_accepted
            and self.counts == other.counts
        )

    __hash__ = None  # type: ignore[assignment]

    def copy(self) -> EstimatorState:
        """An independent copy (the counts dict is copied too)."""
        return dataclasses.replace(self, counts=dict(self.counts))

    def vehicle_state(self) -> VehicleState | None:
        """The estimate as a :class:`VehicleState` (fresh arrays), ``None`` without a pose."""
        if self.stamp is None:
            return None
        return VehicleState(self.p.copy(), self.v.copy(), self.R.copy(), self.Omega.copy())


@dataclass(frozen=True)
class EstimateResult:
    """Outcome of one :func:`estimator_step`.

    Attributes
    ----------
    accepted : the sample was used (possibly after a reset, see ``reason``).
    reason : ``None`` for a nominal sample, else one of :data:`REASONS`.
    state : estimate from the latest accepted sample (``None`` if there is none yet).
    velocity_valid : ``state.v`` and ``state.Omega`` come from a difference since the last reset.
    detail : human text naming the offending field and value and what was expected ("" if
        there is nothing to say).
    """

    accepted: bool
    reason: str | None
    state: VehicleState | None
    velocity_valid: bool
    detail: str


def _count(state: EstimatorState, reason: str) -> dict[str, int]:
    counts = dict(state.counts)
    counts[reason] = counts.get(reason, 0) + 1
    return counts


def _reject(
    state: EstimatorState, reason: str, detail: str
) -> tuple[EstimatorState, EstimateResult]:
    new = dataclasses.replace(state, counts=_count(state, reason))
    return new, EstimateResult(False, reason, new.vehicle_state(), new.velocity_valid, detail)


def _first_nonfinite(stamp: float, p: FloatArray, q: FloatArray) -> str | None:
    if not math.isfinite(stamp):
        return f"stamp = {stamp!r} s is not finite (expected a finite time)"
    for name, arr, what in (("p", p, "a finite NED position, m"),
                            ("q_xyzw", q, "a finite unit quaternion [x, y, z, w]")):
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            i = int(bad[0])
            return f"{name}[{i}] = {float(arr[i])!r} is not finite (expected {what})"
    return None


class EstimatorConstants(NamedTuple):
    """:class:`EstimatorParams` as :func:`estimator_kernel` takes them (floats or rows)."""

    max_dt: Any
    min_dt: Any
    max_speed: Any
    max_rate: Any
    max_qerr: Any
    alpha: Any

    @staticmethod
    def of(p: EstimatorParams) -> EstimatorConstants:
        return EstimatorConstants(p.max_dt, p.min_dt, p.max_speed, p.max_rate,
                                  p.max_quat_norm_error, p.velocity_filter)


#: :attr:`EstimatorUpdate.code` of a nominal sample; other codes index :data:`REASONS`.
NOMINAL = -1
_CODE = {r: i for i, r in enumerate(REASONS)}


class EstimatorUpdate(NamedTuple):
    """What :func:`estimator_kernel` decided for one pose (floats or rows)."""

    code: Any  # NOMINAL or the index in REASONS of the first check that fired
    accepted: Any  # used, possibly after a reset
    stamp: Any  # the new state: last accepted stamp (NaN: none), s
    p: list[Any]
    R: list[Any]
    v: list[Any]
    Omega: list[Any]
    valid: Any
    norm: Any  # what the checks measured: quaternion norm, dt (s), distance (m), ...
    dt: Any
    distance: Any
    speed: Any
    angle: Any
    rate: Any


def estimator_kernel(k: EstimatorConstants, last_stamp: Any, last_p: Comps,
                     last_R: Comps, last_v: Comps, last_O: Comps,
                     valid: Any, stamp: Any, p: Comps, q: Comps,
                     ns: Ops = SCALAR) -> EstimatorUpdate:
    """The checks of the module table and the differencing, in that order, on one pose.

    ``last_*`` the state (``last_stamp`` NaN before the first pose), ``R`` row-major (9), ``p``
    NED (3), ``q`` ``[x, y, z, w]``; floats (one estimator) or rows (one per run of a batch).
    """
    isf, where = ns.isfinite, ns.where
    fin = (isf(stamp) & isf(p[0]) & isf(p[1]) & isf(p[2]) & isf(q[0]) & isf(q[1]) & isf(q[2])
           & isf(q[3]))
    q0, q1, q2, q3 = q
    norm = ns.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    live = fin & (ns.abs(norm - 1.0) <= k.max_qerr)
    nq = where(norm > 0.0, norm, 1.0)
    R_k = quat_to_rot_c(q0 / nq, q1 / nq, q2 / nq, q3 / nq)
    has = live & (last_stamp == last_stamp)  # a previous pose (NaN: none)
    first = live & (last_stamp != last_stamp)
    dt = stamp - last_stamp
    jump = has & (dt < -k.max_dt)
    ooo = has & (dt < 0.0) & (dt >= -k.max_dt)
    dup = has & (dt >= 0.0) & (dt < k.min_dt)
    gap = has & (dt > k.max_dt)
    normal = has & (dt >= k.min_dt) & (dt <= k.max_dt)
    dts = where(dt > 0.0, dt, 1.0)
    dp = [p[0] - last_p[0], p[1] - last_p[1], p[2] - last_p[2]]
    distance = ns.sqrt(dp[0] * dp[0] + dp[1] * dp[1] + dp[2] * dp[2])
    speed = distance / dts
    ok_p = normal & (speed <= k.max_speed)
    # relative rotation in the body frame at t_{k-1}: R_k = R_{k-1} exp(S(phi))
    phi = logm_any(matmul_c(last_R, R_k, transpose_a=True), ns)
    angle = ns.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
    rate = angle / dts
    ok = ok_p & (rate <= k.max_rate)
    C = _CODE
    code = where(fin, where(live, where(jump, C["time_jump_back"], where(ooo, C["out_of_order"],
           where(dup, C["duplicate"], where(gap, C["gap"], where(
               normal & (speed > k.max_speed), C["outlier_position"],
               where(ok_p & (rate > k.max_rate), C["outlier_attitude"], NOMINAL)))))),
           C["quat_norm"]), C["nonfinite"])
    reset = first | jump | gap
    acc = reset | ok
    a = k.alpha
    filt = ok & valid
    v_new, O_new = [], []
    for i in range(3):
        v_raw, O_raw = dp[i] / dts, phi[i] / dts
        v_k = where(filt, a * v_raw + (1.0 - a) * last_v[i], v_raw)
        O_k = where(filt, a * O_raw + (1.0 - a) * last_O[i], O_raw)
        v_new.append(where(reset, 0.0, where(ok, v_k, last_v[i])))
        O_new.append(where(reset, 0.0, where(ok, O_k, last_O[i])))
    return EstimatorUpdate(
        code, acc, where(acc, stamp, last_stamp), [where(acc, p[i], last_p[i]) for i in range(3)],
        [where(acc, R_k[i], last_R[i]) for i in range(9)], v_new, O_new,
        where(reset, False, ok | valid), norm, dt, distance, speed, angle, rate)


def estimator_step(
    params: EstimatorParams, state: EstimatorState, stamp: float, p: FloatArray,
    q_xyzw: FloatArray,
) -> tuple[EstimatorState, EstimateResult]:
    """Validate one stamped pose and update the estimate (pure: returns the new state).

    :func:`estimator_kernel` on floats, with the reason explained in words.

    Parameters
    ----------
    params : limits and filter.
    state : estimator state before the sample.
    stamp : capture time of the pose, s.
    p : (3,) position in {I} (NED), m.
    q_xyzw : (4,) attitude quaternion ``[x, y, z, w]``, body (FRD) -> NED.

    Returns
    -------
    (new_state, result). A rejected sample changes only ``counts``.

    Raises
    ------
    ValueError
        If ``p`` or ``q_xyzw`` has the wrong shape (a programming error, not bad data).
    """
    p_k = np.asarray(p, dtype=np.float64)
    q = np.asarray(q_xyzw, dtype=np.float64)
    if p_k.shape != (3,) or q.shape != (4,):
        raise ValueError(f"expected p (3,) and q_xyzw (4,), got {p_k.shape} and {q.shape}")
    t_k = float(stamp)
    last = state.stamp
    u = estimator_kernel(
        EstimatorConstants.of(params), math.nan if last is None else last, state.p.tolist(),
        state.R.ravel().tolist(), state.v.tolist(), state.Omega.tolist(), state.velocity_valid,
        t_k, p_k.tolist(), q.tolist())
    reason = None if u.code == NOMINAL else REASONS[u.code]
    if not u.accepted:
        assert reason is not None
        return _reject(state, reason, _explain(params, reason, u, t_k, last, p_k, q, state))
    notes = []
    if u.norm != 1.0:
        notes.append(f"q_xyzw norm {u.norm:.6g} renormalised")
    if last is None:
        notes.append("first sample since reset: no velocity or body rate yet")
    elif reason == "time_jump_back":
        notes.append(f"stamp {t_k!r} s is {-u.dt:.6g} s before the last accepted stamp {last!r} "
                     f"s (more than max_dt = {params.max_dt:g} s): estimator reset")
    elif reason == "gap":
        notes.append(f"stamp {t_k!r} s is {u.dt:.6g} s after the last accepted stamp {last!r} s "
                     f"(more than max_dt = {params.max_dt:g} s): differencing reset")
    counts = state.counts if reason is None else _count(state, reason)
    new = EstimatorState(
        stamp=t_k, p=_frozen(p_k), R=_frozen(np.array(u.R).reshape(3, 3)),
        v=_frozen(np.array(u.v)), Omega=_frozen(np.array(u.Omega)), velocity_valid=bool(u.valid),
        n_accepted=state.n_accepted + 1, counts=dict(counts))
    return new, EstimateResult(True, reason, new.vehicle_state(), new.velocity_valid,
                               "; ".join(notes))


def _explain(params: EstimatorParams, reason: str, u: EstimatorUpdate, t_k: float,
             last: float | None, p_k: FloatArray, q: FloatArray, state: EstimatorState) -> str:
    """The words of a rejection: the offending field and value, and what was expected."""
    if reason == "nonfinite":
        return _first_nonfinite(t_k, p_k, q) or "non-finite sample"
    if reason == "quat_norm":
        err = abs(u.norm - 1.0)
        return (f"q_xyzw norm {u.norm:.6g} differs from 1 by {err:.3g} "
                f"(expected at most max_quat_norm_error = {params.max_quat_norm_error:g})")
    if reason == "out_of_order":
        return (f"stamp {t_k!r} s is {-u.dt:.6g} s before the last accepted stamp {last!r} s "
                f"(expected increasing stamps)")
    if reason == "duplicate":
        return (f"stamp {t_k!r} s is only {u.dt:.3g} s after the last accepted stamp {last!r} s "
                f"(expected at least min_dt = {params.min_dt:g} s)")
    if reason == "outlier_position":
        return (f"p = {p_k.tolist()} m moved {u.distance:.6g} m in {u.dt:.6g} s from "
                f"the last accepted p = {state.p.tolist()} m: {u.speed:.6g} m/s "
                f"(expected at most max_speed = {params.max_speed:g} m/s)")
    return (f"q_xyzw = {q.tolist()} turned {math.degrees(u.angle):.4g} deg in {u.dt:.6g} s "
            f"from the last accepted attitude: {u.rate:.6g} rad/s "
            f"(expected at most max_rate = {params.max_rate:g} rad/s)")


class PoseEstimator:
    """Holder of an :class:`EstimatorState` updated by :func:`estimator_step`.

    Parameters
    ----------
    params : EstimatorParams
    """

    def __init__(self, params: EstimatorParams) -> None:
        self.params = params
        self._state = EstimatorState()

    @property
    def state(self) -> EstimatorState:
        """The current state (immutable; use :meth:`snapshot` for an independent copy)."""
        return self._state

    @property
    def counts(self) -> dict[str, int]:
        """Samples per reason code since construction or :meth:`reset` (a copy)."""
        return dict(self._state.counts)

    def estimate(self, t: float | None = None) -> VehicleState | None:
        """Estimate from the latest accepted sample, ``None`` if there is none (``t``, the
        time it is asked for, is not used: the differences are not predicted)."""
        return self._state.vehicle_state()

    def snapshot(self) -> EstimatorState:
        """An independent copy of the state, for :meth:`restore`."""
        return self._state.copy()

    def restore(self, state: EstimatorState) -> None:
        """Continue from ``state`` (copied, so later changes to it do not leak in)."""
        self._state = state.copy()

    def reset(self) -> None:
        """Forget everything, counts included."""
        self._state = EstimatorState()

    def update(self, stamp: float, p: FloatArray, q_xyzw: FloatArray) -> EstimateResult:
        """Feed one stamped pose; see :func:`estimator_step` and the module docstring."""
        self._state, result = estimator_step(self.params, self._state, stamp, p, q_xyzw)
        return result
