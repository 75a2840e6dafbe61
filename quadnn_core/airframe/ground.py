"""Ground effect (paper Sec. V-A, corrected in docs/design.md section 4).

The force acts along the inertial vertical, upwards (``-e3`` in NED), and depends on the height
``p_z = -z`` of the centre of mass above the floor (not on attitude; in the paper's forms not on
thrust either). The height used in the formula is floored at ``p_z_min``.

- ``"bounded"`` (default): ``f_g = -c_g (1/(4 p_z^2) - 1/(4 z0^2)) e3`` for ``p_z < z0``:
  continuous, zero at ``z0``, finite at the floor.
- ``"printed"``: the paper's ``f_g = -(c_g/(4 p_z^2) - c_g/(z0 - p_z)^2) e3``, which tends to
  ``+inf e3`` (down) as ``p_z -> z0`` from below; kept selectable for comparison.
- ``"thrust_scaled"``: the bounded force times ``T / (m g)``, so that the extra lift is a
  fraction of the rotors' thrust (as rotor theory has it, docs/design.md section 4): the
  paper's force at hover thrust, none with the rotors stopped.

All are zero for ``p_z >= z0``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from quadnn_core.airframe.params import GroundEffectParams

FloatArray = NDArray[np.float64]


def ground_effect_z(params: GroundEffectParams, p_z: float, thrust_ratio: float = 1.0) -> float:
    """NED z component of the ground-effect force (negative = lift), N, at height ``p_z`` m;
    ``thrust_ratio``: the rotors' thrust over the weight, ``T / (m g)`` (the thrust-scaled
    form's factor)."""
    h = max(p_z, params.p_z_min)
    if h >= params.z0:
        return 0.0
    if params.form != "printed":
        scale = thrust_ratio if params.form == "thrust_scaled" else 1.0
        return -scale * params.c_g * (1.0 / (4.0 * h * h) - 1.0 / (4.0 * params.z0 * params.z0))
    d = params.z0 - h
    return -(params.c_g / (4.0 * h * h) - params.c_g / (d * d))


def ground_effect_force(params: GroundEffectParams, p: FloatArray) -> FloatArray:
    """Ground-effect force (3,) in NED, N, for the centre-of-mass position ``p`` (3,) NED m."""
    return np.array([0.0, 0.0, ground_effect_z(params, -float(p[2]))])
