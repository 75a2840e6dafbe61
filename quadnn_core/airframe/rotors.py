"""Rotor layout and thrust allocation of the X quadrotor (body FRD).

Rotor numbering, positions and spin
-----------------------------------
Rotors sit at ``d_i = L (cos a_i, sin a_i, 0)`` in {B} with ``a_i = 45, 135, 225, 315 deg``
(counted from forward towards right, i.e. clockwise seen from above), ``L`` the arm length:

====  ============  ===================  ========================  ===========
 i    position      d_i / (L/sqrt 2)     spin (seen from above)    yaw sign s_i
====  ============  ===================  ========================  ===========
 1    front-right   ( 1,  1, 0)          counter-clockwise         +1
 2    rear-right    (-1,  1, 0)          clockwise                 -1
 3    rear-left     (-1, -1, 0)          counter-clockwise         +1
 4    front-left    ( 1, -1, 0)          clockwise                 -1
====  ============  ===================  ========================  ===========

Rotor ``i`` exerts the force ``-T_i e3`` at ``d_i`` and the drag reaction torque
``s_i k_m T_i e3`` (a rotor spinning counter-clockwise seen from above, i.e. about ``-e3`` in FRD,
pushes the body about ``+e3``: nose to the right). Hence, with ``a = L / sqrt 2``::

    T    =  T1 + T2 + T3 + T4
    tau1 =  a (-T1 - T2 + T3 + T4)        (sum of d_i x (-T_i e3), roll)
    tau2 =  a ( T1 - T2 - T3 + T4)        (pitch)
    tau3 = k_m( T1 - T2 + T3 - T4)        (yaw)
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from quadnn_core.airframe.params import RotorParams
from quadnn_core.ops import SCALAR, Ops

FloatArray = NDArray[np.float64]

#: Yaw-torque sign ``s_i`` of rotors 1-4 (see the module docstring).
YAW_SIGNS: tuple[float, float, float, float] = (1.0, -1.0, 1.0, -1.0)

_ANGLES_DEG = (45.0, 135.0, 225.0, 315.0)
_UNIT_XY = ((1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0))


def rotor_positions(params: RotorParams) -> FloatArray:
    """Rotor hub positions ``d_i`` in {B} (FRD), shape (4, 3), m (rows are rotors 1-4)."""
    a = params.arm_length / math.sqrt(2.0)
    return np.array([[a * x, a * y, 0.0] for x, y in _UNIT_XY])


def allocation_matrix(params: RotorParams) -> FloatArray:
    """Matrix ``M`` (4, 4) with ``[T, tau1, tau2, tau3] = M [T1, T2, T3, T4]`` (N, N m)."""
    d = rotor_positions(params)
    M = np.empty((4, 4))
    M[0, :] = 1.0
    # tau = sum_i d_i x (-T_i e3) = sum_i T_i (-d_iy, d_ix, 0)
    M[1, :] = -d[:, 1]
    M[2, :] = d[:, 0]
    M[3, :] = params.yaw_moment_coeff * np.array(YAW_SIGNS)
    return M


class RotorAllocation:
    """Map between rotor thrusts ``T_i`` and the wrench ``(T, tau)`` for the X layout.

    Parameters
    ----------
    params : rotor parameters (arm length, thrust limit, yaw-moment coefficient).

    Attributes
    ----------
    positions : (4, 3) rotor positions ``d_i`` in {B}, m.
    matrix : (4, 4) ``M``, rotor thrusts -> ``[T, tau1, tau2, tau3]``.
    inverse : (4, 4) ``M^-1``.
    thrust_max : per-rotor thrust limit, N.
    """

    def __init__(self, params: RotorParams) -> None:
        a = params.arm_length / math.sqrt(2.0)
        k = params.yaw_moment_coeff
        if not (a > 0.0 and k > 0.0):
            raise ValueError("arm_length and yaw_moment_coeff must be > 0 (invertible allocation)")
        self.params = params
        self.positions = rotor_positions(params)
        self.matrix = allocation_matrix(params)
        self.inverse = np.linalg.inv(self.matrix)
        self.thrust_max = params.thrust_max
        # Rows of M are orthogonal, so M^-1 = M^T diag(1/4, 1/(4a^2), 1/(4a^2), 1/(4k^2)).
        self._c1 = 0.25 / a
        self._c3 = 0.25 / k

    def wrench(self, rotor_thrust: FloatArray) -> tuple[float, FloatArray]:
        """Collective thrust (N) and body torque (3,) N m produced by rotor thrusts (4,) N."""
        w = self.matrix @ np.asarray(rotor_thrust, dtype=np.float64)
        return float(w[0]), w[1:4].copy()

    def allocate(self, T: float, tau: FloatArray) -> tuple[FloatArray, bool]:
        """Rotor thrusts for a wrench, clipped to ``[0, thrust_max]``.

        Parameters
        ----------
        T : collective thrust, N.
        tau : (3,) body torque, N m.

        Returns
        -------
        rotor_thrust : (4,) clipped rotor thrusts, N.
        saturated : whether any rotor had to be clipped.
        """
        t = np.asarray(tau, dtype=np.float64)
        T_i, saturated = self.allocate_scalar(float(T), float(t[0]), float(t[1]), float(t[2]))
        return np.array(T_i), saturated

    def allocate_scalar(
        self, T: float, tau1: float, tau2: float, tau3: float
    ) -> tuple[tuple[float, float, float, float], bool]:
        """:meth:`allocate` on plain floats (the integrator's fast path)."""
        return allocate(T, tau1, tau2, tau3, self._c1, self._c3, self.thrust_max)


def allocate(T: Any, tau1: Any, tau2: Any, tau3: Any, c1: Any, c3: Any, hi: Any,
             ns: Ops = SCALAR) -> tuple[tuple[Any, Any, Any, Any], Any]:
    """Rotor thrusts (N) of the wrench ``(T, tau)`` clipped to ``[0, hi]``, and whether any was.

    Floats or rows (``ns``); ``c1 = 1 / (4 a)``, ``c3 = 1 / (4 k_m)`` (a = arm / sqrt 2).
    """
    # M^-1 [T, tau]: T_i = T/4 + (-d_iy tau1 + d_ix tau2)/(4 a^2) + s_i tau3 / (4 k)
    base = 0.25 * T
    r = c1 * tau1
    p = c1 * tau2
    y = c3 * tau3
    br = base - r
    bq = base + r
    x1, x2, x3, x4 = (br + p) + y, (br - p) - y, (bq - p) + y, (bq + p) - y
    sat = ((x1 < 0.0) | (x1 > hi) | (x2 < 0.0) | (x2 > hi) | (x3 < 0.0) | (x3 > hi)
           | (x4 < 0.0) | (x4 > hi))
    if sat if ns.scalar else ns.any(sat):
        mn, mx = ns.minimum, ns.maximum
        x1, x2, x3, x4 = (mn(mx(x1, 0.0), hi), mn(mx(x2, 0.0), hi), mn(mx(x3, 0.0), hi),
                          mn(mx(x4, 0.0), hi))
    return (x1, x2, x3, x4), sat
