"""quadnn's FRD/SI command <-> PX4's messages (px4_msgs, release 1.16): pure functions.

Frames: the core's body frame is FRD and PX4's is FRD too, so body vectors pass unchanged
(the only ENU/FLU <-> NED/FRD conversion is at quadnn's own ROS topics, :mod:`msg_bridge.frames`).
Units: rates rad/s; thrust and torque are PX4's normalised [-1, 1] values
(:class:`quadnn_core.vehicles.Px4Allocation` converts SI to them). Stamps: PX4's ``timestamp``
is an integer of microseconds; quadnn writes the node-clock time of the tick, rounded to the
microsecond.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from px4_msgs.msg import (
    OffboardControlMode,
    VehicleCommand,
    VehicleCommandAck,
    VehicleRatesSetpoint,
    VehicleStatus,
    VehicleThrustSetpoint,
    VehicleTorqueSetpoint,
)

FloatArray = NDArray[np.float64]

#: PX4's custom main mode "offboard" (px4_custom_mode.h), param2 of VEHICLE_CMD_DO_SET_MODE.
PX4_CUSTOM_MAIN_MODE_OFFBOARD = 6
#: MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: param1 of VEHICLE_CMD_DO_SET_MODE.
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
#: The offboard modes an output uses (the OffboardControlMode flag it sets).
OFFBOARD_MODES = ("body_rate", "thrust_and_torque")

#: VehicleCommandAck results by value (PX4's names, for a refusal's message).
ACK_RESULTS = {
    VehicleCommandAck.VEHICLE_CMD_RESULT_ACCEPTED: "accepted",
    VehicleCommandAck.VEHICLE_CMD_RESULT_TEMPORARILY_REJECTED: "temporarily rejected",
    VehicleCommandAck.VEHICLE_CMD_RESULT_DENIED: "denied",
    VehicleCommandAck.VEHICLE_CMD_RESULT_UNSUPPORTED: "unsupported",
    VehicleCommandAck.VEHICLE_CMD_RESULT_FAILED: "failed",
    VehicleCommandAck.VEHICLE_CMD_RESULT_IN_PROGRESS: "in progress",
    VehicleCommandAck.VEHICLE_CMD_RESULT_CANCELLED: "cancelled",
}


def timestamp_us(nanoseconds: int) -> int:
    """A node-clock time in ns -> PX4 ``timestamp`` (us, rounded; >= 0)."""
    return max(0, (int(nanoseconds) + 500) // 1000)


def seconds_of(timestamp: int) -> float:
    """PX4 ``timestamp`` (us) -> seconds."""
    return int(timestamp) * 1e-6


def _vec3(v: FloatArray, name: str) -> list[float]:
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (3,):
        raise ValueError(f"{name}: expected 3 values, got shape {a.shape}")
    return [float(a[0]), float(a[1]), float(a[2])]


def offboard_control_mode(timestamp: int, mode: str) -> OffboardControlMode:
    """The offboard heartbeat for ``mode`` (``body_rate`` | ``thrust_and_torque``)."""
    if mode not in OFFBOARD_MODES:
        raise ValueError(f"offboard mode {mode!r}: expected one of {OFFBOARD_MODES}")
    msg = OffboardControlMode(timestamp=int(timestamp))
    setattr(msg, mode, True)
    return msg


def offboard_mode_of(msg: OffboardControlMode) -> str | None:
    """The setpoint a heartbeat selects, by PX4's priority (position first); None: none set.
    Only the two modes quadnn streams are named; a higher-priority flag gives its own name."""
    for flag in ("position", "velocity", "acceleration", "attitude", "body_rate",
                 "thrust_and_torque", "direct_actuator"):
        if getattr(msg, flag):
            return flag
    return None


def rates_setpoint(timestamp: int, omega_sp: FloatArray, thrust_body: FloatArray
                   ) -> VehicleRatesSetpoint:
    """``VehicleRatesSetpoint``: body FRD rates (3,) rad/s, normalised ``thrust_body`` (3,)."""
    r = _vec3(omega_sp, "omega_sp")
    return VehicleRatesSetpoint(timestamp=int(timestamp), roll=r[0], pitch=r[1], yaw=r[2],
                                thrust_body=_vec3(thrust_body, "thrust_body"))


def rates_of(msg: VehicleRatesSetpoint) -> tuple[float, FloatArray, FloatArray]:
    """(s, body FRD rates (3,) rad/s, normalised thrust_body (3,)) of a rates setpoint."""
    return (seconds_of(msg.timestamp), np.array([msg.roll, msg.pitch, msg.yaw], dtype=np.float64),
            np.array(msg.thrust_body, dtype=np.float64))


def thrust_setpoint(timestamp: int, thrust_body: FloatArray) -> VehicleThrustSetpoint:
    """``VehicleThrustSetpoint.xyz``: normalised thrust (3,), body FRD."""
    return VehicleThrustSetpoint(timestamp=int(timestamp), timestamp_sample=int(timestamp),
                                 xyz=_vec3(thrust_body, "thrust_body"))


def torque_setpoint(timestamp: int, c_torque: FloatArray) -> VehicleTorqueSetpoint:
    """``VehicleTorqueSetpoint.xyz``: normalised torque (3,), body FRD."""
    return VehicleTorqueSetpoint(timestamp=int(timestamp), timestamp_sample=int(timestamp),
                                 xyz=_vec3(c_torque, "c_torque"))


def xyz_of(msg: VehicleThrustSetpoint | VehicleTorqueSetpoint) -> tuple[float, FloatArray]:
    """(s, xyz (3,)) of a thrust or torque setpoint."""
    return seconds_of(msg.timestamp), np.array(msg.xyz, dtype=np.float64)


def vehicle_command(timestamp: int, command: int, param1: float = 0.0, param2: float = 0.0,
                    *, target_system: int = 1) -> VehicleCommand:
    """A ``VehicleCommand`` as px4_ros_com's offboard example sends it (from_external)."""
    for name, v in (("param1", param1), ("param2", param2)):
        if not math.isfinite(v):
            raise ValueError(f"{name}: expected a finite value, got {v!r}")
    return VehicleCommand(timestamp=int(timestamp), command=int(command), param1=float(param1),
                          param2=float(param2), target_system=int(target_system),
                          target_component=1, source_system=1, source_component=1,
                          from_external=True)


def arm_command(timestamp: int, arm: bool) -> VehicleCommand:
    """VEHICLE_CMD_COMPONENT_ARM_DISARM with param1 = 1 (arm) or 0 (disarm)."""
    return vehicle_command(timestamp, VehicleCommand.VEHICLE_CMD_COMPONENT_ARM_DISARM,
                           1.0 if arm else 0.0)


def offboard_mode_command(timestamp: int) -> VehicleCommand:
    """VEHICLE_CMD_DO_SET_MODE to PX4's offboard main mode."""
    return vehicle_command(timestamp, VehicleCommand.VEHICLE_CMD_DO_SET_MODE,
                           float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                           float(PX4_CUSTOM_MAIN_MODE_OFFBOARD))


def is_armed(msg: VehicleStatus) -> bool:
    """``arming_state`` is ARMED."""
    return bool(int(msg.arming_state) == int(VehicleStatus.ARMING_STATE_ARMED))


def is_offboard(msg: VehicleStatus) -> bool:
    """``nav_state`` is OFFBOARD."""
    return bool(int(msg.nav_state) == int(VehicleStatus.NAVIGATION_STATE_OFFBOARD))


def ack_text(msg: VehicleCommandAck) -> str:
    """One line for a command's ack: its command, PX4's result name and result_param1."""
    result = ACK_RESULTS.get(int(msg.result), f"result {int(msg.result)}")
    return f"command {int(msg.command)} {result} (result_param1 {int(msg.result_param1)})"


__all__ = [
    "ACK_RESULTS",
    "OFFBOARD_MODES",
    "PX4_CUSTOM_MAIN_MODE_OFFBOARD",
    "ack_text",
    "arm_command",
    "is_armed",
    "is_offboard",
    "offboard_control_mode",
    "offboard_mode_command",
    "offboard_mode_of",
    "rates_of",
    "rates_setpoint",
    "seconds_of",
    "thrust_setpoint",
    "timestamp_us",
    "torque_setpoint",
    "vehicle_command",
    "xyz_of",
]
