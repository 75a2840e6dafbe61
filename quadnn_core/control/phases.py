"""Flight phases: from the floor, take off, hover, track, land, disarm (design.md 10).

Frame NED (z down; the floor is where the vehicle was armed, ``floor_z``), SI units. The
:class:`Commander` is the state machine :class:`~quadnn_core.control.loop.ControlLoop` asks
for the reference and the phase's shaping of the law's command::

    IDLE --arm--> ARMED --takeoff--> TAKEOFF --segment done--> HOVER <--> TRACK
      ^             |                                             |
      +--disarm-----+            IDLE <--spooled down-- LAND <--land--+

- IDLE: zero thrust, the law not stepped. ``arm`` needs a valid estimate from fresh poses
  and the vehicle at rest (slower than ``arm_max_speed``); the floor is defined where it is
  armed. A lost mocap on the floor never arms, and disarms an armed vehicle.
- ARMED: the rotors at ``idle_thrust`` x the law's hover thrust, zero torque.
- TAKEOFF: the command ramps linearly from the idle command to the law's over
  ``spool_time`` while the reference holds the floor; then a segment to ``takeoff_height``.
- HOVER / TRACK: the law alone; go-to goals and trajectories are segments planned from the
  reference's own state (continuous in p, v, a, j, also mid-segment).
- LAND: a segment to ``land_approach_height`` that ends descending at ``land_speed``, which
  continues through the floor; touchdown is detected from the estimate (height within
  ``touchdown_height`` of the floor, vertical speed below ``touchdown_speed`` and the reference
  ``touchdown_margin`` below it, for ``touchdown_time``: on the floor, not floating in ground
  effect), then the last command sent before it ramps to zero over ``spooldown_time`` ->
  IDLE (the law's command is no longer followed: on the floor its tick-to-tick variation,
  mocap noise differenced, would pass through the ramp).

The adaptive law (and any integrator) integrates only while airborne: from lift-off (the
estimate above ``liftoff_height``) to touchdown. Every transition is recorded with its reason.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from quadnn_core.config import ConfigError, param
from quadnn_core.trajectories.base import Trajectory
from quadnn_core.trajectories.segments import (
    Piecewise,
    SampledPath,
    Segment,
    Shifted,
    State,
    plan,
    stop_state,
)
from quadnn_core.types import Command, ReferenceSample, VehicleState

FloatArray = NDArray[np.float64]

#: Samples of a trajectory checked against the fence (over its duration, or 60 s).
FENCE_SAMPLES = 600


class Phase(enum.Enum):
    IDLE = "idle"
    ARMED = "armed"
    TAKEOFF = "takeoff"
    HOVER = "hover"
    TRACK = "track"
    LAND = "land"


AIRBORNE_PHASES = (Phase.TAKEOFF, Phase.HOVER, Phase.TRACK, Phase.LAND)


#: s, time constant of the at-rest test's low-pass of the estimated velocity (arm)
REST_TIME_CONSTANT = 0.2


@dataclass(frozen=True)
class PhaseParams:
    """Take-off, landing and planning limits (NED, SI)."""

    takeoff_height: float = param(1.0, unit="m", lo=0.05, doc="take-off height above the floor")
    max_speed: float = param(1.5, unit="m/s", lo=0.0, lo_open=True,
                             doc="speed limit of planned segments")
    takeoff_speed: float = param(0.5, unit="m/s", lo=0.0, lo_open=True,
                                 doc="speed limit of the take-off and landing segments")
    max_acc: float = param(2.0, unit="m/s^2", lo=0.0, lo_open=True,
                           doc="acceleration limit of planned segments")
    land_speed: float = param(0.2, unit="m/s", lo=0.01, hi=0.5,
                              doc="descent speed of the last part of a landing")
    land_approach_height: float = param(0.25, unit="m", lo=0.0,
                                        doc="height where the constant-speed descent starts")
    idle_thrust: float = param(0.05, lo=0.0, hi=0.5,
                               doc="ARMED thrust, fraction of the law's hover thrust")
    spool_time: float = param(0.6, unit="s", lo=0.0,
                              doc="take-off: ramp from the idle command to the law's")
    spooldown_time: float = param(0.3, unit="s", lo=0.0,
                                  doc="after touchdown: ramp from the law's command to zero")
    liftoff_height: float = param(0.03, unit="m", lo=0.0,
                                  doc="airborne (adaptation runs) above this height")
    touchdown_height: float = param(0.01, unit="m", lo=0.0,
                                    doc="touchdown: within this height of the floor")
    touchdown_speed: float = param(0.1, unit="m/s", lo=0.0, lo_open=True,
                                   doc="touchdown: vertical speed below this")
    touchdown_margin: float = param(0.05, unit="m", lo=0.0,
                                    doc="touchdown: the reference this far below the estimate "
                                        "(the vehicle is held up, not hovering in ground effect)")
    touchdown_time: float = param(0.1, unit="s", lo=0.0,
                                  doc="touchdown: all three conditions held this long")
    arm_max_speed: float = param(0.1, unit="m/s", lo=0.0, lo_open=True,
                                 doc="arm only at rest: estimated speed below this")
    track_duration: float = param(0.0, unit="s", lo=0.0,
                                  doc="a named trajectory started without a duration (the "
                                      "node's ~/start/<name>): flown this long, then a brake to "
                                      "a hover; 0: until the next request")
    fence_min: tuple[float, float, float] = param(
        (-10.0, -10.0, -5.0), unit="m", length=3, doc="geofence box, NED lower corner")
    fence_max: tuple[float, float, float] = param(
        (10.0, 10.0, 0.5), unit="m", length=3, doc="geofence box, NED upper corner")

    def __post_init__(self) -> None:
        if not all(lo < hi for lo, hi in zip(self.fence_min, self.fence_max, strict=True)):
            raise ConfigError("", "fence_max", f"{list(self.fence_max)} m: expected each "
                                               f"above fence_min {list(self.fence_min)} m")


@dataclass(frozen=True)
class Reply:
    """The answer to a request: accepted, and why not (or what was done)."""

    ok: bool
    message: str


@dataclass(frozen=True)
class PhaseTransition:
    t: float
    old: Phase
    new: Phase
    reason: str


@dataclass
class Commander:
    """The phase machine (see the module).

    Parameters
    ----------
    params : limits.
    hover_thrust : the law's model weight ``m g``, N (the idle command's scale).
    trajectories : named trajectories a ``track`` request can start.
    """

    params: PhaseParams = field(default_factory=PhaseParams)
    hover_thrust: float = 0.0
    trajectories: Mapping[str, Trajectory] = field(default_factory=dict)
    phase: Phase = Phase.IDLE
    floor_z: float = math.nan
    airborne: bool = False
    transitions: list[PhaseTransition] = field(default_factory=list)
    ref: Piecewise = field(default_factory=Piecewise)
    _done_at: float = math.inf  # end of the current segment or trajectory (HOVER then)
    _ramp: tuple[float, float, float] | None = None  # (t0, duration, from -> to: +1 / -1)
    _sent: Command | None = None  # the newest command :meth:`shape` returned
    _spool_from: Command | None = None  # the spool-down's start: the last command before it
    _touch_since: float | None = None
    _last: ReferenceSample | None = None
    #: the at-rest test's low-passed velocity (NED, m/s) and the time it refers to (s)
    _v_rest: FloatArray | None = None
    _t_rest: float = math.nan

    def _rest_filter(self, t: float, v: FloatArray) -> None:
        """Low-pass the estimated velocity for the at-rest test of :meth:`arm`: a single
        finite difference of mocap noise reaches 0.1 m/s now and then on a vehicle at rest
        (0.2 mm at 100 Hz: 0.05 m/s rms in norm)."""
        v = np.asarray(v, dtype=np.float64)
        if self._v_rest is None or not math.isfinite(float(self._v_rest.sum())):
            self._v_rest, self._t_rest = v.copy(), t
            return
        a = min(1.0, max(0.0, t - self._t_rest) / REST_TIME_CONSTANT)
        self._v_rest = self._v_rest + a * (v - self._v_rest)
        self._t_rest = t

    # -- requests -------------------------------------------------------------------------
    def arm(self, t: float, state: VehicleState | None, estimate_ok: bool) -> Reply:
        if self.phase is not Phase.IDLE:
            return Reply(False, f"arm refused: phase is {self.phase.value}, not idle")
        if state is None or not estimate_ok:
            return Reply(False, "arm refused: no valid pose estimate (mocap fresh and a "
                                "velocity estimate are required)")
        v = state.v if self._v_rest is None else self._v_rest
        speed = float(np.linalg.norm(v))
        if not speed < self.params.arm_max_speed:
            return Reply(False, f"arm refused: the vehicle moves at {speed:.3f} m/s (at rest "
                                f"below arm_max_speed = {self.params.arm_max_speed:g} m/s)")
        z = float(state.p[2])
        self.floor_z = z
        self.ref = Piecewise()
        self.ref.add(t, Segment(State.rest(state.p, _yaw(state)),
                                State.rest(state.p, _yaw(state)), 1.0))
        self._done_at = math.inf
        self._go(t, Phase.ARMED, f"armed on the floor at z = {z:.3f} m")
        return Reply(True, f"armed; floor at z = {z:.3f} m (NED)")

    def takeoff(self, t: float, height: float | None = None) -> Reply:
        p = self.params
        h = p.takeoff_height if height is None else float(height)
        if self.phase is not Phase.ARMED:
            return Reply(False, f"takeoff refused: phase is {self.phase.value}, not armed")
        if not h >= p.liftoff_height:
            return Reply(False, f"takeoff refused: height {h!r} m below liftoff_height "
                                f"{p.liftoff_height} m")
        here = self._state(t)
        goal = State.rest(here.p + np.array([0.0, 0.0, -h]), here.yaw)
        if (why := self._outside(goal.p)) is not None:
            return Reply(False, f"takeoff refused: goal {why}")
        seg = plan(here, goal, p.takeoff_speed, p.max_acc)
        start = t + p.spool_time
        self.ref.add(start, seg)
        self._done_at = start + seg.T
        self._ramp = (t, p.spool_time, 1.0)
        self._go(t, Phase.TAKEOFF, f"to {h:g} m in {seg.T:.2f} s after a {p.spool_time:g} s "
                                   "spool-up")
        return Reply(True, f"taking off to {h:g} m")

    def goto(self, t: float, goal: FloatArray, yaw: float | None = None) -> Reply:
        if self.phase not in (Phase.HOVER, Phase.TRACK):
            return Reply(False, f"go-to refused: phase is {self.phase.value} (hover or track "
                                "needed)")
        g = np.asarray(goal, dtype=np.float64)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            return Reply(False, f"go-to refused: goal {g.tolist()} is not a finite 3-vector")
        if (why := self._outside(g)) is not None:
            return Reply(False, f"go-to refused: goal {why}; holding")
        here = self._state(t)
        end = State.rest(g, here.yaw if yaw is None else float(yaw))
        T = self._plan_from(t, here, end)
        self._done_at = t + T
        self._go(t, Phase.TRACK, f"go-to {np.round(g, 3).tolist()} m in {T:.2f} s")
        return Reply(True, f"going to {np.round(g, 3).tolist()} m (NED) in {T:.2f} s")

    def track(self, t: float, trajectory: Trajectory | str,
              duration: float | None = None) -> Reply:
        """Fly a named or given trajectory from its start (reached by a segment), for
        ``duration`` s (None: a sampled path's own length, a named one's forever), then
        brake to a hover."""
        if self.phase not in (Phase.HOVER, Phase.TRACK):
            return Reply(False, f"trajectory refused: phase is {self.phase.value} (hover or "
                                "track needed)")
        if isinstance(trajectory, str):
            if trajectory not in self.trajectories:
                return Reply(False, f"trajectory refused: unknown name {trajectory!r} "
                                    f"(known: {', '.join(self.trajectories) or 'none'})")
            traj = self.trajectories[trajectory]
        else:
            traj = trajectory
        if duration is None and isinstance(traj, SampledPath):
            duration = traj.duration
        if duration is not None and not duration > 0.0:
            return Reply(False, f"trajectory refused: duration {duration!r} s, expected > 0")
        span = 60.0 if duration is None else duration
        for k in range(FENCE_SAMPLES + 1):
            tk = span * k / FENCE_SAMPLES
            if (why := self._outside(traj.sample(tk).p)) is not None:
                return Reply(False, f"trajectory refused: at t = {tk:.2f} s its position "
                                    f"{why}; holding")
        here = self._state(t)
        first = State.of(traj.sample(0.0))
        T = self._plan_from(t, here, first)
        self.ref.add(t + T, Shifted(traj))
        self._done_at = math.inf if duration is None else t + T + duration
        self._go(t, Phase.TRACK, f"trajectory {getattr(traj, 'name', '?')} after a "
                                 f"{T:.2f} s segment to its start")
        return Reply(True, f"tracking {getattr(traj, 'name', 'trajectory')}")

    def land(self, t: float) -> Reply:
        p = self.params
        if self.phase not in (Phase.TAKEOFF, Phase.HOVER, Phase.TRACK):
            return Reply(False, f"land refused: phase is {self.phase.value}")
        here = self._state(t)
        approach = here.p.copy()
        approach[2] = self.floor_z - p.land_approach_height
        down = np.array([0.0, 0.0, p.land_speed])
        z3 = np.zeros(3)
        seg = plan(here, State(approach, down, z3, z3, here.yaw), p.takeoff_speed, p.max_acc)
        self.ref.add(t, seg)
        self._done_at = math.inf
        self._ramp = None
        self._touch_since = None
        self._go(t, Phase.LAND, f"approach to {p.land_approach_height:g} m in {seg.T:.2f} s, "
                                f"then down at {p.land_speed:g} m/s")
        return Reply(True, "landing")

    def disarm(self, t: float, reason: str = "disarm requested") -> Reply:
        if self.phase is Phase.IDLE:
            return Reply(True, "already disarmed")
        was = self.phase
        self._to_idle(t, reason)
        note = " in the air: motors stopped" if was in AIRBORNE_PHASES else ""
        return Reply(True, f"disarmed{note}")

    # -- per tick ---------------------------------------------------------------------------
    def update(self, t: float, state: VehicleState | None) -> None:
        """Automatic transitions at tick time ``t`` from the estimate ``state``."""
        p = self.params
        if state is not None and self.phase is Phase.IDLE:
            self._rest_filter(t, state.v)
        if state is not None and math.isfinite(self.floor_z):
            height = self.floor_z - float(state.p[2])
            # lift-off, also when it comes only after the take-off segment (a heavy vehicle)
            if (self.phase in (Phase.TAKEOFF, Phase.HOVER, Phase.TRACK) and not self.airborne
                    and height > p.liftoff_height):
                self.airborne = True
            if self.phase is Phase.LAND and self._ramp is None:
                below = self._last is not None and (
                    float(self._last.p[2]) - float(state.p[2]) > p.touchdown_margin)
                touching = (height < p.touchdown_height and below
                            and abs(float(state.v[2])) < p.touchdown_speed)
                if not touching:
                    self._touch_since = None
                elif self._touch_since is None:
                    self._touch_since = t
                elif t - self._touch_since >= p.touchdown_time:
                    self.airborne = False
                    self._ramp = (t, p.spooldown_time, -1.0)
                    self._spool_from = self._sent
                    self.transitions.append(PhaseTransition(
                        t, Phase.LAND, Phase.LAND,
                        f"touchdown at height {height:.3f} m: spooling down"))
        if self.phase in (Phase.TAKEOFF, Phase.TRACK) and t >= self._done_at:
            if self.phase is Phase.TRACK and not isinstance(self.ref.piece_at(t)[1], Segment):
                # a trajectory's time is up: brake to a hover from where the reference is
                here = self._state(t)
                seg = plan(here, stop_state(here, p.max_speed, p.max_acc), p.max_speed,
                           p.max_acc)
                self.ref.add(t, seg)
                self._done_at = t + seg.T
                return
            self._go(t, Phase.HOVER, "segment done" if self.phase is Phase.TRACK
                     else "take-off done")
        if self._ramp is not None:
            t0, dur, sign = self._ramp
            if t - t0 >= dur:
                self._ramp = None
                if sign < 0.0:
                    self._to_idle(t, "landed: spooled down")

    def reference(self, t: float) -> ReferenceSample | None:
        if not self.ref.pieces:
            return None
        self._last = self.ref.sample(t)
        return self._last

    @property
    def law_runs(self) -> bool:
        """The law is stepped (it flies or spools); otherwise the floor command is sent."""
        return self.phase in AIRBORNE_PHASES

    def floor_command(self) -> Command:
        """IDLE: nothing; ARMED: the idle thrust, no torque."""
        if self.phase is Phase.ARMED:
            return Command(self.params.idle_thrust * self.hover_thrust, np.zeros(3))
        return Command(0.0, np.zeros(3))

    def shape(self, t: float, cmd: Command) -> Command:
        """The law's command ``cmd`` blended with the idle command while spooling up; while
        spooling down, the last command sent before touchdown scaled to zero (``cmd`` unused).
        Both linear in time: each tick's change is at most ``1 / (ramp time x rate)`` of the
        difference (the spool-down's, of the command it starts from)."""
        out = cmd
        if self._ramp is not None:
            t0, dur, sign = self._ramp
            lam = 1.0 if dur <= 0.0 else min(max((t - t0) / dur, 0.0), 1.0)
            if sign > 0.0:
                idle = self.params.idle_thrust * self.hover_thrust
                out = Command(idle + lam * (cmd.T - idle), lam * np.asarray(cmd.tau))
            else:
                if self._spool_from is None:  # no command sent before: start from this one
                    self._spool_from = cmd
                k = 1.0 - lam
                held = self._spool_from
                out = Command(k * held.T, k * np.asarray(held.tau))
        self._sent = out
        return out

    def recover(self, t: float, state: VehicleState) -> None:
        """After a failsafe HOLD: hover where the vehicle is (the old plan is stale)."""
        if self.phase in (Phase.HOVER, Phase.TRACK, Phase.TAKEOFF, Phase.LAND):
            self.ref.add(t, Segment(State.rest(state.p, _yaw(state)),
                                    State.rest(state.p, _yaw(state)), 1.0))
            self._done_at = math.inf
            self._ramp = None
            self._spool_from = self._sent = None  # the failsafe's commands were sent since
            self.airborne = True
            if self.phase is not Phase.HOVER:
                self._go(t, Phase.HOVER, "failsafe HOLD ended: hovering where the vehicle is")

    # -- helpers ----------------------------------------------------------------------------
    def _to_idle(self, t: float, reason: str) -> None:
        if self.ref.pieces:  # the reference rests where it is, not below the floor (a landing's
            here = self._state(t)  # descent would carry on through it)
            p = here.p.copy()
            if math.isfinite(self.floor_z):
                p[2] = min(float(p[2]), self.floor_z)
            self.ref.add(t, Segment(State.rest(p, here.yaw), State.rest(p, here.yaw), 1.0))
        self.airborne = False
        self._ramp = None
        self._spool_from = None
        self._sent = None
        self._touch_since = None
        self._done_at = math.inf
        self._go(t, Phase.IDLE, reason)

    def _go(self, t: float, new: Phase, reason: str) -> None:
        self.transitions.append(PhaseTransition(t, self.phase, new, reason))
        self.phase = new

    def _state(self, t: float) -> State:
        return State.of(self.ref.sample(t))

    def _plan_from(self, t: float, here: State, end: State) -> float:
        """Add the segment from the reference's state ``here`` at ``t`` to ``end`` within the
        limits; when no single segment keeps them (a reversal at speed: the start's jerk makes
        a long one overshoot), a brake to a stop first, then the segment from there. Returns
        the time to ``end`` (s); raises ValueError when neither plan exists."""
        v, a = self.params.max_speed, self.params.max_acc
        try:
            seg = plan(here, end, v, a)
        except ValueError:
            stop = plan(here, stop_state(here, v, a), v, a)
            rest = State.of(stop.sample(stop.T))
            seg = plan(rest, end, v, a)
            self.ref.add(t, stop)
            self.ref.add(t + stop.T, seg)
            return stop.T + seg.T
        self.ref.add(t, seg)
        return seg.T

    def _outside(self, p: FloatArray) -> str | None:
        lo, hi = np.array(self.params.fence_min), np.array(self.params.fence_max)
        if np.all(p >= lo) and np.all(p <= hi):
            return None
        return (f"{np.round(p, 3).tolist()} m (NED) is outside the fence "
                f"[{list(self.params.fence_min)}, {list(self.params.fence_max)}] m")


def _yaw(state: VehicleState) -> float:
    return math.atan2(float(state.R[1, 0]), float(state.R[0, 0]))


__all__ = ["AIRBORNE_PHASES", "Commander", "Phase", "PhaseParams", "PhaseTransition", "Reply"]
