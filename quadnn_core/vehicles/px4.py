"""PX4's multicopter control allocation: SI wrench <-> normalised setpoints (docs/vehicles.md 1).

Body FRD, rotor thrust axis ``a = (0, 0, -1)``. Effectiveness column of rotor i (rows Mx, My, Mz,
Fx, Fy, Fz): ``[CT_i (p_i x a) - CT_i KM_i a ; CT_i a]`` (ActuatorEffectivenessRotors). The mix is
``pinv(B)`` scaled per axis (ControlAllocationPseudoInverse, ``normalize_rpy``): roll and pitch
share ``max(sqrt(|mix_r|^2 / (n_r/2)), sqrt(|mix_p|^2 / (n_p/2)))``, yaw takes ``max(mix_y)``,
each thrust axis the mean absolute non-zero entry. A normalised command ``c`` then produces the
physical wrench ``c / scale`` (rotors linear in the linearised command, see ``THR_MDL_FAC``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from quadnn_core.vehicles.params import Px4Params

FloatArray = NDArray[np.float64]

#: Entries of the mix below this count as zero (PX4 zeroes them after normalising).
_SMALL = 1e-3
_AXIS = np.array([0.0, 0.0, -1.0])


def effectiveness(params: Px4Params) -> FloatArray:
    """Effectiveness ``B`` (6, n): rotor commands in [0, 1] -> [Mx, My, Mz, Fx, Fy, Fz]."""
    p = np.column_stack([params.rotor_px, params.rotor_py, params.rotor_pz])
    ct = np.asarray(params.ct)
    km = np.asarray(params.km)
    B = np.empty((6, len(ct)))
    B[0:3, :] = (ct[:, None] * np.cross(p, _AXIS) - (ct * km)[:, None] * _AXIS).T
    B[3:6, :] = (ct[:, None] * _AXIS).T
    return B


def allocation_scale(mix: FloatArray) -> FloatArray:
    """PX4's per-axis scale (6,) of the un-normalised mix ``pinv(B)`` (n, 6)."""
    scale = np.ones(6)
    norms = []
    for axis in (0, 1):
        n_nonzero = int(np.count_nonzero(np.abs(mix[:, axis]) > _SMALL))
        norms.append(math.sqrt(float(mix[:, axis] @ mix[:, axis]) / (n_nonzero / 2.0))
                     if n_nonzero else 1.0)
    scale[0] = scale[1] = max(norms)
    scale[2] = float(np.max(mix[:, 2]))
    for axis in (5, 4, 3):  # z first: an axis without actuators takes the z scale
        col = np.abs(mix[:, axis])
        nz = col > np.finfo(np.float32).eps
        scale[axis] = float(col[nz].mean()) if nz.any() else scale[5]
    return scale


@dataclass(frozen=True)
class Px4Allocation:
    """PX4's allocation for one set of ``CA_*`` parameters.

    Attributes
    ----------
    effectiveness : (6, n) ``B``.
    scale : (6,) PX4's normalisation scale per axis (1/N m for torques, 1/N for thrust).
    mix : (n, 6) the normalised mix PX4 runs: normalised setpoint -> rotor commands.
    normalised_effectiveness : (6, n) ``pinv(mix)``: rotor commands -> normalised setpoint.
    """

    effectiveness: FloatArray
    scale: FloatArray
    mix: FloatArray
    normalised_effectiveness: FloatArray

    @classmethod
    def from_params(cls, params: Px4Params) -> Px4Allocation:
        B = effectiveness(params)
        raw: FloatArray = np.asarray(np.linalg.pinv(B), dtype=np.float64)
        scale = allocation_scale(raw)
        mix = raw / scale
        mix[np.abs(mix) < _SMALL] = 0.0
        return cls(B, scale, mix, np.asarray(np.linalg.pinv(mix), dtype=np.float64))

    @property
    def torque_per_unit(self) -> FloatArray:
        """N m per unit of normalised roll, pitch, yaw torque (3,)."""
        out: FloatArray = 1.0 / self.scale[0:3]
        return out

    @property
    def thrust_per_unit(self) -> float:
        """N per unit of normalised collective thrust (``-thrust_body[2]``)."""
        return float(1.0 / self.scale[5])

    def normalised_torque(self, tau: FloatArray) -> FloatArray:
        """Body torque (3,) N m -> PX4 normalised torque (3,) (``VehicleTorqueSetpoint.xyz``)."""
        out: FloatArray = np.asarray(tau, dtype=np.float64) * self.scale[0:3]
        return out

    def torque(self, c: FloatArray) -> FloatArray:
        """Normalised torque (3,) -> body torque (3,) N m (the inverse)."""
        out: FloatArray = np.asarray(c, dtype=np.float64) / self.scale[0:3]
        return out

    def thrust_body(self, T: float) -> FloatArray:
        """Collective thrust ``T`` N (along -z FRD) -> normalised ``thrust_body`` (3,) FRD."""
        return np.array([0.0, 0.0, -float(T) * self.scale[5]])

    def collective_thrust(self, thrust_body: FloatArray) -> float:
        """Normalised ``thrust_body`` (3,) FRD -> collective thrust N (the inverse)."""
        return float(-np.asarray(thrust_body, dtype=np.float64)[2] / self.scale[5])

    def rotor_commands(self, thrust_body: FloatArray, c_torque: FloatArray) -> FloatArray:
        """Linearised rotor commands (n,) PX4's mix gives a normalised setpoint (no clipping)."""
        sp = np.concatenate([np.asarray(c_torque, dtype=np.float64),
                             np.asarray(thrust_body, dtype=np.float64)])
        out: FloatArray = self.mix @ sp
        return out


def thrust_fraction(u: FloatArray | float, thr_mdl_fac: float) -> FloatArray:
    """``THR_MDL_FAC`` model: motor command ``u`` in [0, 1] -> thrust fraction
    ``(1 - f) u + f u^2`` of ``CA_ROTORn_CT``."""
    x = np.asarray(u, dtype=np.float64)
    out: FloatArray = (1.0 - thr_mdl_fac) * x + thr_mdl_fac * x * x
    return out


def motor_command(fraction: FloatArray | float, thr_mdl_fac: float) -> FloatArray:
    """Inverse of :func:`thrust_fraction` on [0, 1] (PX4's linearisation of the motor)."""
    y = np.asarray(fraction, dtype=np.float64)
    f = thr_mdl_fac
    if f == 0.0:
        return y.copy()
    out: FloatArray = (-(1.0 - f) + np.sqrt((1.0 - f) ** 2 + 4.0 * f * y)) / (2.0 * f)
    return out


#: PX4 1.16 mc_rate_control ranges (min, max) of the P and K gains per axis.
RATE_P_RANGE = {"ROLL": (0.01, 0.5), "PITCH": (0.01, 0.6), "YAW": (0.0, 0.6)}
RATE_K_RANGE = {"ROLL": (0.01, 5.0), "PITCH": (0.01, 5.0), "YAW": (0.0, 5.0)}


def rate_gains(damping: FloatArray, alloc: Px4Allocation) -> dict[str, tuple[float, float]]:
    """``MC_<AXIS>RATE_K`` and ``_P`` per axis so that the P-only rate loop applies damping
    ``D`` (3,) N m s/rad: ``K P = D / (N m per normalised unit)``; ``K = 1`` unless ``P`` would
    leave its range. Raises ``ValueError`` naming the axis when no pair in range fits."""
    D = np.asarray(damping, dtype=np.float64)
    out = {}
    for axis, d, kp in zip(("ROLL", "PITCH", "YAW"), D, D * alloc.scale[0:3], strict=True):
        p_lo, p_hi = RATE_P_RANGE[axis]
        k_lo, k_hi = RATE_K_RANGE[axis]
        p = min(max(float(kp), max(p_lo, 1e-6)), p_hi)
        k = float(kp) / p
        if not k_lo <= k <= k_hi or kp <= 0.0:
            raise ValueError(f"MC_{axis}RATE_K * MC_{axis}RATE_P = {kp:.6g} (damping {d:.6g} "
                             f"N m s/rad): expected a product in (0, {p_hi * k_hi:g}]")
        out[axis] = (k, p)
    return out
