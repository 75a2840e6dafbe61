"""The control stack: poses (or states) in, one guarded command per tick out (design.md 9).

:class:`ControlLoop` is the one object every runner flies: the controller node between its
callbacks, ``quadnn replay --check`` over a recorded bag, and :func:`quadnn_core.sim.simulate`
(which feeds it the mocap model's poses, or the true state on the ideal path). No clock and no
ROS: every call takes the runner's time ``now`` (s, the node clock or sim time); poses carry
their stamp (s) and are in the core's frames (NED position in m, FRD->NED quaternion ``[x, y,
z, w]``; the bridge converts).

Per pose (:meth:`ControlLoop.on_pose`): a backwards jump of the clock is handled first
(:meth:`check_clock`), a pose in another frame than ``frame_id`` is rejected (``frame_id``), a
stamp further than ``max_stamp_offset`` from ``now`` is rejected (``stamp_offset``; not while a
sim clock still reads 0), then the estimator's checks apply.

Per tick (:meth:`ControlLoop.tick`): the dt since the previous tick (refused, i.e. nothing
integrated, outside ``(0, MAX_TICK_DT]``), the failsafe updated with the tick time, the newest
accepted stamp and the poses accepted since the previous tick; in NOMINAL the law is stepped on
the guarded path (:func:`quadnn_core.guards.guarded_step`: clamp, anti-windup, NaN
substitution) and its unclamped thrust observed as hover thrust and the estimate's attitude,
with the torque sent, as the start of HOLD's level-attitude dead reckoning; in HOLD/DISARMED the
failsafe's command, guarded, and the law's pending update is dropped (adaptation frozen).
Nothing is commanded before the first pose (nor after a reset or a clock jump until a pose
comes), and the first commanded tick after such ticks integrates nothing (its dt is None).
The reference runs from the stamp of the first accepted pose.

What a runner logs goes into :attr:`ControlLoop.events` (key, level, text; the node throttles
per key); :meth:`ControlLoop.status` is the health report the node publishes.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import NDArray

from quadnn_core.control.phases import Commander, Phase, PhaseTransition, Reply
from quadnn_core.control.settings import FLIGHT_COMMANDED, NODE_NAME, LoopParams, Settings
from quadnn_core.controllers.base import Controller, Diagnostics
from quadnn_core.controllers.registry import make_controller
from quadnn_core.estimation import REASONS, RESET_REASONS, EstimatorState, PoseEstimator
from quadnn_core.failsafe import Failsafe, Mode, Transition
from quadnn_core.guards import GuardedCommand, guard_command, guarded_step, hold_substitute
from quadnn_core.kalman import KalmanEstimator, KalmanModel
from quadnn_core.trajectories import Trajectory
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


class TickOutput(NamedTuple):
    """One tick's outputs (the node publishes them stamped ``t``).

    Attributes
    ----------
    t : s, node-clock time of the tick.
    command : guarded command (FRD thrust N, torque N m).
    reference : the reference sample (NED) or None before the first pose.
    d_hat : NN disturbance estimate (NED, m/s^2), finite, or None (failsafe tick, or not
        finite: counted in ``n_nonfinite_disturbance``).
    mode : failsafe mode at this tick.
    dt : s, the interval integrated at this tick (None: nothing integrated).
    diagnostics : the law's report (None on a failsafe tick).
    board_damping : N m s per FRD axis, the body-rate damping the law leaves to the vehicle's
        flight board (:attr:`Controller.board_damping`): what the vehicle side must apply with
        this command (zeros when the law damps itself).
    phase : the flight phase (None: no commander, the reference is the fixed trajectory).
    omega_hat : (3,) rad/s, FRD, the estimated body rate the tick used (None without an
        estimate): a body-rate output needs it on axes whose rate gain differs from the
        damping the law assumes (:func:`quadnn_core.vehicles.body_rate_setpoint`).
    """

    t: float
    command: Command
    reference: ReferenceSample | None
    d_hat: FloatArray | None
    mode: Mode
    dt: float | None
    diagnostics: Diagnostics | None = None
    board_damping: tuple[float, float, float] = (0.0, 0.0, 0.0)
    phase: Phase | None = None
    omega_hat: FloatArray | None = None


@dataclass(frozen=True)
class LoopStatus:
    """The stack's health: a level, a one-line message and named values (SI, s)."""

    level: Literal["ok", "warn", "error"]
    message: str
    values: dict[str, object]


class ControlLoop:
    """Estimator, failsafe, guarded law and reference origin (see the module).

    Parameters
    ----------
    controller : the law (stepped in place).
    trajectory : the reference, sampled at ``now - t0``.
    params : the stack's other settings.
    settings : the node's configuration it was built from (:meth:`from_settings`), kept for
        :meth:`reconfigure`; None for a runner that never reconfigures.
    reference_origin : s, the time the reference starts, fixed (a simulator's: its reference
        is defined from its clock's zero); None (the node): the stamp of the first accepted
        pose, again after a reset or a clock jump.
    fp_warnings_ignored : the caller ticks under ``np.errstate(all="ignore")`` (a simulation's
        flight loop), so each law step is not wrapped in one again.
    commander : flight phases (:mod:`quadnn_core.control.phases`): the reference and the
        phase's command come from it and :meth:`request` commands it; None: the fixed
        ``trajectory`` from the first pose, as in the paper's experiments.
    """

    def __init__(self, controller: Controller, trajectory: Trajectory, params: LoopParams,
                 *, settings: Settings | None = None,
                 reference_origin: float | None = None,
                 fp_warnings_ignored: bool = False,
                 commander: Commander | None = None) -> None:
        self.reference_origin = reference_origin
        self.fp_warnings_ignored = fp_warnings_ignored
        self.commander = commander
        self.n_phase_transitions = 0
        self._mode_before = Mode.NOMINAL
        self.settings = settings
        self.params = params
        self.trajectory = trajectory
        self.controller = controller
        # HOLD dead-reckons the attitude with the model the law believes
        self.failsafe = Failsafe.for_controller(params.failsafe, controller)
        self.estimator = self._new_estimator()
        self._direct: VehicleState | None = None  # ideal sensing: the newest true state
        self.events: list[Event] = []
        self.t0: float | None = reference_origin  # the reference runs at now - t0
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
        self.n_frame_id = 0
        self.last_command_t: float | None = None  # node-clock time of the newest command
        self.n_clock_jumps = 0
        self.n_transitions = 0
        self.transitions: deque[Transition] = deque(maxlen=TRANSITIONS_KEPT)
        self.phase_transitions: deque[PhaseTransition] = deque(maxlen=TRANSITIONS_KEPT)
        self.n_sat_ticks = 0
        self.n_sat_thrust = 0
        self.n_sat_torque = [0, 0, 0]
        self.n_windup_skips = 0
        self.n_substituted = 0
        self.last_substitution = "none"
        self.n_nonfinite_disturbance = 0
        self._n_substituted_seen = 0  # at the previous status (a new one raises WARN)

    @classmethod
    def from_settings(cls, settings: Settings) -> ControlLoop:
        """The node's stack for one validated configuration (``flight: commanded``: with
        flight phases over the named trajectories of ``reference.*``)."""
        ctrl = make_controller(settings.node.controller, settings.block, source=NODE_NAME)
        commander = None
        if settings.node.flight == FLIGHT_COMMANDED:
            commander = Commander(settings.phases, _hover_thrust(ctrl),
                                  dict(settings.trajectories))
        return cls(ctrl, settings.trajectory, settings.loop_params(), settings=settings,
                   commander=commander)

    # -- inputs --------------------------------------------------------------------------------
    def check_clock(self, now: float) -> bool:
        """A backwards jump of the node clock (sim reset, bag loop): restart the estimator and
        the reference origin; the failsafe's pose age then runs from the jump. True if so."""
        last, self.clock_last = self.clock_last, now
        if last is None or now >= last - CLOCK_JUMP_TOL:
            return False
        self.n_clock_jumps += 1
        self.restart_estimator()
        self.t0 = self.reference_origin
        self.last_tick = None
        self.fresh = 0
        if self.stale_ref is not None:
            self.stale_ref = now
        self.events.append(Event("warning", (
            f"node clock jumped back from {last:.6f} s to {now:.6f} s (sim reset or bag loop): "
            "estimator and reference origin reset")))
        return True

    def on_pose(self, now: float, stamp: float, p: FloatArray, q: FloatArray,
                frame_id: str | None = None) -> PoseOutcome:
        """One pose received at node-clock time ``now`` (core frames, see the module);
        ``frame_id`` (None: not known) is checked against ``params.frame_id``."""
        self.check_clock(now)
        want = self.params.frame_id
        if frame_id is not None and want and frame_id != want:
            self.n_frame_id += 1
            detail = f"frame_id {frame_id!r}, expected {want!r} (parameter frame_id)"
            self.events.append(Event("warning", f"pose rejected (frame_id): {detail}",
                                     "frame_id"))
            return PoseOutcome(False, "frame_id", detail)
        limit = self.params.max_stamp_offset
        offset = stamp - now
        if now != 0.0 and not abs(offset) <= limit:  # 0: a sim clock that has not started
            self.n_stamp_offset += 1
            detail = (f"stamp {stamp!r} s is {offset:+.6g} s from the node clock {now!r} s "
                      f"(expected within max_stamp_offset = {limit:g} s){clock_hint(stamp, now)}")
            self.events.append(Event("warning", f"pose rejected (stamp_offset): {detail}",
                                     "stamp_offset"))
            return PoseOutcome(False, "stamp_offset", detail)
        result = self.estimator.update(stamp, p, q)
        if result.accepted:
            self.newest_accepted = stamp
            self.fresh += 1
            self.stale_ref = stamp
            if self.reference_origin is None and (self.t0 is None
                                                  or result.reason == "time_jump_back"):
                self.t0 = stamp
        if result.reason is not None:
            what = "used after a reset" if result.accepted else "rejected"
            self.events.append(Event("warning",
                                     f"pose {what} ({result.reason}): {result.detail}",
                                     str(result.reason)))
        return PoseOutcome(result.accepted, None if result.reason is None else str(result.reason),
                           result.detail or "")

    def on_state(self, now: float, state: VehicleState) -> None:
        """Ideal sensing: ``state`` (NED/FRD, SI) is the vehicle's true state at ``now``; it
        stands for an accepted pose stamped ``now``."""
        self.check_clock(now)
        self._direct = state
        self.newest_accepted = now
        self.fresh += 1
        self.stale_ref = now
        if self.t0 is None:
            self.t0 = now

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
        direct = self._direct
        state = direct if direct is not None else self.estimator.estimate(t)
        if self.commander is not None:
            return self._commanded_tick(t, dt, mode, state)
        ref: ReferenceSample | None = None
        d_hat: FloatArray | None = None
        diag: Diagnostics | None = None
        if mode is Mode.NOMINAL:
            if state is None or self.t0 is None:
                # nothing commanded: the next commanded tick does not integrate across this
                # one (so a replay of the published commands alone reproduces them)
                self.publishing = False
                self.last_tick = None
                self.last_dt = None
                return None
            ref = self.trajectory.sample(t - self.t0)
            cmd = self._law_command(t, dt, state, ref, t if direct is not None
                                    else self.estimator.state.stamp)
            diag = self.controller.diagnostics()
            d_hat = self._finite_d_hat(diag)
        else:  # HOLD or DISARMED: the law is not stepped (adaptation frozen)
            self.controller.discard_pending()
            if self.t0 is not None:
                ref = self.trajectory.sample(t - self.t0)
            cmd = self._failsafe_command(t)
        return self._emit(TickOutput(t, cmd, ref, d_hat, mode, dt, diag,
                                     self.failsafe.board_damping, None,
                                     None if state is None else state.Omega))

    def _emit(self, out: TickOutput) -> TickOutput:
        """Count a command that leaves the loop (and tell a model-based estimator)."""
        est = self.estimator
        if type(est) is KalmanEstimator:
            est.observe_command(out.t, out.command)
        self.publishing = True
        self.n_commands += 1
        self.last_command_t = out.t
        return out

    def _finite_d_hat(self, diag: Diagnostics) -> FloatArray | None:
        """The law's disturbance estimate if finite (else counted and None)."""
        d = diag.d_hat
        if math.isfinite(d[0]) and math.isfinite(d[1]) and math.isfinite(d[2]):
            return d
        self.n_nonfinite_disturbance += 1
        return None

    def _commanded_tick(self, t: float, dt: float | None, mode: Mode,
                        state: VehicleState | None) -> TickOutput | None:
        """A tick of a commanded flight: the phase decides what is flown (see phases)."""
        cm = self.commander
        assert cm is not None
        if cm.phase is not Phase.IDLE and mode is Mode.DISARMED:
            cm.disarm(t, "failsafe DISARMED")
        elif cm.phase is Phase.ARMED and mode is not Mode.NOMINAL:
            cm.disarm(t, "mocap lost on the floor")
        elif (self._mode_before is Mode.HOLD and mode is Mode.NOMINAL and state is not None):
            cm.recover(t, state)
        self._mode_before = mode
        cm.update(t, state)
        self._take_phase_transitions()
        ref = cm.reference(t)
        diag: Diagnostics | None = None
        d_hat: FloatArray | None = None
        if state is None and ref is None:
            self.publishing = False
            self.last_tick = None
            return None
        if not cm.law_runs or state is None or ref is None:
            self.controller.discard_pending()
            self.last_tick = None  # the next stepped tick integrates nothing
            cmd = guard_command(cm.floor_command(), self.params.limits).command
        elif mode is Mode.NOMINAL:
            stamp = t if self._direct is not None else self.estimator.state.stamp
            cmd = cm.shape(t, self._law_command(t, dt, state, ref, stamp,
                                                airborne=cm.airborne))
            diag = self.controller.diagnostics()
            d_hat = self._finite_d_hat(diag)
        else:
            self.controller.discard_pending()
            cmd = self._failsafe_command(t)
        return self._emit(TickOutput(t, cmd, ref, d_hat, mode, dt, diag,
                                     self.failsafe.board_damping, cm.phase,
                                     None if state is None else state.Omega))

    def request(self, t: float, action: str, **args: object) -> Reply:
        """An operator's command at node-clock time ``t`` (s): ``arm``, ``takeoff`` (height
        m), ``goto`` (goal NED m, yaw rad), ``track`` (trajectory name or path, duration s),
        ``land``, ``disarm``. Refused with the reason without a commander."""
        cm = self.commander
        if cm is None:
            return Reply(False, f"{action} refused: this controller flies a fixed trajectory "
                                "(it was built without flight phases)")
        try:
            reply = self._request(cm, t, action, args)
        except ValueError as exc:  # a plan within the limits does not exist
            reply = Reply(False, f"{action} refused: {exc}; holding")
        self._take_phase_transitions()
        self.events.append(Event("info" if reply.ok else "warning",
                                 f"{action} at t = {t:.3f} s: {reply.message}", None))
        return reply

    def _request(self, cm: Commander, t: float, action: str,
                 args: dict[str, object]) -> Reply:
        state = self._direct if self._direct is not None else self.estimator.estimate(t)
        if action == "arm":
            if self.failsafe.mode is not Mode.NOMINAL:
                reply = Reply(False, f"arm refused: failsafe {self.failsafe.mode.value}"
                                     + (" (~/reset first)"
                                        if self.failsafe.mode is Mode.DISARMED else ""))
            else:
                est = self.estimator.state
                fresh = (self.newest_accepted is not None and self._direct is not None) or (
                    est.stamp is not None and est.velocity_valid
                    and t - est.stamp <= self.failsafe.params.stale_timeout)
                reply = cm.arm(t, state, bool(fresh))
        elif action == "takeoff":
            reply = cm.takeoff(t, _opt_float(args.get("height")))
        elif action == "goto":
            yaw = args.get("yaw")
            reply = cm.goto(t, np.asarray(args.get("goal"), dtype=np.float64),
                            None if yaw is None else float(yaw))  # type: ignore[arg-type]
        elif action == "track":
            reply = cm.track(t, args.get("trajectory"),  # type: ignore[arg-type]
                             _opt_float(args.get("duration")))
        elif action == "land":
            reply = cm.land(t)
        elif action == "disarm":
            reply = cm.disarm(t)
        else:
            reply = Reply(False, f"unknown request {action!r} (expected arm, takeoff, goto, "
                                 "track, land or disarm)")
        return reply

    def _take_phase_transitions(self) -> None:
        cm = self.commander
        if cm is None or not cm.transitions:
            return
        new, cm.transitions[:] = list(cm.transitions), []
        for tr in new:
            self.n_phase_transitions += 1
            self.phase_transitions.append(tr)
            self.events.append(Event("info", f"phase {tr.old.value} -> {tr.new.value} at "
                                             f"t = {tr.t:.3f} s: {tr.reason}"))

    def _law_command(self, t: float, dt: float | None, state: VehicleState,
                     ref: ReferenceSample, stamp: float | None, *,
                     airborne: bool = True) -> Command:
        fs = self.failsafe
        step = guarded_step(self.controller, state, ref, dt, self.params.limits,
                            adapt=airborne and not self.frozen, fallback=self._hold_substitute,
                            fp_warnings_ignored=self.fp_warnings_ignored)
        g = step.guarded
        clamped = g.clamped
        if clamped or g.nonfinite:
            self._book(t, g, "law")
        # the attitude HOLD starts from: this estimate, its pose's stamp, the torque sent
        fs.observe_attitude(t, state.R, state.Omega, g.command.tau, stamp=stamp)
        if not self.frozen and clamped:  # anti-windup: the update was discarded
            self.n_windup_skips += 1
        if airborne and not g.nonfinite and not g.thrust_clamped:  # else says nothing of hover
            fs.observe_thrust(g.command.T, 1.0 / self.params.control_rate if dt is None else dt)
        return g.command

    def _hold_substitute(self) -> tuple[Command, str]:
        """What replaces a non-finite command: the failsafe's descent (zero before a hover
        thrust is known)."""
        return hold_substitute(self.failsafe.params, self.failsafe.hover_thrust)

    def _failsafe_command(self, t: float) -> Command:
        fs = self.failsafe
        substitute, name = hold_substitute(fs.params, fs.hover_thrust)
        g = guard_command(fs.command(t), self.params.limits, substitute, name)
        self._book(t, g, "failsafe")
        return g.command

    def _book(self, t: float, g: GuardedCommand, source: str) -> None:
        """Count what the guard did to a command (saturation, substitution)."""
        if g.clamped:
            self.n_sat_ticks += 1
            self.n_sat_thrust += g.thrust_clamped
            for i, hit in enumerate(g.torque_clamped):
                self.n_sat_torque[i] += hit
            lim = self.params.limits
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
        if not fs.transitions:
            return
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
        self._direct = None
        self.restart_estimator()
        self.failsafe.reset()
        self._take_transitions()
        self.t0 = self.reference_origin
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
        """Apply an accepted parameter change (``names``) that produced ``new`` (the node's;
        a loop built without settings cannot be reconfigured)."""
        old, self.settings = self.settings, new
        if old is None:
            raise RuntimeError("reconfigure: this ControlLoop was not built from settings")
        self.params = new.loop_params()
        self.trajectory = new.trajectory
        if names & (block_names | {"controller"}):
            self._rebuild_controller(new, structural=bool(names & structural))
        if names & estimator_names or "mocap_is_ned" in names:
            self._rebuild_estimator(keep=old.node.mocap_is_ned == new.node.mocap_is_ned)
        self.failsafe.params = new.failsafe  # keeps its mode, hover thrust and counters
        if self.commander is not None:  # new limits apply to the next plan
            self.commander.params = new.phases
            self.commander.trajectories = dict(new.trajectories)
            self.commander.hover_thrust = _hover_thrust(self.controller)

    def _rebuild_controller(self, s: Settings, *, structural: bool) -> None:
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

    def _new_estimator(self) -> PoseEstimator | KalmanEstimator:
        """The estimator ``estimator.kind`` names; the filter gets the law's model and board."""
        p = self.params.estimator
        if p.kind != "kalman":
            return PoseEstimator(p)
        return KalmanEstimator(p, KalmanModel.for_controller(self.controller))

    def _rebuild_estimator(self, *, keep: bool) -> None:
        old = self.estimator.state
        est = self._new_estimator()
        if keep:
            est.restore(old)
        else:  # the mocap frame changed: old poses mean something else now
            est.restore(EstimatorState(n_accepted=old.n_accepted, counts=dict(old.counts)))
            self.t0 = self.reference_origin
        self.estimator = est

    def take_events(self) -> list[Event]:
        out, self.events = self.events, []
        return out

    # -- health --------------------------------------------------------------------------------
    def _phase_status(self) -> dict[str, object]:
        """``phase`` (``fixed``: no flight phases), ``airborne`` and the newest transition."""
        cm = self.commander
        if cm is None:
            return {"phase": "fixed"}
        last = self.phase_transitions[-1] if self.phase_transitions else None
        return {"phase": cm.phase.value, "airborne": cm.airborne,
                "phase.transitions": self.n_phase_transitions,
                "phase.last_transition": "none" if last is None else
                f"{last.old.value} -> {last.new.value} at t = {last.t:.3f} s: {last.reason}"}

    def status(self, now: float) -> LoopStatus:
        """The stack's health at ``now`` (s): what the node publishes on its status topic."""
        est = self.estimator.state
        fs = self.failsafe
        diag = self.controller.diagnostics()
        newest = self.newest_accepted if self._direct is not None else est.stamp
        age = math.nan if newest is None else now - newest
        stale = newest is None or not age <= fs.params.stale_timeout
        last_tr = self.transitions[-1] if self.transitions else None
        values: dict[str, object] = {
            "law": self.controller.name,
            "estimate": ("none yet" if newest is None
                         else "valid" if self._direct is not None or est.velocity_valid
                         else "pose only (no velocity yet)"),
            "publishing": self.publishing,
            "stale": stale,
            "last_pose_age_s": age,
            "command_age_s": (math.nan if self.last_command_t is None
                              else now - self.last_command_t),
            "poses_accepted": est.n_accepted,
            "rejected.stamp_offset": self.n_stamp_offset,
            "rejected.frame_id": self.n_frame_id,
            **{f"rejected.{r}": est.counts.get(r, 0) for r in REASONS if r not in RESET_REASONS},
            **{f"resets.{r}": est.counts.get(r, 0) for r in REASONS if r in RESET_REASONS},
            "resets.clock_jump_back": self.n_clock_jumps,
            "failsafe.mode": fs.mode.value,
            "failsafe.transitions": self.n_transitions,
            "failsafe.last_transition_s": "nan" if last_tr is None else f"{last_tr.t:.6f}",
            "failsafe.last_transition": "none" if last_tr is None else transition_text(last_tr),
            "failsafe.recent": "; ".join(transition_text(tr) for tr in self.transitions)
                               or "none",
            "failsafe.hover_thrust_n": fs.hover_thrust,
            "saturation.ticks": self.n_sat_ticks,
            "saturation.thrust": self.n_sat_thrust,
            "saturation.torque": self.n_sat_torque,
            "saturation.adaptation_skipped": self.n_windup_skips,
            "guard.substituted_commands": self.n_substituted,
            "guard.last_substitution": self.last_substitution,
            "guard.nonfinite_disturbance": self.n_nonfinite_disturbance,
            "ticks_bad_dt": self.n_bad_dt,
            "commands_published": self.n_commands,
            "theta_norms": list(diag.weight_norms),
            "theta_bounds": list(diag.weight_bounds),
            "psi_norm": diag.psi_norm,
            "psi_bound": diag.psi_bound,
            "projection_active": bool(diag.projection_active),
            "adaptation_frozen": self.frozen or fs.mode is not Mode.NOMINAL,
            "adaptive_resets": self.n_adaptive_resets,
            **self._phase_status(),
        }
        since = "" if last_tr is None else f" since t = {last_tr.t:.3f} s ({last_tr.reason})"
        new_substitution = self.n_substituted > self._n_substituted_seen
        self._n_substituted_seen = self.n_substituted
        if fs.mode is Mode.DISARMED:
            return LoopStatus("error", f"DISARMED{since}: zero thrust until ~/reset", values)
        if fs.mode is Mode.HOLD:
            return LoopStatus("warn", f"failsafe HOLD{since}: adaptation frozen, descending",
                              values)
        if not self.publishing:
            return LoopStatus("warn", "no pose estimate yet: publishing nothing", values)
        if new_substitution:
            return LoopStatus("warn", f"command replaced: {self.last_substitution}", values)
        if stale:
            return LoopStatus("warn", f"mocap stale: last pose {age:.3f} s old", values)
        if self.commander is not None and not self.commander.law_runs:
            return LoopStatus("ok", f"on the floor ({self.commander.phase.value})", values)
        return LoopStatus("ok", "flying", values)


def _hover_thrust(controller: Controller) -> float:
    """The law's model weight ``m g`` (N): the scale of the ARMED idle command."""
    model = controller.model
    return float(model.mass * model.gravity)


def _opt_float(v: object) -> float | None:
    return None if v is None else float(v)  # type: ignore[arg-type]


#: A time below this (s) is counted from a sim's zero, above it from the Unix epoch (~1e9 s).
EPOCH_LIKE = 1e8


def clock_hint(stamp: float, now: float) -> str:
    """What to change when the stamps and the node clock are on different time bases."""
    if abs(stamp) < EPOCH_LIKE <= abs(now):
        return ("; the poses carry sim time (a sim publishing the clock?) and this node runs "
                "on the wall clock: start it with use_sim_time:=true")
    if abs(now) < EPOCH_LIKE <= abs(stamp):
        return ("; the poses carry wall-clock time and this node runs on sim time: start it "
                "with use_sim_time:=false, or stop the other clock publisher")
    return ""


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


__all__ = [
    "ControlLoop",
    "Event",
    "LoopParams",
    "LoopStatus",
    "PoseOutcome",
    "TickOutput",
    "clock_hint",
    "fmt",
    "transition_text",
]
