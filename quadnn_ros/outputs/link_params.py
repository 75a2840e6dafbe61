"""Parameters of the MAVLink and Crazyflie outputs (``mavlink.*``, ``crazyflie.*``), kept
apart from the outputs so that declaring them needs neither pymavlink nor cflib."""

from __future__ import annotations

from dataclasses import dataclass

from quadnn_core.config import param
from quadnn_core.vehicles.mavlink import AUTOPILOTS


@dataclass(frozen=True)
class MavlinkParams:
    """``mavlink.*`` of the controller node (read-only)."""

    url: str = param("udpout:127.0.0.1:14540",
                     doc="pymavlink connection to the autopilot: udpout:HOST:PORT (PX4 "
                         "SITL's offboard port 14540), tcp:HOST:PORT or a serial device")
    autopilot: str = param("px4", choices=AUTOPILOTS,
                           doc="px4 (OFFBOARD) or ardupilot (GUIDED_NOGPS)")
    target_system: int = param(1, lo=1, hi=255, doc="the autopilot's MAVLink system id")
    target_component: int = param(1, lo=0, hi=255, doc="the autopilot's component id")
    heartbeat_period: float = param(0.5, unit="s", lo=0.0, lo_open=True,
                                    doc="node time between two companion HEARTBEATs "
                                        "(sent from the tick)")


@dataclass(frozen=True)
class CrazyflieLinkParams:
    """``crazyflie.*`` of the controller node (read-only)."""

    uri: str = param("radio://0/80/2M/E7E7E7E7E7",
                     doc="cflib link URI: radio://0/CHANNEL/RATE/ADDRESS on a vehicle, "
                         "udp://HOST:PORT for the SITL or the test double")


__all__ = ["CrazyflieLinkParams", "MavlinkParams"]
