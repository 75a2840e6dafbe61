"""Flight stacks' units and parameters: PX4 allocation, Crazyflie units, body-rate setpoints.

Pure numpy (no ROS). Body FRD, SI unless a name says otherwise; docs/vehicles.md has the maths.
"""

from quadnn_core.vehicles.params import STACKS, CrazyflieParams, Px4Params, VehicleParams
from quadnn_core.vehicles.px4 import Px4Allocation
from quadnn_core.vehicles.rates import applied_torque, body_rate_setpoint

__all__ = ["STACKS", "CrazyflieParams", "Px4Allocation", "Px4Params", "VehicleParams",
           "applied_torque", "body_rate_setpoint"]
