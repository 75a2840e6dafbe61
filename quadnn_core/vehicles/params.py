"""What a flight stack is told about the vehicle: PX4 control-allocation and Crazyflie constants.

These are the stack's beliefs (what the user loads onto the board), not the simulated truth
(:class:`quadnn_core.airframe.AirframeParams`); a vehicle profile carries both. Body FRD, SI.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from quadnn_core.config import ConfigError, param

#: Flight stacks a profile can name; ``none`` = a stock board with no offboard channel.
STACKS = ("none", "px4", "crazyflie")


@dataclass(frozen=True)
class Px4Params:
    """PX4 ``CA_*`` multicopter geometry and ``THR_MDL_FAC`` (rotors 0-3, thrust axis -z FRD).

    Defaults: the x500 numbers of PX4's ``control_allocator status`` that docs/vehicles.md
    section 1 reproduces.
    """

    rotor_px: tuple[float, ...] = param(
        (0.1515, -0.1515, 0.1515, -0.1515), unit="m", length=4,
        doc="CA_ROTORn_PX: rotor position, body x (forward)")
    rotor_py: tuple[float, ...] = param(
        (0.245, -0.1875, -0.245, 0.1875), unit="m", length=4,
        doc="CA_ROTORn_PY: rotor position, body y (right)")
    rotor_pz: tuple[float, ...] = param(
        (0.0, 0.0, 0.0, 0.0), unit="m", length=4,
        doc="CA_ROTORn_PZ: rotor position, body z (down)")
    ct: tuple[float, ...] = param(
        (6.5, 6.5, 6.5, 6.5), unit="N", lo=0.0, lo_open=True, length=4,
        doc="CA_ROTORn_CT: rotor thrust at full (linearised) command")
    km: tuple[float, ...] = param(
        (0.05, 0.05, -0.05, -0.05), unit="m", length=4,
        doc="CA_ROTORn_KM: yaw moment per unit thrust, signed by spin (+: counter-clockwise)")
    thr_mdl_fac: float = param(
        0.0, lo=0.0, hi=1.0,
        doc="THR_MDL_FAC f: rotor thrust fraction = (1 - f) u + f u^2 of the motor command u")


@dataclass(frozen=True)
class CrazyflieParams:
    """Crazyflie 2.x firmware constants (legacy quad-X power distribution, body FRD here).

    The firmware's motor command ``u16`` gives ``u16 / 65535 * motor_thrust_max`` newtons with
    battery compensation on; the commander's thrust is capped at ``thrust_cap``.
    """

    arm_length: float = param(0.046, unit="m", lo=0.0, lo_open=True,
                              doc="centre to motor hub (motors at 45 deg off the axes)")
    motor_thrust_max: float = param(0.12, unit="N", lo=0.0, lo_open=True,
                                    doc="THRUST_MAX: one motor's thrust at u16 = 65535")
    thrust_to_torque: float = param(0.006993, unit="m", lo=0.0, lo_open=True,
                                    doc="rotor drag torque per unit thrust")
    thrust_cap: int = param(60000, lo=1, hi=65535,
                            doc="largest thrust the commander accepts (uint16)")
    rate_loop_rate: float = param(500.0, unit="Hz", lo=0.0, lo_open=True,
                                  doc="firmware attitude-rate PID loop rate")

    @property
    def thrust_per_unit(self) -> float:
        """Collective thrust of one commander thrust unit (all four motors), N."""
        return 4.0 * self.motor_thrust_max / 65535.0

    @property
    def roll_torque_per_unit(self) -> float:
        """Roll (= pitch) torque of one rate-PID output unit (the mixer halves it per motor),
        N m."""
        return 2.0 * self.motor_thrust_max / 65535.0 * self.arm_length / math.sqrt(2.0)

    @property
    def yaw_torque_per_unit(self) -> float:
        """Yaw torque of one rate-PID output unit, N m."""
        return 4.0 * self.motor_thrust_max / 65535.0 * self.thrust_to_torque


@dataclass(frozen=True)
class VehicleParams:
    """The ``quadnn_vehicle`` block of a vehicle profile."""

    name: str = param("blade_200qx", doc="profile name")
    stack: str = param("none", choices=STACKS, doc="flight stack on the vehicle")
    px4: Px4Params = dataclasses.field(default_factory=Px4Params)
    crazyflie: CrazyflieParams = dataclasses.field(default_factory=CrazyflieParams)

    def __post_init__(self) -> None:
        if self.stack == "px4":
            xy = list(zip(self.px4.rotor_px, self.px4.rotor_py, strict=True))
            if len(set(xy)) < len(xy):
                raise ConfigError("", "px4.rotor_px", f"two rotors share a position: {xy}")
