"""Stale-mocap failsafe: a small state machine shared by the simulator and the controller node.

Frames: NED inertial, FRD body, ``R`` body -> NED (see :mod:`quadnn_core`).

States and transitions (times from the node/sim clock, frames by their stamps):

- ``NOMINAL`` -> ``HOLD`` when the newest accepted pose is older than ``stale_timeout``
  (default 100 ms = 10 missed frames at 100 Hz). In HOLD the law is not stepped (adaptation
  frozen) and the thrust is ``(1 - descent_fraction)`` times the recent hover thrust (a low-pass
  of the law's thrust), a gentle open-loop descent. The torque depends on ``hold_attitude``:

  - ``"level"`` (default): the failsafe holds level attitude (roll = pitch = 0, the last yaw)
    without an attitude measurement, by dead reckoning. On NOMINAL ticks it observes the
    estimated attitude and body rate and the torque the law sent
    (:meth:`Failsafe.observe_attitude`); in HOLD (:meth:`Failsafe.command` with the tick
    time) it propagates that state with the rigid-body model, the flight board's rate damping
    and the torques it has itself commanded (:func:`propagate_attitude`), and commands Lee's
    SO(3) PD toward level on the prediction (:func:`level_hold_torque`). The thrust is divided
    by the predicted ``cos(tilt)`` (at most by ``1 / MIN_COS_TILT``) so that its vertical part
    is the descent thrust. Without an observation it falls back to ``"rate_damp"``;
  - ``"rate_damp"``: zero torque; the flight board's rate loop then holds whatever attitude the
    vehicle had, so a tilted vehicle keeps accelerating sideways.

  Dead reckoning is open loop: it assumes the command is applied as sent (not clamped) and that
  the unmodelled moments are small; the shipped gains keep the torque within the shipped
  ``limits.torque_max`` for tilts below about 20 degrees.
- ``HOLD`` -> ``DISARMED`` when the pose has been stale for ``disarm_timeout`` (default 2 s):
  zero thrust and torque.
- ``HOLD`` -> ``NOMINAL`` after ``recover_frames`` consecutive fresh accepted poses (the
  estimator restarts its differences after the gap, so the first velocity is not trusted).
- ``DISARMED`` is final until :meth:`Failsafe.reset` (the node's ``~/reset`` service): a vehicle
  that lost its position for seconds is not restarted automatically.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from quadnn_core.config import param
from quadnn_core.controllers.base import Controller
from quadnn_core.controllers.nn_config import NNGains, VehicleModel
from quadnn_core.ops import SCALAR, Comps, Ops
from quadnn_core.so3 import expm_c, matmul_c, matmul_stacked, yaw_of
from quadnn_core.types import Command

FloatArray = NDArray[np.float64]
Vec3 = tuple[float, float, float]

#: The level hold divides the descent thrust by the predicted cos(tilt), but by at most 1/this.
MIN_COS_TILT = 0.8
#: Longest sub-step of :func:`propagate_attitude`, s (the board's rate pole is ~140 1/s).
MAX_SUBSTEP = 1e-3
#: Sub-steps per call at most (a longer interval takes longer sub-steps; still stable).
MAX_SUBSTEPS = 2000
#: NOMINAL torques kept for the dead reckoning (64 ticks: 1.4 s of stale estimates at 45 Hz).
SENT_KEPT = 64

_MODEL = VehicleModel()
_ZERO3 = np.zeros(3)
_ZERO3.flags.writeable = False


def _f64(a: object) -> FloatArray:
    """``a`` as a float64 array (itself when it is one already)."""
    if type(a) is np.ndarray and a.dtype == np.float64:
        return a
    return np.asarray(a, dtype=np.float64)
#: The board the shipped NN gains assume (gains.damping: onboard in params/controller.yaml;
#: = sim.yaml airframe.board.rate_damping), N m s: [0.098, 0.0952, 0].
_BOARD_DEFAULT: Vec3 = NNGains(damping="onboard").board_damping(_MODEL)


class Mode(enum.Enum):
    """Failsafe state."""

    NOMINAL = "nominal"
    HOLD = "hold"
    DISARMED = "disarmed"


@dataclass(frozen=True)
class FailsafeParams:
    """Timeouts and the HOLD command."""

    stale_timeout: float = param(0.1, unit="s", lo=0.0, lo_open=True,
                                 doc="pose age that starts HOLD")
    disarm_timeout: float = param(2.0, unit="s", lo=0.0, lo_open=True,
                                  doc="pose age that disarms")
    descent_fraction: float = param(0.03, lo=0.0, hi=1.0,
                                    doc="HOLD thrust = (1 - this) x recent hover thrust")
    hover_time_constant: float = param(1.0, unit="s", lo=0.0, lo_open=True,
                                       doc="low-pass of the law's thrust used in HOLD")
    recover_frames: int = param(3, lo=1, doc="fresh poses in a row that end HOLD")
    hold_attitude: str = param(
        "level", choices=("level", "rate_damp"),
        doc="HOLD torque: level = PD toward roll = pitch = 0 (last yaw) on the attitude "
            "dead-reckoned from the last estimate; rate_damp = zero torque (the flight "
            "board's rate loop holds whatever attitude the vehicle had)",
    )
    k_R: float = param(0.5, unit="N m/rad", lo=0.0, lo_open=True,
                       doc="level hold: attitude gain on the predicted attitude error e_R")
    k_Omega: float = param(0.02, unit="N m s/rad", lo=0.0,
                           doc="level hold: rate gain on the predicted body rate (the flight "
                               "board's damping adds to it; without a board it alone damps: "
                               "zeta ~ 0.5 with k_R 0.5 on the shipped inertia)")


@dataclass
class Transition:
    """One state change: time (s), from, to, and why."""

    t: float
    old: Mode
    new: Mode
    reason: str


class AttitudePrediction(NamedTuple):
    """A dead-reckoned rotational state.

    Attributes
    ----------
    t : time it refers to, s (node/sim clock).
    R : (3, 3) attitude, body FRD -> NED.
    Omega : (3,) body rate, rad/s, FRD.
    tau : (3,) torque commanded at ``t`` and held from then on, N m, FRD.

    A named tuple: the level hold records one per tick.
    """

    t: float
    R: FloatArray
    Omega: FloatArray
    tau: FloatArray


def rate_response(D: Any, j: Any, h: Any, ns: Ops = SCALAR) -> tuple[Any, Any]:
    """How a body rate under the board's damping ``D`` (N m s) on inertia ``j`` (kg m^2)
    evolves over ``h`` s: ``(exp(-a h), (1 - exp(-a h)) / a)`` with ``a = D / j`` (1/s), its
    decay and the integral of that decay (``(1, h)`` where ``D = 0``); floats or rows."""
    a = D / j
    if ns.scalar:
        if a > 0.0:
            em = math.expm1(-a * h)
            return 1.0 + em, -em / a
        return 1.0, h
    em = ns.expm1(-a * h)  # -0.0 where a = 0: a decay of exactly 1
    pos = a > 0.0
    return 1.0 + em, ns.where(pos, -em / ns.where(pos, a, 1.0), h)


def _gyro_acc(tau: Any, o_a: Any, o_b: Any, j_a: Any, j_b: Any) -> Any:
    """``tau_i - (Omega x J Omega)_i``, N m, with ``a, b`` the two axes after ``i`` (cyclic):
    eq. (5)'s torque with the gyroscopic term held over a sub-step; elementwise (one axis, or
    the three stacked)."""
    return tau - (o_a * j_b * o_b - o_b * j_a * o_a)


def rate_coefficients(D: Any, j: Any, h: Any, ns: Ops = SCALAR) -> tuple[Any, Any, Any, Any]:
    """``(decay, c_rate, gain, c_angle)``: one axis under a torque ``u`` (N m) held for ``h`` s
    ends at the rate ``decay Omega + c_rate u`` having turned ``gain Omega + c_angle u`` (rad):
    ``j Omega' = u - D Omega`` solved exactly (:func:`rate_response`; a ramp where ``D = 0``).
    Elementwise: floats or rows, one axis or the three stacked."""
    decay, gain = rate_response(D, j, h, ns)
    ramp = 0.5 * h * h / j
    if ns.scalar:
        return decay, gain / j, gain, (h - gain) / D if D > 0.0 else ramp
    pos = D > 0.0
    return decay, gain / j, gain, ns.where(pos, (h - gain) / ns.where(pos, D, 1.0), ramp)


def propagate_attitude_c(R: Comps, Omega: Comps, tau: Comps, dt: Any, inertia: Comps,
                         board_damping: Comps, ns: Ops = SCALAR) -> tuple[list[Any], list[Any]]:
    """Rotational state after ``dt`` s under a held torque and the board's rate damping.

    ``J dOmega/dt = tau - D Omega - Omega x J Omega`` (eq. (5) with the board's
    ``-D Omega``), ``dR/dt = R hat(Omega)``. Sub-steps of at most :data:`MAX_SUBSTEP`; within
    one the gyroscopic term is held and each axis is integrated exactly (an exponential with
    rate ``D_i / j_i``, or a ramp where ``D_i = 0``), and ``R`` advances by the exponential
    map of the exact per-axis angle increment. A rotation about one principal axis is
    therefore integrated exactly for any sub-step.

    Components, floats (one run) or rows (:mod:`quadnn_core.ops`): ``R`` 9 (row-major, body
    FRD -> NED), ``Omega`` 3 (rad/s, FRD), ``tau`` 3 (N m, FRD), ``inertia`` diag(J) 3
    (kg m^2), ``board_damping`` D 3 (N m s; zeros: no board); ``dt`` s, where ``dt <= 0``
    (or NaN) leaves the state exactly as it is. Returns ``(R, Omega)`` at the end. The rates
    do not depend on ``R``: the sub-steps' rates come first, then ``R`` takes their angle
    increments in order (rows: the axes stacked, every increment's exponential at once, a run
    with fewer sub-steps taking the identity for the others).
    """
    if ns.scalar:
        if not dt > 0.0:
            return list(R), list(Omega)
        n = min(MAX_SUBSTEPS, max(1, math.ceil(dt / MAX_SUBSTEP - 1e-9)))
        h = dt / n
        j = inertia
        (d0, r0, g0, c0), (d1, r1, g1, c1), (d2, r2, g2, c2) = (
            rate_coefficients(board_damping[i], j[i], h) for i in range(3))
        o0, o1, o2 = Omega
        phis = []
        for _ in range(n):
            u0, u1, u2 = (_gyro_acc(tau[0], o1, o2, j[1], j[2]),
                          _gyro_acc(tau[1], o2, o0, j[2], j[0]),
                          _gyro_acc(tau[2], o0, o1, j[0], j[1]))
            phis.append((o0 * g0 + u0 * c0, o1 * g1 + u1 * c1, o2 * g2 + u2 * c2))
            o0, o1, o2 = o0 * d0 + u0 * r0, o1 * d1 + u1 * r1, o2 * d2 + u2 * r2
        Rk = list(R)
        for phi in phis:
            Rk = matmul_c(Rk, expm_c(phi[0], phi[1], phi[2]))
        return Rk, [o0, o1, o2]
    live = np.where(dt > 0.0, np.clip(np.ceil(dt / MAX_SUBSTEP - 1e-9), 1.0, MAX_SUBSTEPS), 0.0)
    n = int(live.max(initial=0.0))
    if n == 0:
        return list(R), list(Omega)
    full = int(live.min(initial=MAX_SUBSTEPS))
    h = dt / np.maximum(live, 1.0)
    J = np.array(inertia, dtype=np.float64)  # (3, B): the axes stacked
    D = np.array(board_damping, dtype=np.float64)
    decay, c_rate, gain, c_angle = rate_coefficients(D, J, h, ns)
    after, next2 = [1, 2, 0], [2, 0, 1]
    J_a, J_b = J[after], J[next2]
    tq = np.array(tau, dtype=np.float64)
    om = np.array(Omega, dtype=np.float64)
    incs = np.zeros((3, n, om.shape[-1]))
    for k in range(n):
        u = _gyro_acc(tq, om[after], om[next2], J_a, J_b)
        inc, om_new = om * gain + u * c_angle, om * decay + u * c_rate
        if k < full:
            om = om_new
            incs[:, k] = inc
        else:  # the runs with fewer sub-steps are done: zero increments (the identity)
            on = k < live
            om = np.where(on, om_new, om)
            incs[:, k] = np.where(on, inc, 0.0)
    E = np.array(expm_c(incs[0], incs[1], incs[2], ns)).reshape(3, 3, n, -1)
    Rs = np.array(R, dtype=np.float64).reshape(3, 3, -1)
    for k in range(n):
        Rs = matmul_stacked(Rs, E[:, :, k])
    return list(Rs.reshape(9, -1)), list(om)


def propagate_attitude(R: FloatArray, Omega: FloatArray, tau: FloatArray, dt: float,
                       inertia: Vec3, board_damping: Vec3) -> tuple[FloatArray, FloatArray]:
    """:func:`propagate_attitude_c` on one rotational state.

    Parameters
    ----------
    R : (3, 3) attitude, body FRD -> NED.
    Omega : (3,) body rate, rad/s, FRD.
    tau : (3,) commanded torque, N m, FRD.
    dt : interval, s; ``dt <= 0`` returns the state unchanged.
    inertia : diag(J), kg m^2.
    board_damping : the board's per-axis damping D, N m s (zeros: no board).

    Returns
    -------
    (R, Omega) at the end of the interval, (3, 3) and (3,).
    """
    if not dt > 0.0:
        return R.copy(), Omega.copy()
    Rk, o = propagate_attitude_c(np.asarray(R, dtype=np.float64).ravel().tolist(),
                                 [float(x) for x in Omega], [float(x) for x in tau], float(dt),
                                 inertia, board_damping)
    return np.array(Rk).reshape(3, 3), np.array(o)


def level_hold_torque(R: FloatArray, Omega: FloatArray, yaw: float, k_R: float,
                      k_Omega: float, inertia: Vec3) -> FloatArray:
    """Lee's SO(3) attitude PD toward level at heading ``yaw`` (rad), N m, FRD.

    ``R_d = R_z(yaw)``, ``Omega_d = 0``; ``e_R = (R_d^T R - R^T R_d)^v / 2`` and
    ``tau = -k_R e_R - k_Omega Omega + Omega x J Omega`` (Lee, Leok & McClamroch 2010, eq. (11)
    with ``Omega_d = 0``). ``R``: (3, 3) body FRD -> NED; ``Omega``: (3,) rad/s; ``k_R`` N m/rad,
    ``k_Omega`` N m s/rad, ``inertia`` diag(J) kg m^2.
    """
    c, s = math.cos(yaw), math.sin(yaw)
    R_d = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    Q = R_d.T @ R
    e_R = 0.5 * np.array([Q[2, 1] - Q[1, 2], Q[0, 2] - Q[2, 0], Q[1, 0] - Q[0, 1]])
    Om = np.asarray(Omega, dtype=np.float64)
    gyro = np.cross(Om, np.asarray(inertia) * Om)
    return np.asarray(-k_R * e_R - k_Omega * Om + gyro, dtype=np.float64)


@dataclass
class Failsafe:
    """The state machine; call :meth:`update` at every control tick.

    Parameters
    ----------
    params : timeouts and the HOLD command.
    inertia : diag(J) of the vehicle as the controller models it, kg m^2 (default: the shipped
        ``model.inertia``).
    board_damping : the flight board's per-axis body-rate damping the controller assumes,
        N m s, FRD (default: the shipped board, ``gains.damping: onboard``; zeros for a vehicle
        without a board rate loop). :meth:`for_controller` takes both from a law's config.
    """

    params: FailsafeParams = field(default_factory=FailsafeParams)
    mode: Mode = Mode.NOMINAL
    hover_thrust: float = math.nan
    fresh: int = 0
    transitions: list[Transition] = field(default_factory=list)
    inertia: Vec3 = _MODEL.inertia
    board_damping: Vec3 = _BOARD_DEFAULT
    #: The last observed (NOMINAL) or dead-reckoned (HOLD) rotational state; None: none yet.
    attitude: AttitudePrediction | None = None
    #: Heading the level hold keeps, rad (the observed yaw when HOLD began).
    hold_yaw: float = math.nan
    _last_t: float = math.nan
    _predicting: bool = False
    #: Torques sent after the anchor's time: (tick time s, (3,) N m), oldest first.
    _sent: deque[tuple[float, FloatArray]] = field(
        default_factory=lambda: deque(maxlen=SENT_KEPT), repr=False, compare=False)

    @classmethod
    def for_controller(cls, params: FailsafeParams, controller: Controller) -> Failsafe:
        """A failsafe whose dead reckoning uses the model and the board damping a law
        believes (its ``model.inertia`` and ``board_damping``)."""
        return cls(params, inertia=controller.model.inertia,
                   board_damping=controller.board_damping)

    def reset(self) -> None:
        """Back to NOMINAL (an operator's decision after a disarm); forgets the attitude."""
        self._go(self._last_t, Mode.NOMINAL, "reset")
        self.fresh = 0
        self.attitude = None
        self._predicting = False
        self._sent.clear()

    def _go(self, t: float, new: Mode, reason: str) -> None:
        if new is not self.mode:
            self.transitions.append(Transition(t, self.mode, new, reason))
            self.mode = new

    def update(self, t: float, last_pose_stamp: float | None, new_fresh_poses: int) -> Mode:
        """Advance the state machine at tick time ``t`` (s).

        ``last_pose_stamp`` is the stamp of the newest accepted pose (None: none yet);
        ``new_fresh_poses`` how many poses were accepted since the previous tick.
        """
        self._last_t = t
        p = self.params
        age = math.inf if last_pose_stamp is None else t - last_pose_stamp
        if self.mode is Mode.DISARMED:
            return self.mode
        if age > p.disarm_timeout and last_pose_stamp is not None:
            self._go(t, Mode.DISARMED, f"no pose for {age:.3f} s > {p.disarm_timeout} s")
        elif age > p.stale_timeout and last_pose_stamp is not None:
            if self.mode is Mode.NOMINAL:
                self._go(t, Mode.HOLD, f"pose age {age:.3f} s > {p.stale_timeout} s")
            self.fresh = 0
        elif self.mode is Mode.HOLD:
            self.fresh += new_fresh_poses
            if self.fresh >= p.recover_frames:
                self._go(t, Mode.NOMINAL, f"{self.fresh} fresh poses")
                self.fresh = 0
        return self.mode

    def observe_thrust(self, T: float, dt: float) -> None:
        """Low-pass the law's thrust (N) while NOMINAL (for the HOLD command)."""
        if not math.isfinite(T):
            return
        if math.isnan(self.hover_thrust):
            self.hover_thrust = T
            return
        a = min(1.0, dt / self.params.hover_time_constant)
        self.hover_thrust += a * (T - self.hover_thrust)

    def observe_attitude(self, t: float, R: FloatArray, Omega: FloatArray,
                         tau: FloatArray | None = None, *, stamp: float | None = None) -> None:
        """Record a NOMINAL tick for the level hold: the estimate and the torque sent.

        Parameters
        ----------
        t : tick time, s.
        R : (3, 3) estimated attitude, body FRD -> NED.
        Omega : (3,) estimated body rate, rad/s, FRD.
        tau : (3,) torque sent at this tick (held until the next), N m, FRD; None: zero.
        stamp : time the estimate refers to (its pose's stamp), s; None: ``t``. An estimate
            with the stamp of the previous one (no new pose) only records ``tau``, so the dead
            reckoning starts from the last pose and replays every torque sent since.

        The arrays are kept, not copied (this runs at every tick): do not modify them afterwards.

        Raises
        ------
        ValueError
            On wrong shapes. A non-finite estimate or torque is ignored.
        """
        f64 = np.float64  # inline checks: this runs at every tick, up to 1 kHz
        if type(R) is not np.ndarray or R.dtype != f64:
            R = _f64(R)
        if type(Omega) is not np.ndarray or Omega.dtype != f64:
            Omega = _f64(Omega)
        tq = _ZERO3 if tau is None else tau
        if type(tq) is not np.ndarray or tq.dtype != f64:
            tq = _f64(tq)
        if R.shape != (3, 3) or Omega.shape != (3,) or tq.shape != (3,):
            raise ValueError(f"expected R (3, 3), Omega (3,), tau (3,); got {R.shape}, "
                             f"{Omega.shape}, {tq.shape}")
        t = float(t)
        s = t if stamp is None else float(stamp)
        a = self.attitude
        anchor = a is None or s != a.t or self._predicting  # a new estimate: the new anchor
        # one sum of Python floats: any inf or nan (or an overflow of absurd values) shows;
        # an estimate already anchored was checked when it was
        if not math.isfinite(t + s + sum(tq.tolist()) + (
                sum(R.ravel().tolist()) + sum(Omega.tolist()) if anchor else 0.0)):
            return
        sent = self._sent
        if anchor:
            self.attitude = AttitudePrediction(s, R, Omega, self._torque_at(s))
            while sent and sent[0][0] <= s:
                sent.popleft()
        sent.append((t, tq))
        self._predicting = False

    def _torque_at(self, s: float) -> FloatArray:
        """The torque in force at time ``s`` (the latest sent at or before it; zero if none)."""
        tau = _ZERO3
        if self.attitude is not None and self.attitude.t <= s:
            tau = self.attitude.tau
        for t_i, tau_i in self._sent:
            if t_i > s:
                break
            tau = tau_i
        return tau

    def _predict(self, t: float) -> tuple[FloatArray, FloatArray]:
        """Dead-reckon the anchor to ``t`` through every torque sent since (R, Omega)."""
        a = self.attitude
        assert a is not None
        R, Om, t_cur, tau = a.R, a.Omega, a.t, a.tau
        for t_i, tau_i in self._sent:
            if t_i > t:
                break
            R, Om = propagate_attitude(R, Om, tau, t_i - t_cur, self.inertia, self.board_damping)
            t_cur, tau = max(t_cur, t_i), tau_i
        return propagate_attitude(R, Om, tau, t - t_cur, self.inertia, self.board_damping)

    def command(self, t: float | None = None) -> Command:
        """The command in HOLD (descent) or DISARMED (zero).

        With ``t`` (the tick time, s), ``hold_attitude = "level"`` and an observed attitude,
        HOLD dead-reckons the attitude to ``t`` and returns the level-hold torque (which it then
        assumes is held until the next call) and the tilt-compensated descent thrust; otherwise
        HOLD returns zero torque and ``(1 - descent_fraction)`` x the hover thrust.
        """
        p = self.params
        if self.mode is not Mode.HOLD or not math.isfinite(self.hover_thrust):
            return Command(0.0, np.zeros(3))
        T = (1.0 - p.descent_fraction) * self.hover_thrust
        if t is None or p.hold_attitude != "level" or self.attitude is None:
            return Command(T, np.zeros(3))
        R, Om = self._predict(t)
        if not self._predicting:  # first HOLD tick since the last observation
            self.hold_yaw = yaw_of(R)
            self._predicting = True
        tau = level_hold_torque(R, Om, self.hold_yaw, p.k_R, p.k_Omega, self.inertia)
        self.attitude = AttitudePrediction(max(float(t), self.attitude.t), R, Om, tau)
        self._sent.clear()
        cos_tilt = max(MIN_COS_TILT, float(R[2, 2]))
        return Command(T / cos_tilt, tau)
