"""Output guards: what a command must satisfy before it leaves the controller node.

Pure functions (numpy and the standard library; no clock, no ROS). Frames as in
:mod:`quadnn_core`: thrust ``T`` in N along ``-e3`` of the body (FRD), torque ``tau`` in N m, FRD.

- :func:`guard_command` clamps ``T`` to ``[0, thrust_max]`` and each ``tau_i`` to
  ``[-torque_max_i, torque_max_i]`` (:class:`OutputLimits`) and says which components were
  clamped. A command with a NaN or inf anywhere is not clamped (a clip keeps the NaN): it is
  replaced as a whole by a substitute, itself clamped, and by zero if the substitute is not
  finite either. The result is therefore always finite and within the limits.
- :func:`hold_substitute` is the substitute the node uses: the failsafe's HOLD command
  (``(1 - descent_fraction)`` times the recent hover thrust, zero torque) when a hover thrust is
  known, else zero thrust and torque.
- :func:`guarded_step` is the control stack's guarded path for one law step: step, guard, and
  anti-windup. The update the step computed stays pending (to be integrated at the next step,
  :mod:`quadnn_core.controllers.base`) only when adaptation is on and the command was finite and
  not clamped; otherwise it is discarded (on a clamped tick the laws would integrate an error
  the actuators cannot act on: wind-up). A law
  that raises an arithmetic error (e.g. ``OverflowError``; the shipped laws no longer raise one on
  absurd finite states) or a ``ValueError`` (the geometric law's singular set) is treated like a
  non-finite command: nothing escapes.

The default limits are those of the simulated airframe's X layout
(:class:`~quadnn_core.airframe.params.RotorParams`, every rotor in ``[0, T_i_max]``):
``T <= 4 T_i_max``; roll and pitch ``<= 2 (L / sqrt 2) T_i_max`` (two rotors on one side at full
thrust, the other two off); yaw ``<= 2 k_m T_i_max``. They are box limits on the wrench, not the
exact (coupled) set the four rotors can produce.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from quadnn_core.airframe.params import RotorParams
from quadnn_core.config import param
from quadnn_core.controllers.base import Controller
from quadnn_core.failsafe import FailsafeParams
from quadnn_core.ops import SCALAR, Comps, Ops
from quadnn_core.types import Command, ReferenceSample, VehicleState

FloatArray = NDArray[np.float64]

_ROTOR = RotorParams()
_HALF_SPAN = _ROTOR.arm_length / math.sqrt(2.0)  # m, rotor offset from each body axis
#: Default collective thrust limit, N (4 x 1.363 N).
THRUST_MAX_DEFAULT = 4.0 * _ROTOR.thrust_max
#: Default torque limits [roll, pitch, yaw], N m (about 0.193, 0.193, 0.0436).
TORQUE_MAX_DEFAULT = (
    2.0 * _HALF_SPAN * _ROTOR.thrust_max,
    2.0 * _HALF_SPAN * _ROTOR.thrust_max,
    2.0 * _ROTOR.yaw_moment_coeff * _ROTOR.thrust_max,
)


@dataclass(frozen=True)
class OutputLimits:
    """Box limits on the command (the node's ``limits.*`` parameters)."""

    thrust_max: float = param(
        THRUST_MAX_DEFAULT, unit="N", lo=0.0, lo_open=True,
        doc="collective thrust is clamped to [0, thrust_max] (default 4 x 1.363 N)",
    )
    torque_max: tuple[float, float, float] = param(
        TORQUE_MAX_DEFAULT, unit="N m", lo=0.0, lo_open=True,
        doc="each body torque component (FRD x, y, z) is clamped to [-torque_max_i, "
            "torque_max_i] (default from the X layout: 2 x 0.0707 x 1.363, 2 x 0.016 x 1.363)",
    )


class GuardedCommand(NamedTuple):
    """Outcome of :func:`guard_command`.

    Attributes
    ----------
    command : the command that may leave the node: finite, ``0 <= T <= thrust_max``,
        ``|tau_i| <= torque_max_i``.
    thrust_clamped : ``T`` was outside ``[0, thrust_max]`` (only for a finite input).
    torque_clamped : per component (x, y, z), ``tau_i`` was outside its limit.
    nonfinite : ``""`` for a finite input, else the first offending field and its value,
        e.g. ``"T = nan"`` or ``"tau[1] = inf"`` (or, from :func:`guarded_step`, the error the
        law raised).
    substituted : what replaced a non-finite input (``""`` if nothing did): the substitute's
        name, or ``"zero"`` if the substitute was not finite either.

    A named tuple: one is made per tick, at up to 1 kHz.
    """

    command: Command
    thrust_clamped: bool
    torque_clamped: tuple[bool, bool, bool]
    nonfinite: str
    substituted: str

    @property
    def clamped(self) -> bool:
        """Any component of a finite input was clamped (saturation)."""
        return self.thrust_clamped or any(self.torque_clamped)


def _as_parts(cmd: Command) -> tuple[float, FloatArray]:
    tau = cmd.tau
    if type(tau) is not np.ndarray or tau.dtype != np.float64:
        tau = np.asarray(tau, dtype=np.float64)
    if tau.shape != (3,):
        raise ValueError(f"expected a (3,) torque, got shape {tau.shape}")
    return float(cmd.T), tau


def first_nonfinite(cmd: Command) -> str:
    """``""`` if ``T`` and ``tau`` are finite, else ``"T = nan"`` / ``"tau[i] = inf"``.

    Raises ``ValueError`` if ``tau`` is not a (3,) vector (a programming error).
    """
    T, tau = _as_parts(cmd)
    if not math.isfinite(T):
        return f"T = {T!r}"
    for i, x in enumerate(tau.tolist()):
        if not math.isfinite(x):
            return f"tau[{i}] = {x!r}"
    return ""


_UNCLAMPED = (False, False, False)


def clamp_wrench(T: Any, t0: Any, t1: Any, t2: Any, T_max: Any, tau_max: Comps,
                 ns: Ops = SCALAR) -> tuple[Any, Any, Any, Any]:
    """The box of :class:`OutputLimits`: ``T`` (N) in ``[0, T_max]``, ``|tau_i| <= tau_max_i``
    (N m); floats or rows."""
    mn, mx = ns.minimum, ns.maximum
    l0, l1, l2 = tau_max
    return (mn(mx(T, 0.0), T_max), mn(mx(t0, -l0), l0), mn(mx(t1, -l1), l1),
            mn(mx(t2, -l2), l2))


def guard_command(cmd: Command, limits: OutputLimits, substitute: Command | None = None,
                  substitute_name: str = "substitute") -> GuardedCommand:
    """Clamp ``cmd`` to ``limits``, or replace it if it is not finite.

    Parameters
    ----------
    cmd : the law's command (``T`` N, ``tau`` (3,) N m FRD).
    limits : the box limits.
    substitute : what to send instead of a non-finite ``cmd`` (clamped too); ``None`` or a
        non-finite substitute gives zero thrust and torque.
    substitute_name : how :attr:`GuardedCommand.substituted` names ``substitute``.

    Returns
    -------
    GuardedCommand whose ``command`` is always finite and within ``limits``.

    Raises
    ------
    ValueError
        If a torque is not a (3,) vector (a programming error, not bad data).
    """
    T, tau = _as_parts(cmd)
    t0, t1, t2 = tau.tolist()  # on Python floats: this runs once per tick, at up to 1 kHz
    if math.isfinite(T) and math.isfinite(t0) and math.isfinite(t1) and math.isfinite(t2):
        T_c, c0, c1, c2 = clamp_wrench(T, t0, t1, t2, limits.thrust_max, limits.torque_max)
        if T_c == T and c0 == t0 and c1 == t1 and c2 == t2:  # the common case: passed on
            return GuardedCommand(cmd if type(cmd.T) is float else Command(T, tau), False,
                                  _UNCLAMPED, "", "")
        return GuardedCommand(Command(T_c, np.array([c0, c1, c2])), T_c != T,
                              (c0 != t0, c1 != t1, c2 != t2), "", "")
    return _substituted(first_nonfinite(cmd), limits, substitute, substitute_name)


def _substituted(why: str, limits: OutputLimits, substitute: Command | None,
                 substitute_name: str) -> GuardedCommand:
    name = "zero"
    out = Command(0.0, np.zeros(3))
    if substitute is not None and not first_nonfinite(substitute):
        out, name = guard_command(substitute, limits).command, substitute_name
    return GuardedCommand(out, False, (False, False, False), why, name)


class GuardedStep(NamedTuple):
    """Outcome of :func:`guarded_step`.

    Attributes
    ----------
    guarded : the guarded command (always finite and within the limits).
    kept : the update this sample computed stays pending (else it was discarded: anti-windup,
        a non-finite command or frozen adaptation).
    """

    guarded: GuardedCommand
    kept: bool


def guarded_step(controller: Controller, state: VehicleState, reference: ReferenceSample,
                 dt: float | None, limits: OutputLimits, *, adapt: bool = True,
                 substitute: Command | None = None, substitute_name: str = "substitute",
                 fallback: Callable[[], tuple[Command, str]] | None = None,
                 fp_warnings_ignored: bool = False) -> GuardedStep:
    """One law step on the guarded path (docs/design.md section 9).

    Parameters
    ----------
    controller : any law (:mod:`quadnn_core.controllers.base`); stepped in place.
    state, reference : the sample (NED/FRD, SI).
    dt : s since the previous sample, over which the law integrates its pending update (None:
        nothing is integrated).
    limits : output limits.
    adapt : keep the update this sample computes (False: frozen adaptation).
    substitute, substitute_name : what replaces a non-finite command (see
        :func:`guard_command`).
    fallback : when there is no ``substitute``, made only if the command is not finite:
        ``() -> (substitute, its name)``.
    fp_warnings_ignored : the caller already runs under ``np.errstate(all="ignore")`` (a
        simulation's flight loop), so the law is not wrapped in one again (it costs a few
        microseconds per tick).

    Returns
    -------
    GuardedStep. The law's new update is discarded unless ``adapt`` and the command is finite
    and unclamped (anti-windup: a saturated tick teaches the law nothing).
    """
    try:
        if fp_warnings_ignored:
            raw = controller.step(state, reference, dt)
        else:
            with np.errstate(all="ignore"):  # a non-finite result is reported by the guard
                raw = controller.step(state, reference, dt)
        g = guard_command(raw, limits, substitute, substitute_name)
        if g.nonfinite and substitute is None and fallback is not None:
            g = guard_command(raw, limits, *fallback())
    except (ArithmeticError, ValueError) as exc:
        if substitute is None and fallback is not None:
            substitute, substitute_name = fallback()
        g = _substituted(f"the law raised {type(exc).__name__}: {exc}", limits, substitute,
                         substitute_name)
    kept = adapt and not g.clamped and not g.nonfinite
    if not kept:
        controller.discard_pending()
    return GuardedStep(g, kept)


def hold_substitute(params: FailsafeParams, hover_thrust: float) -> tuple[Command, str]:
    """The failsafe's HOLD command if a hover thrust is known, else zero; with its name.

    ``hover_thrust`` is :attr:`~quadnn_core.failsafe.Failsafe.hover_thrust` (N, NaN until the
    law has produced one); the HOLD thrust is ``(1 - descent_fraction) hover_thrust``, as
    :meth:`~quadnn_core.failsafe.Failsafe.command` gives in HOLD.
    """
    if math.isfinite(hover_thrust) and hover_thrust >= 0.0:
        return Command((1.0 - params.descent_fraction) * hover_thrust, np.zeros(3)), "hold"
    return Command(0.0, np.zeros(3)), "zero"


__all__ = [
    "THRUST_MAX_DEFAULT",
    "TORQUE_MAX_DEFAULT",
    "GuardedCommand",
    "GuardedStep",
    "OutputLimits",
    "first_nonfinite",
    "guard_command",
    "guarded_step",
    "hold_substitute",
]
