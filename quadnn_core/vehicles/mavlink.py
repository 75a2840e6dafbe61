"""SI <-> MAVLink ``SET_ATTITUDE_TARGET`` in body-rate mode (docs/flying.md, MAVLink).

``type_mask = ATTITUDE_IGNORE`` (128): the autopilot reads ``body_roll_rate``,
``body_pitch_rate``, ``body_yaw_rate`` (rad/s, body FRD: quadnn's own body frame, no sign
change) and ``thrust`` in [0, 1]. PX4 maps ``thrust`` to ``thrust_body[2] = -thrust``, the
normalised collective of its allocator, so one unit is ``Px4Allocation.thrust_per_unit`` N;
ArduPilot reads it as a throttle only with ``GUID_OPTIONS`` bit 3 (else a climb rate).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE: rates and thrust only.
TYPE_MASK_BODY_RATES = 128
#: The quaternion field of an attitude-ignored setpoint (w, x, y, z; not read).
IGNORED_Q = (1.0, 0.0, 0.0, 0.0)
#: MAVLink's ``time_boot_ms`` is a uint32.
_MS_WRAP = 1 << 32


def normalised_thrust(T: float, thrust_per_unit: float) -> tuple[float, bool]:
    """Collective thrust ``T`` N -> MAVLink ``thrust`` in [0, 1], clipped?

    Raises ``ValueError`` for a non-finite ``T`` or a non-positive ``thrust_per_unit``.
    """
    if not math.isfinite(T):
        raise ValueError(f"thrust: expected a finite value in N, got {T!r}")
    if not thrust_per_unit > 0.0:
        raise ValueError(f"thrust_per_unit: expected > 0 N, got {thrust_per_unit!r}")
    raw = T / thrust_per_unit
    out = min(max(raw, 0.0), 1.0)
    return out, out != raw


def thrust_from_normalised(thrust: float, thrust_per_unit: float) -> float:
    """MAVLink ``thrust`` in [0, 1] -> collective thrust N (the inverse)."""
    return float(thrust) * thrust_per_unit


def time_boot_ms(t: float, t0: float) -> int:
    """``time_boot_ms`` (uint32, wraps) of node time ``t`` s for a link started at ``t0`` s."""
    return round((t - t0) * 1000.0) % _MS_WRAP


def rates_field(omega_sp: FloatArray) -> tuple[float, float, float]:
    """Body FRD rate setpoint (3,) rad/s -> (body_roll_rate, body_pitch_rate, body_yaw_rate),
    checked finite (``ValueError`` otherwise)."""
    w = np.asarray(omega_sp, dtype=np.float64)
    if w.shape != (3,) or not np.isfinite(w).all():
        raise ValueError(f"omega_sp: expected 3 finite rad/s, got {omega_sp!r}")
    return float(w[0]), float(w[1]), float(w[2])


#: PX4's custom mode: main mode in bits 16..23 of HEARTBEAT.custom_mode.
PX4_MAIN_MODE_SHIFT = 16
PX4_MAIN_MODE_OFFBOARD = 6
#: ArduCopter's flight-mode numbers (HEARTBEAT.custom_mode).
ARDUCOPTER_GUIDED = 4
ARDUCOPTER_GUIDED_NOGPS = 20


def offboard_custom_mode(autopilot: str) -> int:
    """The ``HEARTBEAT.custom_mode`` of the autopilot's offboard mode (``px4``: OFFBOARD,
    ``ardupilot``: GUIDED_NOGPS)."""
    if autopilot == "px4":
        return PX4_MAIN_MODE_OFFBOARD << PX4_MAIN_MODE_SHIFT
    if autopilot == "ardupilot":
        return ARDUCOPTER_GUIDED_NOGPS
    raise ValueError(f"autopilot: expected 'px4' or 'ardupilot', got {autopilot!r}")


def in_offboard(autopilot: str, custom_mode: int) -> bool:
    """Whether a HEARTBEAT's ``custom_mode`` is the autopilot's offboard mode."""
    if autopilot == "px4":
        return (custom_mode >> PX4_MAIN_MODE_SHIFT) & 0xFF == PX4_MAIN_MODE_OFFBOARD
    return custom_mode == offboard_custom_mode(autopilot)


def set_mode_params(autopilot: str) -> tuple[float, float, float]:
    """``MAV_CMD_DO_SET_MODE`` param1..3 that select the offboard mode: base mode
    CUSTOM_MODE_ENABLED, then PX4's main mode (6) or ArduCopter's mode number."""
    if autopilot == "px4":
        return 1.0, float(PX4_MAIN_MODE_OFFBOARD), 0.0
    return 1.0, float(offboard_custom_mode(autopilot)), 0.0


AUTOPILOTS = ("px4", "ardupilot")
