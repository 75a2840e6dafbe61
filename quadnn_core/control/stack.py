"""The controller node's logic without ROS: poses in, one guarded command per tick out.

:class:`ControlLoop` is what :mod:`quadnn_ros.nodes.controller` runs between its callbacks and
what ``quadnn replay --check`` runs over a recorded bag, so a recomputed command is the node's
command (STYLE.md: the module wrapper only converts messages, schedules and publishes). No
rclpy import, no clock: every call takes the node-clock time ``now`` (s); poses carry their
stamp (s) and are in the core's frames (NED position in m, FRD->NED quaternion ``[x, y, z,
w]``; the bridge converts).

Per pose (:meth:`ControlLoop.on_pose`): a backwards jump of the clock is handled first
(:meth:`check_clock`), a stamp further than ``max_stamp_offset`` from ``now`` is rejected
(``stamp_offset``; not while a sim clock still reads 0), then the estimator's checks apply.

Per tick (:meth:`ControlLoop.tick`), exactly as :func:`quadnn_core.sim.simulate` orders it: the
dt since the previous tick (refused, i.e. not integrated, outside ``(0, MAX_TICK_DT]``), the
failsafe updated with the tick time, the newest accepted stamp and the poses accepted since
the previous tick; in NOMINAL the law is stepped on the guarded path
(:func:`quadnn_core.guards.guarded_step`: clamp, anti-windup, NaN substitution) and its
unclamped thrust observed as hover thrust and the estimate's attitude, with the torque sent, as
the start of HOLD's level-attitude dead reckoning; in HOLD/DISARMED the failsafe's command,
guarded.
Nothing is commanded before the first pose (nor after a reset or a clock jump until a pose
comes), and the first commanded tick after such ticks does not integrate (its dt is None).

What the node logs goes into :attr:`ControlLoop.events` (key, level, text; the node throttles
per key); the counters the status reports are attributes.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from quadnn_core.control.settings import NODE_NAME, Settings
from quadnn_core.controllers.base import Controller
from quadnn_core.controllers.registry import make_controller
from quadnn_core.estimation import EstimatorState, PoseEstimator
from quadnn_core.failsafe import Failsafe, Mode, Transition
from quadnn_core.guards import GuardedCommand, guard_command, guarded_step, hold_substitute
from quadnn_core.types import Command, ReferenceSample, VehicleState

FloatArray = NDArray[np.float64]

#: A tick whose node-clock dt is not in (0, MAX_TICK_DT] s commands but does not integrate.
MAX_TICK_DT = 0.5
#: A node clock reading more than this below the previous one is a jump back, s.
CLOCK_JUMP_TOL = 1e-3
#: Failsafe transitions kept for the status (all are counted and logged).
TRANSITIONS_KEPT = 8

Level = Literal["info", "warning", "error"]


@dataclass(frozen=True)
class Event:
    """Something to log: ``key`` groups throttled lines (None: always logged)."""

    level: Level
    text: str
    key: str | None = None


@dataclass(frozen=True)
class PoseOutcome:
    """What :meth:`ControlLoop.on_pose` did with one pose."""

    accepted: bool
    reason: str | None  # None: accepted without remark
    detail: str = ""


@dataclass(frozen=True)
class TickOutput:
    """One tick's outputs (the node publishes them stamped ``t``).

    Attributes
    ----------
    t : s, node-clock time of the tick.
    command : guarded command (FRD thrust N, torque N m).
    reference : the reference sample (NED) or None before the first pose.
    d_hat : NN disturbance estimate (NED, m/s^2), finite, or None (failsafe tick, or not
        finite: counted in ``n_nonfinite_disturbance``).
    mode : failsafe mode at this tick.
    dt : s, the integration step used (None: not integrated).
    """

    t: float
    command: Command
    reference: ReferenceSample | None
    d_hat: FloatArray | None
    mode: Mode
    dt: float | None


class ControlLoop:
    """The node's estimator, failsafe, guarded law and reference origin for one settings."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.controller: Controller = make_controller(settings.node.controller, settings.block,
                                                      source=NODE_NAME)
        self.estimator = PoseEstimator(settings.estimator)
        # HOLD dead-reckons the attitude with the model the law believes (as simulate() does)
        self.failsafe = Failsafe.for_controller(settings.failsafe, self.controller)
        self.events: list[Event] = []
        self.t0: float | None = None  # stamp of the first accepted pose: t_ref = now - t0
        # What the failsafe measures the pose age from: the newest accepted stamp, the time of
        # a clock jump back (until a pose is accepted), None before the first pose / a reset.
        self.stale_ref: float | None = None
        self.fresh = 0  # poses accepted since the previous tick
        self.newest_accepted: float | None = None  # stamp of the newest accepted pose, s
        self.last_tick: float | None = None
        self.last_dt: float | None = None  # dt of the latest tick (None: not integrated)
        self.clock_last: float | None = None
        self.frozen = False
        self.publishing = False
        self.n_commands = 0
        self.n_bad_dt = 0
        self.n_adaptive_resets = 0
        self.n_stamp_offset = 0
        self.n_clock_jumps = 0
        self.n_transitions = 0
        self.transitions: deque[Transition] = deque(maxlen=TRANSITIONS_KEPT)
        self.n_sat_ticks = 0
        self.n_sat_thrust = 0
        self.n_sat_torque = [0, 0, 0]
        self.n_windup_skips = 0
        self.n_substituted = 0
        self.last_substitution = "none"
        self.n_nonfinite_disturbance = 0

    # -- inputs --------------------------------------------------------------------------------
    def check_clock(self, now: float) -> bool:
        """A backwards jump of the node clock (sim reset, bag loop): restart the estimator and
        the reference origin; the failsafe's pose age then runs from the jump. True if so."""
        last, self.clock_last = self.clock_last, now
        if last is None or now >= last - CLOCK_JUMP_TOL:
            return False
        self.n_clock_jumps += 1
        self.restart_estimator()
        self.t0 = None
        self.last_tick = None
        self.fresh = 0
        if self.stale_ref is not None:
            self.stale_ref = now
        self.events.append(Event("warning", (
            f"node clock jumped back from {last:.6f} s to {now:.6f} s (sim reset or bag loop): "
            "estimator and reference origin reset")))
        return True

    def on_pose(self, now: float, stamp: float, p: FloatArray, q: FloatArray) -> PoseOutcome:
        """One pose received at node-clock time ``now`` (core frames, see the module)."""
        self.check_clock(now)
        limit = self.settings.node.max_stamp_offset
        offset = stamp - now
        if now != 0.0 and not abs(offset) <= limit:  # 0: a sim clock that has not started
            self.n_stamp_offset += 1
            detail = (f"stamp {stamp!r} s is {offset:+.6g} s from the node clock {now!r} s "
                      f"(expected within max_stamp_offset = {limit:g} s)")
            self.events.append(Event("warning", f"pose rejected (stamp_offset): {detail}",
                                     "stamp_offset"))
            return PoseOutcome(False, "stamp_offset", detail)
        result = self.estimator.update(stamp, p, q)
        if result.accepted:
            self.newest_accepted = stamp
            self.fresh += 1
            self.stale_ref = stamp
            if self.t0 is None or result.reason == "time_jump_back":
                self.t0 = stamp
        if result.reason is not None:
            what = "used after a reset" if result.accepted else "rejected"
            self.events.append(Event("warning",
                                     f"pose {what} ({result.reason}): {result.detail}",
                                     str(result.reason)))
        return PoseOutcome(result.accepted, None if result.reason is None else str(result.reason),
                           result.detail or "")

    # -- the tick ------------------------------------------------------------------------------
    def _tick_dt(self, t: float) -> float | None:
        last, self.last_tick = self.last_tick, t
        self.last_dt = None
        if last is None:
            return None
        dt = t - last
        if not 0.0 < dt <= MAX_TICK_DT:
            self.n_bad_dt += 1
            return None
        self.last_dt = dt
        return dt

    def tick(self, now: float) -> TickOutput | None:
        """One control tick at node-clock time ``now``; None: nothing to command yet."""
        t = now
        self.check_clock(t)
        dt = self._tick_dt(t)
        fresh, self.fresh = self.fresh, 0
        fs = self.failsafe
        mode = fs.update(t, self.stale_ref, fresh)
        self._take_transitions()
        state = self.estimator.estimate()
        ref: ReferenceSample | None = None
        d_hat: FloatArray | None = None
        if mode is Mode.NOMINAL:
            if state is None or self.t0 is None:
                # nothing commanded: the next commanded tick does not integrate across this
                # one (so a replay of the published commands alone reproduces them)
                self.publishing = False
                self.last_tick = None
                return None
            ref = self.settings.trajectory.sample(t - self.t0)
            cmd = self._law_command(t, dt, state, ref)
            d = np.asarray(self.controller.last.d_hat,  # type: ignore[attr-defined]
                           dtype=np.float64)
            if np.isfinite(d).all():
                d_hat = d
            else:
                self.n_nonfinite_disturbance += 1
        else:  # HOLD or DISARMED: the law is not stepped (adaptation frozen)
            if self.t0 is not None:
                ref = self.settings.trajectory.sample(t - self.t0)
            cmd = self._failsafe_command(t)
        self.publishing = True
        self.n_commands += 1
        return TickOutput(t, cmd, ref, d_hat, mode, dt)

    def _law_command(self, t: float, dt: float | None, state: VehicleState,
                     ref: ReferenceSample) -> Command:
        fs = self.failsafe
        substitute, name = hold_substitute(fs.params, fs.hover_thrust)
        integrate = dt is not None and not self.frozen
        step = guarded_step(self.controller, state, ref, 0.0 if dt is None else dt,
                            self.settings.limits, adapt=integrate, substitute=substitute,
                            substitute_name=name)
        g = step.guarded
        self._book(t, g, "law")
        # the attitude HOLD starts from: this estimate, its pose's stamp, the torque sent
        fs.observe_attitude(t, state.R, state.Omega, g.command.tau,
                            stamp=self.estimator.state.stamp)
        if integrate and g.clamped:  # anti-windup: the snapshot was restored
            self.n_windup_skips += 1
        if not g.nonfinite and not g.thrust_clamped:  # a clamped T says nothing of hover
            period = 1.0 / self.settings.node.control_rate
            fs.observe_thrust(g.command.T, period if dt is None else dt)
        return g.command

    def _failsafe_command(self, t: float) -> Command:
        fs = self.failsafe
        substitute, name = hold_substitute(fs.params, fs.hover_thrust)
        g = guard_command(fs.command(t), self.settings.limits, substitute, name)
        self._book(t, g, "failsafe")
        return g.command

    def _book(self, t: float, g: GuardedCommand, source: str) -> None:
        """Count what the guard did to a command (saturation, substitution)."""
        if g.clamped:
            self.n_sat_ticks += 1
            self.n_sat_thrust += g.thrust_clamped
            for i, hit in enumerate(g.torque_clamped):
                self.n_sat_torque[i] += hit
            lim = self.settings.limits
            self.events.append(Event("warning", (
                f"{source} command saturated at t = {t:.3f} s (limits: T in "
                f"[0, {lim.thrust_max:g}] N, |tau| <= {fmt(lim.torque_max)} N m; sent T = "
                f"{g.command.T:.4g} N, tau = {fmt(g.command.tau)} N m); the adaptive laws "
                "are not integrated on saturated ticks"), "saturation"))
        if g.nonfinite:
            self.n_substituted += 1
            self.last_substitution = (
                f"t = {t:.3f} s, {source} command: {g.nonfinite}; sent {g.substituted} "
                f"(T = {g.command.T:.4g} N, zero torque)")
            self.events.append(Event("error", f"command replaced: {self.last_substitution}",
                                     "nonfinite_command"))

    def _take_transitions(self) -> None:
        """Move the failsafe's new transitions into the bounded record (and the events)."""
        fs = self.failsafe
        new, fs.transitions[:] = list(fs.transitions), []
        for tr in new:
            self.n_transitions += 1
            self.transitions.append(tr)
            text = f"failsafe {tr.old.value} -> {tr.new.value} at t = {tr.t:.3f} s: {tr.reason}"
            if tr.new is Mode.DISARMED:
                self.events.append(Event("error", f"{text}; zero thrust until ~/reset"))
            elif tr.new is Mode.HOLD:
                self.events.append(Event("warning", f"{text}; adaptation frozen, descending"))
            else:
                self.events.append(Event("info", text))

    # -- operator actions and reconfiguration -------------------------------------------------
    def reset(self) -> Mode:
        """Controller, estimator and failsafe back to their start (the only way out of
        DISARMED); returns the mode it was in."""
        was = self.failsafe.mode
        self.controller.reset()
        self.restart_estimator()
        self.failsafe.reset()
        self._take_transitions()
        self.t0 = None
        self.stale_ref = None
        self.fresh = 0
        self.last_tick = None
        self.n_adaptive_resets += 1
        return was

    def restart_estimator(self) -> None:
        """Forget the poses (the counts and the number accepted are kept for the status)."""
        old = self.estimator.state
        self.estimator.restore(EstimatorState(n_accepted=old.n_accepted,
                                              counts=dict(old.counts)))

    def reconfigure(self, new: Settings, names: set[str], *, block_names: set[str],
                    structural: set[str], estimator_names: set[str]) -> None:
        """Apply an accepted parameter change (``names``) that produced ``new``."""
        old, self.settings = self.settings, new
        if names & (block_names | {"controller"}):
            self._rebuild_controller(structural=bool(names & structural))
        if names & estimator_names or "mocap_is_ned" in names:
            self._rebuild_estimator(keep=old.node.mocap_is_ned == new.node.mocap_is_ned)
        self.failsafe.params = new.failsafe  # keeps its mode, hover thrust and counters

    def _rebuild_controller(self, *, structural: bool) -> None:
        s = self.settings
        snapshot = self.controller.snapshot()
        ctrl = make_controller(s.node.controller, s.block, source=NODE_NAME)
        kept = False
        if not structural:
            try:
                ctrl.restore(snapshot)
                kept = True
            except (ValueError, TypeError, AttributeError):
                pass  # shapes differ: start from the initial state
        if not kept:
            self.n_adaptive_resets += 1
        self.controller = ctrl
        model = Failsafe.for_controller(self.failsafe.params, ctrl)  # the new model's J, D
        self.failsafe.inertia, self.failsafe.board_damping = model.inertia, model.board_damping
        self.events.append(Event("info", f"controller {ctrl.name} rebuilt; adaptive state "
                                         f"{'kept' if kept else 'reset'}"))

    def _rebuild_estimator(self, *, keep: bool) -> None:
        old = self.estimator.state
        est = PoseEstimator(self.settings.estimator)
        if keep:
            est.restore(old)
        else:  # the mocap frame changed: old poses mean something else now
            est.restore(EstimatorState(n_accepted=old.n_accepted, counts=dict(old.counts)))
            self.t0 = None
        self.estimator = est

    def take_events(self) -> list[Event]:
        out, self.events = self.events, []
        return out


def fmt(v: object) -> str:
    """A status / log value: 6 significant digits, lists in brackets, booleans lower-case."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, str):
        return v
    try:
        items = list(v)  # type: ignore[call-overload]
    except TypeError:
        return str(v)
    return "[" + ", ".join(fmt(float(x)) for x in items) + "]"


def transition_text(tr: Transition) -> str:
    return f"{tr.t:.3f} s {tr.old.value}->{tr.new.value} ({tr.reason})"


__all__ = ["ControlLoop", "Event", "PoseOutcome", "TickOutput", "fmt", "transition_text"]
