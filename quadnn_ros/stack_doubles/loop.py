"""A flight-stack test double in :func:`quadnn_core.sim.simulate`'s loop (its ``link``).

At each tick the output's link sends the tick's output over the stack's real transport; the
double takes it (waiting, in lockstep, for the setpoint the tick sent) and returns the command
its rate loop holds from then on. The simulated airframe's flight board must run the stack's
rate gains (:func:`stack_airframe`): the board model subtracts ``K Omega`` at the board rate.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from quadnn_core.airframe import Airframe, AirframeParams
from quadnn_core.control.loop import TickOutput
from quadnn_core.controllers.registry import make_controller
from quadnn_core.faults import FaultSchedule
from quadnn_core.sim import simulate
from quadnn_core.sim.log import SimLog
from quadnn_core.trajectories import make_trajectory
from quadnn_core.types import Command
from quadnn_tools.params_files import profile_scenario, resolve_run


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


def fly_profile(profile: Path, *, link: DoubleLoop | None = None,
                gain: Sequence[float] | None = None, faults: Sequence[str] = (),
                duration: float = 20.0, seed: int = 0,
                reference: Mapping[str, Any] | None = None) -> SimLog:
    """The profile's own flight (its reference, controller and airframe, as ``quadnn sim
    --profile`` flies it) for ``duration`` s; with ``link`` through a double whose rate gain
    ``gain`` the simulated board runs; ``reference`` (a trajectory spec with ``type``)
    replaces the profile's."""
    sc = profile_scenario(profile)
    if reference is not None:
        sc = dataclasses.replace(sc, trajectory=dict(reference))
    run = resolve_run(sc, controller_file=profile, sim_file=profile,
                      sim_overrides={"duration": float(duration)})
    air = run.airframe if gain is None else stack_airframe(run.airframe, gain)
    spec = dict(sc.trajectory)
    traj = make_trajectory(str(spec.pop("type")), spec)
    ctrl = make_controller("nn", run.controller_params, source=run.controller_source)
    return simulate(Airframe(air), ctrl, traj, run.sim, np.random.default_rng(seed),
                    faults=FaultSchedule.parse(list(faults)), link=link)


def mavlink_double(profile: Path, url: str, **kwargs: Any) -> Any:
    """The MAVLink autopilot double of a px4 profile on ``url`` (``udpin:HOST:PORT``): its rate
    gain is what PX4 applies with the ``MC_*RATE_K``/``_P`` that ``quadnn vehicle px4-params``
    writes (``K P / scale``), its thrust per unit the profile's allocation."""
    from quadnn_core.vehicles import Px4Allocation
    from quadnn_core.vehicles.px4 import rate_gains
    from quadnn_ros.stack_doubles.mavlink_autopilot import MavlinkAutopilotDouble
    from quadnn_tools.params_files import load_vehicle
    from quadnn_tools.vehicle_cli import board_damping

    alloc = Px4Allocation.from_params(load_vehicle(profile).px4)
    kp = rate_gains(board_damping(profile), alloc)
    gain = np.array([k * p for k, p in kp.values()]) / alloc.scale[0:3]
    return MavlinkAutopilotDouble(url, gain, alloc.thrust_per_unit, **kwargs)


def crazyflie_double(profile: Path, host: str, port: int, **kwargs: Any) -> Any:
    """The Crazyflie firmware double of a crazyflie profile on ``host:port``, with the rate
    PID gains ``quadnn vehicle crazyflie-params`` writes (``params``: the firmware's constants,
    default the profile's)."""
    from quadnn_ros.stack_doubles.crazyflie_firmware import CrazyflieFirmwareDouble
    from quadnn_tools.params_files import load_vehicle
    from quadnn_tools.vehicle_cli import crazyflie_params

    params = kwargs.pop("params", None) or load_vehicle(profile).crazyflie
    kp = [x for name, x in crazyflie_params(profile) if name.endswith("_kp")]
    return CrazyflieFirmwareDouble(host, port, kp, params, **kwargs)


__all__ = ["DoubleLoop", "StackDouble", "crazyflie_double", "fly_profile", "mavlink_double",
           "stack_airframe"]
