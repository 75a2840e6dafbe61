"""The simulated quadrotor airframe (paper Sec. III and V-A, V-B; docs/design.md section 4).

- :mod:`.params`: parameter sets (rigid body, rotors, aerodynamics, ground effect, wind);
- :mod:`.rotors`: X-layout rotor positions and thrust allocation with clipping;
- :mod:`.aero`, :mod:`.ground`, :mod:`.wind`: the disturbance models as functions of state;
- :mod:`.contact`: the floor (stiffness, damping, friction);
- :mod:`.model`: :class:`Airframe`, mapping ``(state, command, dt, rng)`` to the next state by RK4.

Frames as in :mod:`quadnn_core`: inertial NED, body FRD.
"""

from quadnn_core.airframe.aero import aero_wrench, drag_matrix, rotor_airspeeds, rotor_forces
from quadnn_core.airframe.ground import ground_effect_force, ground_effect_z
from quadnn_core.airframe.model import Airframe, AirframeState, StepInfo
from quadnn_core.airframe.params import (
    AeroParams,
    AirframeParams,
    ContactParams,
    FlightBoardParams,
    GroundEffectParams,
    RotorParams,
    WindParams,
)
from quadnn_core.airframe.rotors import (
    YAW_SIGNS,
    RotorAllocation,
    allocation_matrix,
    rotor_positions,
)
from quadnn_core.airframe.wind import (
    draw_noise,
    noise_std,
    stationary_std,
    wind_force,
    wind_rate,
)

__all__ = [
    "YAW_SIGNS",
    "AeroParams",
    "Airframe",
    "AirframeParams",
    "AirframeState",
    "ContactParams",
    "FlightBoardParams",
    "GroundEffectParams",
    "RotorAllocation",
    "RotorParams",
    "StepInfo",
    "WindParams",
    "aero_wrench",
    "allocation_matrix",
    "drag_matrix",
    "draw_noise",
    "ground_effect_force",
    "ground_effect_z",
    "noise_std",
    "rotor_airspeeds",
    "rotor_forces",
    "rotor_positions",
    "stationary_std",
    "wind_force",
    "wind_rate",
]
