"""Parameters of the MAVLink and Crazyflie outputs (``mavlink.*``, ``crazyflie.*``): defined
with the other output parameters in :mod:`msg_bridge.interfaces` (declaring them needs neither
pymavlink nor cflib)."""

from msg_bridge.interfaces import CrazyflieLinkParams, MavlinkParams

__all__ = ["CrazyflieLinkParams", "MavlinkParams"]
