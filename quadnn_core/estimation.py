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

import numpy as np
from numpy.typing import NDArray

from quadnn_core.config import ConfigError, param
from quadnn_core.so3 import logm_so3, quat_to_rot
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


def estimator_step(
    params: EstimatorParams, state: EstimatorState, stamp: float, p: FloatArray,
    q_xyzw: FloatArray,
) -> tuple[EstimatorState, EstimateResult]:
    """Validate one stamped pose and update the estimate (pure: returns the new state).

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

    msg = _first_nonfinite(t_k, p_k, q)
    if msg is not None:
        return _reject(state, "nonfinite", msg)

    norm = math.hypot(*(float(c) for c in q))  # overflow-safe
    norm_error = abs(norm - 1.0)
    if not norm_error <= params.max_quat_norm_error:
        return _reject(
            state, "quat_norm",
            f"q_xyzw norm {norm:.6g} differs from 1 by {norm_error:.3g} "
            f"(expected at most max_quat_norm_error = {params.max_quat_norm_error:g})",
        )
    notes = []
    if norm != 1.0:
        notes.append(f"q_xyzw norm {norm:.6g} renormalised")
    R_k = quat_to_rot(q / norm)

    reset_reason: str | None = None
    if state.stamp is None:
        notes.append("first sample since reset: no velocity or body rate yet")
    else:
        with np.errstate(over="ignore", invalid="ignore"):
            dt = t_k - state.stamp
        last = state.stamp
        if dt < -params.max_dt:
            reset_reason = "time_jump_back"
            notes.append(
                f"stamp {t_k!r} s is {-dt:.6g} s before the last accepted stamp {last!r} s "
                f"(more than max_dt = {params.max_dt:g} s): estimator reset"
            )
        elif dt < 0.0:
            return _reject(
                state, "out_of_order",
                f"stamp {t_k!r} s is {-dt:.6g} s before the last accepted stamp {last!r} s "
                f"(expected increasing stamps)",
            )
        elif dt < params.min_dt:
            return _reject(
                state, "duplicate",
                f"stamp {t_k!r} s is only {dt:.3g} s after the last accepted stamp {last!r} s "
                f"(expected at least min_dt = {params.min_dt:g} s)",
            )
        elif dt > params.max_dt:
            reset_reason = "gap"
            notes.append(
                f"stamp {t_k!r} s is {dt:.6g} s after the last accepted stamp {last!r} s "
                f"(more than max_dt = {params.max_dt:g} s): differencing reset"
            )

    if state.stamp is None or reset_reason is not None:
        counts = state.counts if reset_reason is None else _count(state, reset_reason)
        new = EstimatorState(
            stamp=t_k, p=_frozen(p_k), R=_frozen(R_k), velocity_valid=False,
            n_accepted=state.n_accepted + 1, counts=dict(counts),
        )
        return new, EstimateResult(
            True, reset_reason, new.vehicle_state(), False, "; ".join(notes)
        )

    with np.errstate(over="ignore", invalid="ignore"):  # huge but finite jumps give inf
        dp = p_k - state.p
        distance = float(np.linalg.norm(dp))
    speed = distance / dt
    if not speed <= params.max_speed:
        return _reject(
            state, "outlier_position",
            f"p = {p_k.tolist()} m moved {distance:.6g} m in {dt:.6g} s from "
            f"the last accepted p = {state.p.tolist()} m: {speed:.6g} m/s "
            f"(expected at most max_speed = {params.max_speed:g} m/s)",
        )
    # Relative rotation in the body frame at t_{k-1}: R_k = R_{k-1} exp(S(phi)).
    phi = logm_so3(state.R.T @ R_k)
    angle = float(np.linalg.norm(phi))
    rate = angle / dt
    if not rate <= params.max_rate:
        return _reject(
            state, "outlier_attitude",
            f"q_xyzw = {q.tolist()} turned {math.degrees(angle):.4g} deg in {dt:.6g} s from the "
            f"last accepted attitude: {rate:.6g} rad/s "
            f"(expected at most max_rate = {params.max_rate:g} rad/s)",
        )

    v_raw = dp / dt
    Omega_raw = phi / dt
    if state.velocity_valid:
        a = params.velocity_filter
        v_k = a * v_raw + (1.0 - a) * state.v
        Omega_k = a * Omega_raw + (1.0 - a) * state.Omega
    else:
        v_k, Omega_k = v_raw, Omega_raw
    new = EstimatorState(
        stamp=t_k, p=_frozen(p_k), R=_frozen(R_k), v=_frozen(v_k), Omega=_frozen(Omega_k),
        velocity_valid=True, n_accepted=state.n_accepted + 1, counts=dict(state.counts),
    )
    return new, EstimateResult(True, None, new.vehicle_state(), True, "; ".join(notes))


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
