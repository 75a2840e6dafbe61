"""The PX4 test double: PX4's offboard behaviour as the sim node applies it (docs/flying.md).

What PX4 1.16 documents and the double does, from the vehicle profile:

- normalisation inverse: a normalised setpoint ``c`` is the physical ``c / scale``
  (:class:`quadnn_core.vehicles.Px4Allocation`, PX4's allocation of the profile's ``CA_*``),
  after PX4's clipping to [-1, 1] (thrust: [-1, 0] along FRD z);
- ``body_rate``: PX4's rate controller, P only as ``quadnn vehicle px4-params`` sets it
  (``MC_<AXIS>RATE_K * P`` normalised units per rad/s, read back from the rows that tool
  writes), run at the board rate (``airframe.board.rate``): ``K (Omega_sp - Omega)``. The sim's
  flight board already runs ``-D clip(Omega)`` at that rate, so the double hands the board
  ``D = K`` on every axis (:meth:`board`) and the held command ``K Omega_sp``: the same code
  as the board damping of every other flight;
- ``thrust_and_torque``: only the allocator runs (the board's loop is off);
- offboard watchdog: without an ``OffboardControlMode`` for ``COM_OF_LOSS_T`` while in offboard,
  the failsafe (the double models ``COM_OBL_RC_ACT`` = disarm: motors off);
- arming state machine: ``VEHICLE_CMD_DO_SET_MODE`` offboard is accepted only while the
  heartbeat streams; ``VEHICLE_CMD_COMPONENT_ARM_DISARM`` arms unless the pre-flight checks
  fail (``preflight_checks_pass``, a test aid). Each command is answered (result, reason).
  Setpoints drive the motors only armed, in offboard, in the mode the heartbeat selects.

Pure Python (no rclpy): the sim node (:mod:`quadnn_ros.nodes.sim`) converts the messages.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from msg_bridge.interfaces import SIM_NODE
from quadnn_core.airframe import FlightBoardParams
from quadnn_core.config import ConfigError, param
from quadnn_core.types import Command
from quadnn_core.vehicles import Px4Allocation
from quadnn_tools.params_files import load_vehicle
from quadnn_tools.vehicle_cli import px4_params

FloatArray = NDArray[np.float64]

# PX4 1.16 values (VehicleStatus.msg, VehicleCommand.msg, VehicleCommandAck.msg)
NAV_MANUAL, NAV_OFFBOARD = 0, 14
ARMING_DISARMED, ARMING_ARMED = 1, 2
CMD_DO_SET_MODE, CMD_ARM_DISARM = 176, 400
RESULT_ACCEPTED, RESULT_DENIED, RESULT_UNSUPPORTED = 0, 2, 3
#: result_param1 of a denial (the double's own codes, named in ``Answer.reason``)
DENY_NO_HEARTBEAT, DENY_PREFLIGHT, DENY_MODE = 1, 2, 3
PX4_CUSTOM_MAIN_MODE_OFFBOARD = 6


@dataclass(frozen=True)
class Px4DoubleParams:
    """The PX4 test double's parameters (``px4.*`` of the sim node)."""

    profile: str = param("", doc="vehicle profile (stack px4) with PX4's CA_* parameters; its "
                                 "law gives the rate-loop gains px4-params writes")
    offboard_loss_timeout: float = param(0.5, unit="s", lo=0.0, lo_open=True,
                                         doc="COM_OF_LOSS_T (px4-params writes 0.5 s)")
    start: str = param("armed_offboard", choices=("armed_offboard", "disarmed"),
                       doc="armed_offboard: handed over in offboard flight at t = 0 (the "
                           "closed loop); disarmed: on the floor until an arm request")
    preflight_checks_pass: bool = param(True, doc="false: every arm request is denied (tests "
                                                  "the refusal path)")
    status_period: float = param(0.2, unit="s", lo=0.0, lo_open=True,
                                 doc="VehicleStatus period (PX4: 5 Hz) besides each change")


@dataclass(frozen=True)
class Answer:
    """The double's answer to a VehicleCommand (a VehicleCommandAck's fields)."""

    command: int
    result: int
    result_param1: int
    reason: str


def rate_gain(profile: Path, alloc: Px4Allocation) -> FloatArray:
    """PX4's P-only rate gain (3,) N m s/rad from the ``MC_*RATE_K``/``_P`` rows
    ``quadnn vehicle px4-params`` writes for ``profile``: ``K P`` normalised units per rad/s,
    times the N m of one unit."""
    rows = {name: float(value) for name, value, _ in px4_params(profile)}
    kp = np.array([rows[f"MC_{a}RATE_K"] * rows[f"MC_{a}RATE_P"]
                   for a in ("ROLL", "PITCH", "YAW")])
    return alloc.torque(kp)


class Px4Double:
    """PX4's offboard state machine and unit conversions (see the module). Times: sim s."""

    def __init__(self, params: Px4DoubleParams, board: FlightBoardParams) -> None:
        if not params.profile:
            raise ConfigError(SIM_NODE, "px4.profile",
                              "'': the PX4 test double needs the vehicle profile")
        path = Path(params.profile)
        vehicle = load_vehicle(path)
        if vehicle.stack != "px4":
            raise ConfigError(str(path), "stack", f"'{vehicle.stack}': the PX4 test double "
                                                  "needs a px4 profile")
        self.params = params
        self.alloc = Px4Allocation.from_params(vehicle.px4)
        #: PX4's P-only rate gain (3,) N m s/rad; None when the profile's law does not leave
        #: the damping to the board (then px4-params writes no rate gains: body_rate flies
        #: nothing, see ``rate_gain_error``)
        self.K: FloatArray | None = None
        self.rate_gain_error = ""
        try:
            self.K = rate_gain(path, self.alloc)
        except ConfigError as exc:
            self.rate_gain_error = str(exc)
        self._board = board
        self.armed = params.start == "armed_offboard"
        self.nav_state = NAV_OFFBOARD if self.armed else NAV_MANUAL
        self.failsafe = False
        self.mode: str | None = None  # set by the first heartbeat
        # a start in offboard flight counts as a heartbeat at t = 0
        self.last_heartbeat = 0.0 if self.armed else -math.inf
        self.heartbeats = 0
        self.changed = True  # publish a VehicleStatus now

    # -- heartbeat and watchdog ----------------------------------------------------------------
    def heartbeat(self, t: float, mode: str | None) -> None:
        """An OffboardControlMode selecting ``mode`` at sim time ``t``."""
        self.last_heartbeat = t
        self.heartbeats += 1
        self.mode = mode

    def alive(self, t: float) -> bool:
        """The offboard signal is present (a heartbeat within COM_OF_LOSS_T)."""
        return t - self.last_heartbeat <= self.params.offboard_loss_timeout

    def watchdog(self, t: float) -> str | None:
        """The failsafe, if the heartbeat is lost in offboard now; its description."""
        if self.nav_state != NAV_OFFBOARD or self.alive(t):
            return None
        age = t - self.last_heartbeat
        self.nav_state, self.failsafe, self.armed, self.changed = NAV_MANUAL, True, False, True
        return (f"offboard lost at t = {t:.3f} s (no OffboardControlMode for {age:.3f} s > "
                f"COM_OF_LOSS_T = {self.params.offboard_loss_timeout:g} s): failsafe, disarmed")

    # -- commands ------------------------------------------------------------------------------
    def command(self, t: float, command: int, param1: float, param2: float) -> Answer:
        """Answer a VehicleCommand (and apply it when accepted)."""
        if command == CMD_DO_SET_MODE:
            if round(param2) != PX4_CUSTOM_MAIN_MODE_OFFBOARD:
                return Answer(command, RESULT_DENIED, DENY_MODE,
                              f"main mode {param2:g}: the double knows offboard (6) only")
            if not self.alive(t):
                return Answer(command, RESULT_DENIED, DENY_NO_HEARTBEAT,
                              "offboard refused: no OffboardControlMode heartbeat")
            self.nav_state, self.failsafe, self.changed = NAV_OFFBOARD, False, True
            return Answer(command, RESULT_ACCEPTED, 0, "offboard")
        if command == CMD_ARM_DISARM:
            if param1 < 0.5:
                self.armed, self.changed = False, True
                return Answer(command, RESULT_ACCEPTED, 0, "disarmed")
            if not self.params.preflight_checks_pass:
                return Answer(command, RESULT_DENIED, DENY_PREFLIGHT,
                              "arming denied: pre-flight checks fail")
            self.armed, self.failsafe, self.changed = True, False, True
            return Answer(command, RESULT_ACCEPTED, 0, "armed")
        return Answer(command, RESULT_UNSUPPORTED, 0, f"command {command} unsupported")

    # -- setpoints -> what the motors get ------------------------------------------------------
    def _flying(self, mode: str) -> bool:
        if mode == "body_rate" and self.K is None:
            return False
        return self.armed and self.nav_state == NAV_OFFBOARD and self.mode == mode

    def rates_command(self, omega_sp: FloatArray, thrust_body: FloatArray) -> Command:
        """A VehicleRatesSetpoint -> the held command (FRD, SI) besides the board's
        ``-K Omega``: collective thrust and ``K Omega_sp``; zero unless flying body_rate."""
        if not self._flying("body_rate") or self.K is None:
            return Command(0.0, np.zeros(3))
        tb = np.clip(np.asarray(thrust_body, dtype=np.float64), -1.0, 1.0)
        tb[2] = min(tb[2], 0.0)
        return Command(self.alloc.collective_thrust(tb),
                       self.K * np.asarray(omega_sp, dtype=np.float64))

    def thrust_torque_command(self, thrust_body: FloatArray, c_torque: FloatArray) -> Command:
        """VehicleThrustSetpoint + VehicleTorqueSetpoint -> the command (FRD, SI); zero unless
        flying thrust_and_torque."""
        if not self._flying("thrust_and_torque"):
            return Command(0.0, np.zeros(3))
        tb = np.clip(np.asarray(thrust_body, dtype=np.float64), -1.0, 1.0)
        tb[2] = min(tb[2], 0.0)
        c = np.clip(np.asarray(c_torque, dtype=np.float64), -1.0, 1.0)
        return Command(self.alloc.collective_thrust(tb), self.alloc.torque(c))

    def board(self) -> FlightBoardParams:
        """The board loop for the current mode: PX4's P-only rate loop (``D = K``) in body-rate
        flight, none otherwise."""
        if self._flying("body_rate") and self.K is not None:
            return dataclasses.replace(self._board, enabled=True,
                                       rate_damping=tuple(float(k) for k in self.K))
        return dataclasses.replace(self._board, enabled=False)


__all__ = ["Answer", "Px4Double", "Px4DoubleParams", "rate_gain"]
