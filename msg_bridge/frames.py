"""REP-103 (ENU world, FLU body) <-> quadnn_core (NED world, FRD body), and stamps.

Both conversions are the same reflection-pair ``P = diag(1, -1, -1)`` (a rotation by pi about
x: x stays, y and z flip; docs/design.md section 1):

- world vectors: ``p = P p_enu``. The core's inertial frame is then (x_mocap, -y_mocap,
  -z_mocap): right-handed with z down, which is all the dynamics need (gravity ``+g e3``). It is
  "NED" in the core's sense when the mocap's x axis points north; the bridge never re-orders
  axes, so positions keep the arena's x;
- body vectors: ``omega_frd = P omega_flu``, ``tau_frd = P tau_flu``;
- rotations: ``R = P R_enu_flu P``;
- collective thrust ``T`` is the same number (``+force.z`` in FLU).

``P`` is its own inverse, so every function below is its own inverse too. This module imports
numpy and the core only, so it is testable without ROS.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from quadnn_core.so3 import quat_to_rot, rot_to_quat

FloatArray = NDArray[np.float64]

P = np.diag([1.0, -1.0, -1.0])


def world_vec(v: FloatArray) -> FloatArray:
    """ENU <-> NED world vector (position, velocity): ``P v``."""
    return np.array([v[0], -v[1], -v[2]], dtype=np.float64)


def body_vec(v: FloatArray) -> FloatArray:
    """FLU <-> FRD body vector (rate, torque): ``P v``."""
    return np.array([v[0], -v[1], -v[2]], dtype=np.float64)


def rotation(R: FloatArray) -> FloatArray:
    """ENU/FLU <-> NED/FRD rotation matrix: ``P R P``."""
    return np.asarray(P @ R @ P, dtype=np.float64)


def quaternion(q_xyzw: FloatArray) -> FloatArray:
    """ENU/FLU <-> NED/FRD quaternion ``[x, y, z, w]`` (same rotation as :func:`rotation`).

    ``P R(q) P`` is the rotation of the quaternion ``[x, -y, -z, w]``.
    """
    return np.array([q_xyzw[0], -q_xyzw[1], -q_xyzw[2], q_xyzw[3]], dtype=np.float64)


def rotation_of_quaternion(q_xyzw: FloatArray) -> FloatArray:
    """Rotation matrix of a quaternion ``[x, y, z, w]`` (normalised first)."""
    q = np.asarray(q_xyzw, dtype=np.float64)
    return quat_to_rot(q / math.sqrt(float(q @ q)))


def quaternion_of_rotation(R: FloatArray) -> FloatArray:
    """Unit quaternion ``[x, y, z, w]`` (``w >= 0``) of a rotation matrix."""
    return rot_to_quat(R)


#: ``builtin_interfaces/Time.sec`` is an int32: the stamps it can hold are
#: ``[STAMP_SEC_MIN, STAMP_SEC_MAX + 1)`` s (to the nanosecond).
STAMP_SEC_MIN = -(2**31)
STAMP_SEC_MAX = 2**31 - 1


def stamp_to_sec(sec: int, nanosec: int) -> float:
    """``builtin_interfaces/Time`` fields -> seconds (float)."""
    return float(sec) + 1e-9 * float(nanosec)


def sec_to_stamp(t: float) -> tuple[int, int]:
    """Seconds -> ``(sec, nanosec)`` with ``0 <= nanosec < 1e9`` (rounded to the nanosecond).

    Raises
    ------
    ValueError
        If ``t`` is not finite, or rounds to a ``sec`` outside the int32 of
        ``builtin_interfaces/Time`` (``t`` outside about ``[-2147483648, 2147483648)`` s).
    """
    if not math.isfinite(t):
        raise ValueError(f"stamp {t!r} is not finite")
    sec, nsec = STAMP_SEC_MAX + 1, 0
    if abs(t) < 2.0**32:  # else t * 1e9 could overflow; out of range anyway
        sec, nsec = divmod(round(t * 1e9), 1_000_000_000)
    if not STAMP_SEC_MIN <= sec <= STAMP_SEC_MAX:
        raise ValueError(f"stamp {t!r} s is outside the range of builtin_interfaces/Time "
                         f"[{STAMP_SEC_MIN}, {STAMP_SEC_MAX + 1}) s (its sec field is an int32)")
    return int(sec), int(nsec)
