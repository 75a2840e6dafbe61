"""Body-rate setpoints for a board that runs a P-only rate loop (docs/vehicles.md section 2).

The board applies ``K (Omega_sp - Omega)`` per body axis (FRD, N m), gain ``K`` in N m s/rad.
The law wants ``tau_law - D Omega``, ``D`` the board damping it assumes (``board.rate_damping``;
0 on an axis whose damping the law computes itself, yaw). Solving for the setpoint with the
estimate ``Omega_hat`` in place of the true rate:
``Omega_sp = K^-1 tau_law + (1 - K^-1 D) Omega_hat``; exact (no estimate needed) where ``K = D``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def body_rate_setpoint(tau_law: FloatArray, gain: FloatArray, damping: FloatArray,
                       omega_hat: FloatArray) -> FloatArray:
    """Rate setpoint (3,) rad/s, body FRD, that makes the board apply ``tau_law - D Omega``.

    Parameters
    ----------
    tau_law : (3,) N m, the law's torque without the board damping.
    gain : (3,) N m s/rad, the board's proportional rate gain ``K`` (> 0).
    damping : (3,) N m s/rad, the damping ``D`` the law assumes on the board (>= 0).
    omega_hat : (3,) rad/s, the estimated body rate.
    """
    K = np.asarray(gain, dtype=np.float64)
    if K.shape != (3,) or not np.all(K > 0.0):
        raise ValueError(f"gain: expected 3 positive N m s/rad, got {gain!r}")
    D = np.asarray(damping, dtype=np.float64)
    if D.shape != (3,) or not np.all(D >= 0.0):
        raise ValueError(f"damping: expected 3 non-negative N m s/rad, got {damping!r}")
    tau = np.asarray(tau_law, dtype=np.float64)
    w = np.asarray(omega_hat, dtype=np.float64)
    out: FloatArray = tau / K + (1.0 - D / K) * w
    return out


def applied_torque(omega_sp: FloatArray, gain: FloatArray, omega: FloatArray) -> FloatArray:
    """What a P-only rate loop applies: ``K (Omega_sp - Omega)``, (3,) N m."""
    out: FloatArray = np.asarray(gain, dtype=np.float64) * (
        np.asarray(omega_sp, dtype=np.float64) - np.asarray(omega, dtype=np.float64))
    return out
