"""SI <-> Crazyflie units: cflib's rate-mode ``send_setpoint`` and the firmware rate PID.

Rate mode (``flightmode.stabModeRoll/Pitch/Yaw = 0``) through cflib's legacy
``Commander.send_setpoint(roll, pitch, yawrate, thrust)``: rates in deg/s with cflib packing
``-pitch`` and the firmware inverting yaw, so for body FRD rates ``(p, q, r)``:
``roll = deg(p)``, ``pitch = -deg(q)``, ``yawrate = deg(r)`` (docs/vehicles.md section 3).
Thrust: an integer in ``[0, thrust_cap]``, one unit = ``4 motor_thrust_max / 65535`` N.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from quadnn_core.vehicles.params import CrazyflieParams

FloatArray = NDArray[np.float64]

#: FRD body rate -> cflib (roll, pitch, yawrate) sign per axis.
_RATE_SIGN = np.array([1.0, -1.0, 1.0])


def rates_to_cflib(omega_sp: FloatArray) -> FloatArray:
    """Body FRD rate setpoint (3,) rad/s -> cflib ``(roll, pitch, yawrate)`` (3,) deg/s."""
    out: FloatArray = _RATE_SIGN * np.degrees(np.asarray(omega_sp, dtype=np.float64))
    return out


def rates_from_cflib(rpy_deg: FloatArray) -> FloatArray:
    """cflib ``(roll, pitch, yawrate)`` (3,) deg/s -> body FRD rates (3,) rad/s."""
    out: FloatArray = np.radians(_RATE_SIGN * np.asarray(rpy_deg, dtype=np.float64))
    return out


def thrust_command(T: float, params: CrazyflieParams) -> tuple[int, bool]:
    """Collective thrust ``T`` N -> commander thrust (int in ``[0, thrust_cap]``), clipped?

    Raises ``ValueError`` for a non-finite ``T``.
    """
    if not math.isfinite(T):
        raise ValueError(f"thrust: expected a finite value in N, got {T!r}")
    raw = round(T / params.thrust_per_unit)
    cmd = min(max(raw, 0), params.thrust_cap)
    return int(cmd), cmd != raw


def thrust_from_command(cmd: int, params: CrazyflieParams) -> float:
    """Commander thrust (int) -> collective thrust N (the inverse, exact on the grid)."""
    return float(cmd) * params.thrust_per_unit


def torque_per_unit(params: CrazyflieParams) -> FloatArray:
    """N m per rate-PID output unit about body x, y, z (3,)."""
    r = params.roll_torque_per_unit
    return np.array([r, r, params.yaw_torque_per_unit])


def rate_kp(damping: FloatArray, params: CrazyflieParams) -> FloatArray:
    """Rate-PID ``kp`` (3,) (output units per deg/s) that applies damping ``D`` (3,) N m s/rad."""
    out: FloatArray = (np.asarray(damping, dtype=np.float64) / torque_per_unit(params)
                       * math.pi / 180.0)
    return out


def rate_damping(kp: FloatArray, params: CrazyflieParams) -> FloatArray:
    """Board damping (3,) N m s/rad of rate-PID gains ``kp`` (3,) (the inverse)."""
    out: FloatArray = (np.asarray(kp, dtype=np.float64) * torque_per_unit(params)
                       * 180.0 / math.pi)
    return out
