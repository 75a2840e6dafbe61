"""A flight-stack test double in :func:`quadnn_core.sim.simulate`'s loop (its ``link``).

At each tick the output's link sends the tick's output over the stack's real transport; the
double takes it (waiting, in lockstep, for the setpoint the tick sent) and returns the command
its rate loop holds from then on. The simulated airframe's flight board must run the stack's
rate gains (:func:`stack_airframe`): the board model subtracts ``K Omega`` at the board rate.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np

from quadnn_core.airframe import AirframeParams
from quadnn_core.control.loop import TickOutput
from quadnn_core.types import Command


class StackDouble(Protocol):
    """What a test double offers the loop."""

    def serve(self, t: float, wait_setpoints: int = 0, timeout: float = 2.0) -> int:
        """Take what arrived by sim time ``t`` (waiting for ``wait_setpoints`` setpoints)."""

    def command(self, t: float) -> Command:
        """The command the stack applies from sim time ``t`` on (FRD, N and N m)."""


def stack_airframe(airframe: AirframeParams, gain: Sequence[float]) -> AirframeParams:
    """``airframe`` whose flight board runs the stack's P-only rate gain ``K`` (3,) N m s/rad
    (the sim's board model is the stack's rate loop: ``K Omega_sp`` held, ``- K Omega`` at the
    board rate)."""
    board = dataclasses.replace(airframe.board, enabled=True,
                                rate_damping=tuple(float(k) for k in np.asarray(gain)))
    return dataclasses.replace(airframe, board=board)


class DoubleLoop:
    """``simulate(..., link=DoubleLoop(link.send, double))``: output -> transport -> double."""

    def __init__(self, send: Callable[[TickOutput], bool], double: StackDouble, *,
                 timeout: float = 2.0) -> None:
        self.send = send
        self.double = double
        self.timeout = timeout
        self.ticks_sent = 0
        self.ticks_silent = 0  # ticks whose output sent nothing (stopped, DISARMED)

    def __call__(self, t: float, out: TickOutput | None, cmd: Command) -> Command:
        sent = out is not None and self.send(out)
        self.ticks_sent += int(sent)
        self.ticks_silent += int(not sent)
        got = self.double.serve(t, wait_setpoints=int(sent), timeout=self.timeout)
        if sent and got < 1:
            raise TimeoutError(f"the test double received no setpoint for the tick at "
                               f"t = {t:.3f} s within {self.timeout:g} s")
        return self.double.command(t)


__all__ = ["DoubleLoop", "StackDouble", "stack_airframe"]
