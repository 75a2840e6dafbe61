"""The vehicle side of a closed loop, steppable: airframe + flight board + mocap sensor.

:func:`quadnn_core.sim.simulate` drives a :class:`VehicleSession` in-process; the ROS ``sim``
node drives the same class and publishes what it returns, so both fly the same physics and
sensing. The session integrates from event to event (integrator grid, mocap frames, board
ticks) and holds the last command between calls; it never reads a clock.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from quadnn_core.airframe import Airframe, AirframeState, FlightBoardParams, StepInfo
from quadnn_core.faults import FaultSchedule, FrameFaults
from quadnn_core.ops import SCALAR, Comps, Ops
from quadnn_core.sensing import MocapSensor, PoseSample
from quadnn_core.types import Command

FloatArray = NDArray[np.float64]

TIME_TOL = 1e-9


def board_torque(D: Comps, limit: Any, Om: Comps, ns: Ops = SCALAR
                 ) -> tuple[Any, Any, Any]:
    """Onboard rate damping ``-D * clip(Omega, -limit, limit)`` (body FRD, N m; floats/rows)."""
    mn, mx = ns.minimum, ns.maximum
    lo = -limit
    return (-D[0] * mn(mx(Om[0], lo), limit), -D[1] * mn(mx(Om[1], lo), limit),
            -D[2] * mn(mx(Om[2], lo), limit))


class EventClock:
    """When the next event falls: integrator grid ``k h``, mocap frames, board ticks ``k /
    rate``, airframe changes. Shared by :class:`VehicleSession` and the batch (whose runs share
    one clock); every time is an exact multiple or a given instant, never an accumulated sum.
    """

    def __init__(self, t0: float, h: float, board_rate: float | None,
                 frames: MocapSensor | None, changes: Sequence[float] = ()) -> None:
        self.h = h
        self.k_int = round(t0 / h)
        self.board_period = 1.0 / board_rate if board_rate else math.inf
        self.k_board = 0
        self.frames = frames
        self.next_frame = frames.next_frame_time(t0) if frames is not None else math.inf
        # a change at t0 is kept: a fault in force from the start applies at the first events
        self.changes = sorted(t for t in changes if t > t0 - TIME_TOL)

    def next_time(self, t: float, target: float) -> float:
        """The next event after ``t`` (s), at most ``target``; steps on along the grid."""
        g = (self.k_int + 1) * self.h
        kb = self.k_board * self.board_period if self.board_period < math.inf else math.inf
        t_next = min(g, self.next_frame, kb, target, self.changes[0] if self.changes else math.inf)
        if t_next - g > -TIME_TOL:
            self.k_int += 1
        return t_next

    def next_event(self) -> float:
        """The time of the next airframe change, frame or board tick (s; inf: none)."""
        kb = self.k_board * self.board_period if self.board_period < math.inf else math.inf
        return min(self.next_frame, kb, self.changes[0] if self.changes else math.inf)

    def change_due(self, t: float) -> bool:
        """Whether an airframe change falls at ``t`` (taken)."""
        if self.changes and self.changes[0] <= t + TIME_TOL:
            self.changes.pop(0)
            return True
        return False

    def frame_due(self, t: float) -> float | None:
        """The capture time of a frame due at ``t`` (taken), else None."""
        tf = self.next_frame
        if self.frames is None or tf > t + TIME_TOL:
            return None
        self.next_frame = self.frames.frame_after(tf)
        return tf

    def board_due(self, t: float) -> bool:
        """Whether a flight-board tick falls at ``t`` (taken)."""
        if self.board_period < math.inf and self.k_board * self.board_period <= t + TIME_TOL:
            self.k_board += 1
            return True
        return False


class VehicleSession:
    """Airframe state, held command, flight board and mocap frames of one run.

    Parameters
    ----------
    airframe : the true vehicle; its params set the integrator rate and the flight board.
    initial_state : state at ``t = initial_state.t``.
    rng : the run's generator; child streams are spawned for wind and mocap, in that order.
    mocap : the motion-capture model, or ``None`` when the controller reads the true state.
    faults : injected faults; the time-windowed ones (blackouts, outlier bursts, rotor loss,
        mass change) act here, the rate-type ones (drops, latency, jitter) are folded into the
        ``mocap`` model by the caller (:meth:`FaultSchedule.mocap_params`).
    """

    def __init__(self, airframe: Airframe, initial_state: AirframeState,
                 rng: np.random.Generator, mocap: MocapSensor | None,
                 faults: FaultSchedule | None = None) -> None:
        self.airframe = airframe
        self._base_params = airframe.params
        self.faults = faults or FaultSchedule()
        self._frame_faults = FrameFaults.of(self.faults)
        self.state = initial_state
        self.t = float(initial_state.t)
        self.wind_rng, self.sensor_rng = rng.spawn(2)
        self.mocap = mocap
        p = airframe.params
        self.h = 1.0 / p.integrator_rate
        b = p.board
        self._board = b
        self.clock = EventClock(self.t, self.h, b.rate if b.enabled else None, mocap,
                                self.faults.airframe_change_times())
        self.tau_board = np.zeros(3)
        self._board_torque = False  # tau_board has a non-zero component
        self.command = Command(0.0, np.zeros(3))
        self.pending: deque[PoseSample] = deque()
        self.saturated = False
        self.last_info: StepInfo | None = None
        #: ``(t, v_z)`` of every first floor contact after a flight: the integrator step end
        #: (s) at which the vehicle reached the floor (NED z > 0) and its vertical speed there
        #: (m/s, NED: down positive)
        self.contacts: list[tuple[float, float]] = []
        self._floor = airframe.params.floor
        self._on_floor = self._floor and float(initial_state.p[2]) > 0.0

    def set_board(self, board: FlightBoardParams) -> None:
        """Replace the flight board's loop from now on (a flight stack's test double switching
        its rate loop on or off); its first tick is the next multiple of its period."""
        self._board = board
        c = self.clock
        c.board_period = 1.0 / board.rate if board.enabled else math.inf
        c.k_board = math.ceil(self.t / c.board_period - TIME_TOL) if board.enabled else 0
        if not board.enabled:
            self.tau_board = np.zeros(3)
            self._board_torque = False

    def applied_command(self) -> Command:
        """The held command plus the board torque: what the rotors are asked for now."""
        if not self._board_torque:
            return self.command
        return Command(self.command.T, self.command.tau + self.tau_board)

    @property
    def next_frame(self) -> float:
        """Capture time of the next mocap frame, s (inf without mocap)."""
        return self.clock.next_frame

    def _events_at_now(self) -> None:
        c, t = self.clock, self.t
        while c.change_due(t):
            self._rebuild_airframe()
        if self.mocap is not None:
            while (tf := c.frame_due(t)) is not None:
                s = self.mocap.measure(tf, self.state.p, self.state.R, self.sensor_rng)
                ok, dx, self._frame_faults = self._frame_faults.apply(tf, s is not None)
                if s is not None and ok:
                    if dx:
                        s = dataclasses.replace(s, p=s.p + np.array([dx, 0.0, 0.0]))
                    self.pending.append(s)
        if c.board_due(t):
            b = self._board
            self.tau_board = np.array(board_torque(b.rate_damping, b.rate_limit,
                                                   self.state.Omega.tolist()))
            self._board_torque = bool(self.tau_board.any())

    def _rebuild_airframe(self) -> None:
        """Apply the mass and rotor faults in force now to the true airframe."""
        base = self._base_params
        params = dataclasses.replace(
            base, mass=base.mass * self.faults.mass_factor(self.t),
            rotors=dataclasses.replace(base.rotors,
                                       efficiency=self.faults.rotor_efficiency(self.t)),
        )
        self.airframe = Airframe(params)

    def advance_to(self, t_target: float) -> None:
        """Integrate to ``t_target`` with the held command (events handled on the way).

        Events due at the current time (frames, board tick) are handled first, so calling this
        with ``t_target == self.t`` just processes them. ``saturated`` records whether any rotor
        was clipped since the last :meth:`set_command`.
        """
        self._events_at_now()
        while self.t < t_target - TIME_TOL:
            t_next = self.clock.next_time(self.t, t_target)
            self.state, info = self.airframe.step(self.state, self.applied_command(),
                                                  t_next - self.t, self.wind_rng)
            self.last_info = info
            self.saturated |= info.saturated
            self.t = t_next
            if self._floor:
                on = float(self.state.p[2]) > 0.0
                if on and not self._on_floor:
                    self.contacts.append((t_next, float(self.state.v[2])))
                self._on_floor = on
            self._events_at_now()

    def set_command(self, cmd: Command) -> None:
        """Hold ``cmd`` from now on."""
        self.command = cmd
        self.saturated = False

    def frames_available(self, t: float) -> list[PoseSample]:
        """Pop the mocap frames that have reached the consumer by time ``t`` (capture order)."""
        out = []
        while self.pending and self.pending[0].available_at <= t + TIME_TOL:
            out.append(self.pending.popleft())
        return out
