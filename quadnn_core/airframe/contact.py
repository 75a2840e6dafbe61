"""Floor contact: a penalty floor at ``z = 0`` (NED) with damping and friction.

Written once on scalars (floats or ``(B,)`` rows through :mod:`quadnn_core.ops`); the
derivative :func:`~quadnn_core.airframe.model.make_rhs` adds it, so both simulators fly it.
With the penetration ``d = p_z`` (NED z, positive below the floor, m) and ``d > 0``:

- normal force ``N = max(0, k d + c dd/dt)`` up (``-N e3``): it never pulls;
- friction ``f_xy = -mu N v_xy / sqrt(|v_xy|^2 + v_s^2)``: Coulomb, regularised below ``v_s``;
- body torque (FRD) ``-N r_f ((R^T e3)_y, -(R^T e3)_x)`` levels a tilted vehicle on its feet
  (``r_f``: foot radius), ``-N c_w Omega_xy`` damps its roll and pitch, and
  ``-mu N r_f Omega_z / sqrt(Omega_z^2 + (v_s / r_f)^2)`` is the feet's yaw friction.

Its constants are zero for a run without a floor, so a batch row of such a run adds nothing.
The floor's backstop (:func:`~quadnn_core.airframe.model.floor_contact`) clamps a vehicle
that reached ``max_penetration``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from quadnn_core.airframe.ground import ground_effect_z
from quadnn_core.airframe.params import AirframeParams
from quadnn_core.ops import SCALAR, Ops


class ContactConstants(NamedTuple):
    """Constants of :func:`contact_wrench` (floats, or ``(B,)`` rows)."""

    k: Any  # stiffness, N/m (0: no floor)
    c: Any  # damping, N s/m
    mu: Any  # friction coefficient
    vs2: Any  # slip speed squared, m^2/s^2
    rf: Any  # foot radius, m
    mu_rf: Any  # mu r_f, m
    cw: Any  # angular damping, m s
    ws2: Any  # yaw slip rate squared (v_s / r_f)^2, 1/s^2

    @staticmethod
    def of(params: AirframeParams) -> ContactConstants:
        c = params.contact
        on = 1.0 if params.floor else 0.0
        ws = c.slip_speed / c.foot_radius
        return ContactConstants(on * c.stiffness, on * c.damping, on * c.friction,
                                c.slip_speed ** 2, on * c.foot_radius,
                                on * c.friction * c.foot_radius, on * c.angular_damping,
                                ws * ws)


def normal_force(d: Any, dd: Any, c: ContactConstants, ns: Ops = SCALAR) -> Any:
    """``N = max(0, k d + c dd/dt)`` where ``d > 0`` (penetration m, its rate m/s), else 0; N."""
    return ns.where(d > 0.0, ns.maximum(c.k * d + c.c * dd, 0.0), 0.0)


def contact_wrench(d: Any, vx: Any, vy: Any, vz: Any, r20: Any, r21: Any, w1: Any, w2: Any,
                   w3: Any, c: ContactConstants, ns: Ops = SCALAR
                   ) -> tuple[Any, Any, Any, Any, Any, Any]:
    """The floor's force (NED, N) and torque (body FRD, N m) at penetration ``d = p_z`` (m).

    ``v`` NED m/s, ``(r20, r21)`` the first two entries of ``R^T e3`` (R body->NED, row-major
    ``R[2, 0:2]``), ``w`` body rad/s. Returns ``(f_x, f_y, f_z, tau_1, tau_2, tau_3)``, all zero
    off the floor.
    """
    sqrt = ns.sqrt
    N = normal_force(d, vz, c, ns)
    slide = c.mu * N / sqrt(vx * vx + vy * vy + c.vs2)
    n_rf = N * c.rf
    n_cw = N * c.cw
    return (-slide * vx, -slide * vy, -N,
            -n_rf * r21 - n_cw * w1,
            n_rf * r20 - n_cw * w2,
            -(c.mu_rf * N) * w3 / sqrt(w3 * w3 + c.ws2))


def resting_depth(params: AirframeParams) -> float:
    """Penetration (m, NED z) at which the floor carries the vehicle level, at rest, rotors
    off: ``k d = m g - lift``, the lift being what the ground effect gives without thrust."""
    c = params.contact
    lift = (-ground_effect_z(params.ground, 0.0, 0.0) if params.ground.enabled else 0.0)
    return min(max(params.hover_thrust - lift, 0.0) / c.stiffness, c.max_penetration)


def starts_on_floor(params: AirframeParams, z0: float) -> bool:
    """Whether an initial NED height ``z0`` (m) puts the vehicle on the floor: it then starts
    at rest at :func:`resting_depth` with its rotors stopped."""
    return params.floor and z0 >= 0.0
