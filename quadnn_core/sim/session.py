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

import numpy as np
from numpy.typing import NDArray

from quadnn_core.airframe import Airframe, AirframeState, FlightBoardParams, StepInfo
from quadnn_core.faults import FaultSchedule
from quadnn_core.sensing import MocapSensor, PoseSample
from quadnn_core.types import Command

FloatArray = NDArray[np.float64]

TIME_TOL = 1e-9


def board_torque(board_damping: tuple[float, ...], limit: float, Om: FloatArray) -> FloatArray:
    """Onboard rate damping ``-D * clip(Omega, -limit, limit)`` (body FRD, N m)."""
    return -np.asarray(board_damping) * np.clip(Om, -limit, limit)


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
        self._changes = [t for t in self.faults.airframe_change_times()
                         if t > initial_state.t + TIME_TOL]
        self._bursts = [[f.t0, f.count, f.value] for f in self.faults.outlier_bursts()]
        self.state = initial_state
        self.t = float(initial_state.t)
        self.wind_rng, self.sensor_rng = rng.spawn(2)
        self.mocap = mocap
        p = airframe.params
        self.h = 1.0 / p.integrator_rate
        self._k_int = round(self.t / self.h)
        b = p.board
        self._board = b
        self._board_period = 1.0 / b.rate if b.enabled else math.inf
        self._k_board = 0
        self.tau_board = np.zeros(3)
        self._board_torque = False  # tau_board has a non-zero component
        self.command = Command(0.0, np.zeros(3))
        self.next_frame = mocap.next_frame_time(self.t) if mocap is not None else math.inf
        self.pending: deque[PoseSample] = deque()
        self.saturated = False
        self.last_info: StepInfo | None = None

    def set_board(self, board: FlightBoardParams) -> None:
        """Replace the flight board's loop from now on (a flight stack's test double switching
        its rate loop on or off); its first tick is the next multiple of its period."""
        self._board = board
        self._board_period = 1.0 / board.rate if board.enabled else math.inf
        self._k_board = math.ceil(self.t / self._board_period - TIME_TOL) if board.enabled else 0
        if not board.enabled:
            self.tau_board = np.zeros(3)
            self._board_torque = False

    def applied_command(self) -> Command:
        """The held command plus the board torque: what the rotors are asked for now."""
        if not self._board_torque:
            return self.command
        return Command(self.command.T, self.command.tau + self.tau_board)

    def _events_at_now(self) -> None:
        tol = TIME_TOL
        while self._changes and self._changes[0] <= self.t + tol:
            self._changes.pop(0)
            self._rebuild_airframe()
        if self.mocap is not None:
            while self.next_frame <= self.t + tol:
                tf = self.next_frame
                s = self.mocap.measure(tf, self.state.p, self.state.R, self.sensor_rng)
                if s is not None and not self.faults.frame_blocked(tf):
                    for burst in self._bursts:
                        if burst[1] > 0 and tf >= burst[0] - tol:
                            burst[1] -= 1
                            s = dataclasses.replace(s, p=s.p + np.array([burst[2], 0.0, 0.0]))
                    self.pending.append(s)
                self.next_frame = self.mocap.frame_after(tf)
        b = self._board
        if b.enabled and self._k_board * self._board_period <= self.t + tol:
            self.tau_board = board_torque(b.rate_damping, b.rate_limit, self.state.Omega)
            self._board_torque = bool(self.tau_board.any())
            self._k_board += 1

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
            t_next = min((self._k_int + 1) * self.h, self.next_frame,
                         self._k_board * self._board_period, t_target,
                         self._changes[0] if self._changes else math.inf)
            if t_next - (self._k_int + 1) * self.h > -TIME_TOL:
                self._k_int += 1
            self.state, info = self.airframe.step(self.state, self.applied_command(),
                                                  t_next - self.t, self.wind_rng)
            self.last_info = info
            self.saturated |= info.saturated
            self.t = t_next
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
