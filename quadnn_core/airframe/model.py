"""The simulated quadrotor: rigid body (eqs. 4-5) with rotors, aerodynamics, ground effect, wind.

Frames as in :mod:`quadnn_core`: inertial NED, body FRD, ``R`` body->NED, thrust ``-T R e3``.

The airframe maps ``(state, command, dt, rng)`` to the next state; it owns no clock and no
random generator. One classic RK4 step integrates, in a single state vector,

- ``dp/dt = v``, ``dR/dt = R S(Omega)``                                           (4a, 4b)
- ``m dv/dt = -T R e3 + f_d + m g e3``, ``J dOmega/dt = -Omega x J Omega + tau + tau_d``  (5a, 5b)
- the wind ``dv_w/dt = rate ⊙ (-(v_w - mean) + gain ⊙ w_d)`` (:mod:`.wind`),
- the motor lag ``dT_i/dt = (T_ci - T_i) / time_constant`` when ``time_constant > 0``,

with ``f_d = f_aero + f_w + f_g`` and ``tau_d = tau_aero`` (:mod:`.aero`, :mod:`.wind`,
:mod:`.ground`). The command is held over the step; the rotor command ``T_ci`` is the clipped
allocation of ``(T, tau)`` (:mod:`.rotors`). After each step ``R`` is projected back onto SO(3)
and the floor (``z <= 0``) is enforced.

The derivative is a kernel (:func:`make_rhs`, :mod:`quadnn_core.ops`): plain Python floats here
(at this size several times faster than numpy, whose calls cost about a microsecond each),
``(B,)`` rows in :mod:`quadnn_core.sim.batch`. A new physics term goes into :func:`make_rhs`
(and its constants into :func:`rhs_constants`): both simulators fly it.
:meth:`Airframe.disturbance` evaluates the same models through the readable numpy functions
of the sub-modules; the tests hold the two equal.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from quadnn_core.airframe.aero import aero_wrench
from quadnn_core.airframe.contact import (
    ContactConstants,
    contact_wrench,
    resting_depth,
    starts_on_floor,
)
from quadnn_core.airframe.ground import ground_effect_z
from quadnn_core.airframe.params import MAX_LAG_STEP_RATIO, AirframeParams, WindParams
from quadnn_core.airframe.rotors import RotorAllocation, allocate
from quadnn_core.airframe.wind import noise_std, wind_force
from quadnn_core.ops import SCALAR, Comps, Ops
from quadnn_core.so3 import orthonormalize
from quadnn_core.types import Command, VehicleState

FloatArray = NDArray[np.float64]
_Rhs = Callable[[Comps, Comps], list[Any]]

# Layout of the integrator's state vector.
_P, _V, _R, _W, _VW, _TR, _N = 0, 3, 6, 15, 18, 21, 25

# A step end closer than this to a wind-sample boundary counts as reaching it (s).
_TIME_TOL = 1e-9
# Above this deviation of R^T R from I one Newton step would not reach 1e-12: use the SVD.
_ORTHO_NEWTON_MAX = 1e-6


def _frozen(a: FloatArray) -> FloatArray:
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class AirframeState:
    """Full simulator state (arrays are read-only).

    Attributes
    ----------
    t : time, s.
    p : (3,) centre-of-mass position, NED, m.
    v : (3,) centre-of-mass velocity, NED, m/s.
    R : (3, 3) rotation body (FRD) -> inertial (NED).
    Omega : (3,) angular velocity in {B} (FRD), rad/s.
    v_w : (3,) wind velocity, NED, m/s.
    w_d : (3,) held wind noise sample (variance ``noise_power / sample_time``).
    t_next_wind : time at which the next noise sample is drawn, s.
    rotor_thrust : (4,) actual rotor thrusts T_1..T_4, N (the motor-lag state; without lag the
        clipped command of the last step).
    """

    t: float
    p: FloatArray
    v: FloatArray
    R: FloatArray
    Omega: FloatArray
    v_w: FloatArray
    w_d: FloatArray
    t_next_wind: float
    rotor_thrust: FloatArray

    def vehicle(self) -> VehicleState:
        """The rigid-body part as a :class:`~quadnn_core.types.VehicleState` (writable copies)."""
        return VehicleState(self.p.copy(), self.v.copy(), self.R.copy(), self.Omega.copy())

    def vehicle_view(self) -> VehicleState:
        """The rigid-body part without copies: its arrays are this state's read-only ones (the
        simulator's per-tick truth; a writer gets an error, not a changed state)."""
        return VehicleState(self.p, self.v, self.R, self.Omega)


@dataclass(frozen=True)
class StepInfo:
    """What one :meth:`Airframe.step` applied.

    Attributes
    ----------
    saturated : the allocation clipped at least one rotor to ``[0, thrust_max]``.
    T_c : the clipped rotor thrust commands T_1..T_4, N (the thrusts acting without motor lag;
        with lag the actual thrusts approach them, see ``AirframeState.rotor_thrust``).
    T : collective thrust of ``T_c``, N.
    moment_map : (3, 4) rotor thrusts -> body torque (the allocation matrix's rows 1-3).
    """

    saturated: bool
    T_c: tuple[float, float, float, float]
    T: float
    moment_map: FloatArray

    @property
    def rotor_thrust(self) -> FloatArray:
        """(4,) ``T_c`` as an array, N (made when asked: most steps never are)."""
        return _frozen(np.array(self.T_c))

    @property
    def tau(self) -> FloatArray:
        """(3,) body torque of ``T_c``, N m (computed when asked)."""
        return np.asarray(self.moment_map @ self.rotor_thrust)


class RhsConstants(NamedTuple):
    """Constants of the derivative: floats (one run) or ``(B,)`` rows (a batch).

    A term that is off has zero constants, so a batch row of a run without it adds nothing.
    """

    inv_m: Any  # 1 / m, 1/kg
    mg: Any  # m g, N
    ij: tuple[Any, Any, Any]  # 1 / J_i
    jd: tuple[Any, Any, Any]  # j2 - j3, j3 - j1, j1 - j2
    a: Any  # arm / sqrt 2, m
    k_m: Any  # yaw moment coefficient, m
    inv_tau: Any  # 1 / motor time constant (0: no lag)
    cA: Any  # aero c_a + c_dx (0: aero off), s/m
    cB: Any  # c_a + c_dy
    cb: Any  # c_b
    cAB_a2: Any  # (cA + cB) a^2
    air: Any  # 1.0 when the wind enters the rotor airspeed, else 0.0
    drag: tuple[Any, Any, Any]  # wind drag (0: wind off), N s^2/m^2
    rate: tuple[Any, Any, Any]  # wind rates (0: wind off), 1/s
    signed: Any  # signed square of the wind drag
    z0: Any  # ground-effect height (0: ground effect off), m
    h_min: Any
    c_g: Any
    cg4: Any
    cg4_z0: Any
    bounded: Any  # bounded or thrust-scaled (True), or printed ground-effect form
    scaled: Any  # thrust-scaled ground effect (True): the bounded force times T / (m g)
    inv_mg: Any  # 1 / (m g), 1/N
    contact: ContactConstants  # the floor (zero without one)


class RhsFlags(NamedTuple):
    """Which terms any run has (Python bools: they select code, not values)."""

    aero: bool
    wind: bool
    wind_air: bool
    signed_all: bool  # every run squares the drag signed
    signed_mixed: bool  # runs differ (``RhsConstants.signed`` is a row)
    ground: bool
    printed: bool  # some run uses the printed ground-effect form
    lag: bool
    scaled: bool  # some run uses the thrust-scaled ground-effect form
    contact: bool  # some run has a floor


def rhs_constants(params: AirframeParams) -> tuple[RhsConstants, RhsFlags]:
    """The constants and flags of ``params``' derivative (floats)."""
    m = params.mass
    j1, j2, j3 = params.inertia
    a = params.rotors.arm_length / math.sqrt(2.0)
    tc = params.rotors.time_constant
    ae = params.aero
    on = 1.0 if ae.enabled else 0.0
    cA, cB, cb = on * (ae.c_a + ae.c_dx), on * (ae.c_a + ae.c_dy), on * ae.c_b
    wi = params.wind
    w_on = wi.enabled
    gr = params.ground
    z0 = gr.z0 if gr.enabled else 0.0
    cg4 = 0.25 * gr.c_g
    zero3 = (0.0, 0.0, 0.0)
    drag = (wi.drag[0], wi.drag[1], wi.drag[2]) if w_on else zero3
    rate = (wi.rate[0], wi.rate[1], wi.rate[2]) if w_on else zero3
    c = RhsConstants(
        1.0 / m, m * params.gravity, (1.0 / j1, 1.0 / j2, 1.0 / j3), (j2 - j3, j3 - j1, j1 - j2),
        a, params.rotors.yaw_moment_coeff, 1.0 / tc if tc > 0.0 else 0.0, cA, cB, cb,
        # sum_i T_i (cA y_i^2 + cB x_i^2) = (cA + cB) a^2 T for the X layout
        (cA + cB) * a * a, 1.0 if w_on and wi.in_rotor_airspeed else 0.0,
        drag, rate, wi.signed_square, z0,
        gr.p_z_min, gr.c_g, cg4, cg4 / (gr.z0 * gr.z0), gr.form != "printed",
        gr.form == "thrust_scaled", 1.0 / (m * params.gravity) if params.gravity > 0.0 else 0.0,
        ContactConstants.of(params))
    f = RhsFlags(ae.enabled, w_on, w_on and wi.in_rotor_airspeed, wi.signed_square, False,
                 gr.enabled, gr.enabled and gr.form == "printed", tc > 0.0,
                 gr.enabled and gr.form == "thrust_scaled", params.floor)
    return c, f


def make_rhs(c: RhsConstants, f: RhsFlags, ns: Ops = SCALAR) -> _Rhs:
    """The derivative ``rhs(y, u)`` of the integrator state, for floats or rows (``ns``).

    ``y`` follows the ``_P.._N`` layout (25 values with motor lag; without, the first 21:
    the held thrusts are not state); ``u = (T_c1..T_c4 / time_constant,
    c_w1..c_w3, rotor_terms)`` with ``c_w = rate ⊙ (mean + gain ⊙ w_d)`` holds the step's
    constant inputs (the :func:`rotor_terms` of the held thrusts, without lag).
    Returns the 25 derivatives as a list (``ns.stack`` makes the engine's array of it).
    Built for rows, the constants' rows fix ``B``.
    """
    inv_m, mg = c.inv_m, c.mg
    ij1, ij2, ij3 = c.ij
    jd1, jd2, jd3 = c.jd
    inv_tau = c.inv_tau
    aero_on, wind_on, wind_air, lag = f.aero, f.wind, f.wind_air, f.lag
    air_all = wind_air and ns.all(c.air == 1.0)
    cA, cB, cb, cAB_a2, air = c.cA, c.cB, c.cb, c.cAB_a2, c.air
    kx, ky, kz = c.drag
    rx, ry, rz = c.rate
    signed_all, signed_mixed, signed = f.signed_all, f.signed_mixed, c.signed
    ground_on, printed = f.ground, f.printed
    c_g, z0, h_min, cg4, cg4_z0, bounded = c.c_g, c.z0, c.h_min, c.cg4, c.cg4_z0, c.bounded
    scaled_on, scaled, inv_mg = f.scaled, c.scaled, c.inv_mg
    contact_on, cc = f.contact, c.contact
    where, mx, absf, any_, scalar = ns.where, ns.maximum, ns.abs, ns.any, ns.scalar
    zero = 0.0 * inv_m  # 0.0, or a row of zeros: every entry of the result has the same shape

    def rhs(y: Comps, u: Comps) -> list[Any]:
        if lag:  # the thrusts are state: their wrench changes within the step
            (_, _, pz, vx, vy, vz, r00, r01, r02, r10, r11, r12, r20, r21, r22,
             w1, w2, w3, wx, wy, wz, T1, T2, T3, T4) = y
            T, tau1, tau2, tau3, Sy, qa, qb = rotor_terms(T1, T2, T3, T4, c)
        else:  # held over the step: computed once, with the inputs; not integrated
            (_, _, pz, vx, vy, vz, r00, r01, r02, r10, r11, r12, r20, r21, r22,
             w1, w2, w3, wx, wy, wz) = y
            T, tau1, tau2, tau3, Sy, qa, qb = u[7], u[8], u[9], u[10], u[11], u[12], u[13]
        # eq. (5a) times m: -T R e3 + m g e3 (+ f_d below)
        nT = -T
        fx = nT * r02
        fy = nT * r12
        fz = mg - T * r22
        if aero_on:
            # Sec. V-A, summed over rotors in closed form (see aero.py); u3 drops out of D.
            if air_all:
                dx, dy, dz = vx - wx, vy - wy, vz - wz
            elif wind_air:
                dx, dy, dz = vx - air * wx, vy - air * wy, vz - air * wz
            else:
                dx, dy, dz = vx, vy, vz
            u1 = r00 * dx + r10 * dy + r20 * dz
            u2 = r01 * dx + r11 * dy + r21 * dz
            h1 = T * u1 - w3 * Sy
            h2 = T * u2 + w3 * tau2  # Sx = tau2
            b1 = cb * h2 - cA * h1
            b2 = -(cb * h1 + cB * h2)
            fx += r00 * b1 + r01 * b2
            fy += r10 * b1 + r11 * b2
            fz += r20 * b1 + r21 * b2
            # (not -=: on rows tau3 is the input's array, shared by the RK4 stages)
            tau3 = tau3 - (u1 * qa + u2 * qb + w3 * cAB_a2 * T)
        if wind_on:
            # Sec. V-B: f_w = drag ⊙ v_w ⊙ |v_w| (signed) or drag ⊙ v_w ⊙ v_w
            if signed_mixed:
                qx, qy, qz = (where(signed, absf(wx), wx), where(signed, absf(wy), wy),
                              where(signed, absf(wz), wz))
            elif signed_all:
                qx, qy, qz = absf(wx), absf(wy), absf(wz)
            else:
                qx, qy, qz = wx, wy, wz
            fx += kx * wx * qx
            fy += ky * wy * qy
            fz += kz * wz * qz
            dwx = u[4] - rx * wx
            dwy = u[5] - ry * wy
            dwz = u[6] - rz * wz
        else:
            dwx = dwy = dwz = zero
        if ground_on:
            h = -pz
            near = h < z0  # max(h, h_min) < z0 only if h < z0: most steps stop here
            if near if scalar else any_(near):
                h = mx(h, h_min)
                inside = h < z0
                inv = cg4 / (h * h)
                if printed:
                    d = z0 - h
                    fg = where(bounded, cg4_z0 - inv, -(inv - c_g / (d * d)))
                else:
                    fg = cg4_z0 - inv
                if scaled_on:  # design.md 4: lift in proportion to the rotors' thrust
                    fg = where(scaled, fg * (T * inv_mg), fg)
                fz += where(inside, fg, 0.0)
        if contact_on and (pz > 0.0 if scalar else any_(pz > 0.0)):
            cfx, cfy, cfz, ct1, ct2, ct3 = contact_wrench(pz, vx, vy, vz, r20, r21, w1, w2, w3,
                                                          cc, ns)
            fx += cfx
            fy += cfy
            fz += cfz
            # (not +=: on rows the torques are the input's arrays, shared by the RK4 stages)
            tau1 = tau1 + ct1
            tau2 = tau2 + ct2
            tau3 = tau3 + ct3
        k = [
            vx, vy, vz,
            fx * inv_m, fy * inv_m, fz * inv_m,
            # eq. (4b): dR/dt = R S(Omega)
            r01 * w3 - r02 * w2, r02 * w1 - r00 * w3, r00 * w2 - r01 * w1,
            r11 * w3 - r12 * w2, r12 * w1 - r10 * w3, r10 * w2 - r11 * w1,
            r21 * w3 - r22 * w2, r22 * w1 - r20 * w3, r20 * w2 - r21 * w1,
            # eq. (5b) with diagonal J
            (jd1 * w2 * w3 + tau1) * ij1,
            (jd2 * w3 * w1 + tau2) * ij2,
            (jd3 * w1 * w2 + tau3) * ij3,
            dwx, dwy, dwz,
        ]
        if lag:
            k += (u[0] - inv_tau * T1, u[1] - inv_tau * T2, u[2] - inv_tau * T3,
                  u[3] - inv_tau * T4)
        return k

    return rhs


def rotor_terms(T1: Any, T2: Any, T3: Any, T4: Any, c: RhsConstants
                ) -> tuple[Any, Any, Any, Any, Any, Any, Any]:
    """What the derivative needs of the rotor thrusts (N): ``T``, ``tau`` (N m), ``Sy = sum_i
    T_i y_i`` and the aero yaw terms ``qa = cb Sx - cA Sy``, ``qb = cB Sx + cb Sy``."""
    s12 = T1 + T2
    s34 = T3 + T4
    tau1 = c.a * (s34 - s12)
    tau2 = c.a * ((T1 + T4) - (T2 + T3))  # Sx = sum_i T_i x_i
    Sy = -tau1
    return (s12 + s34, tau1, tau2, c.k_m * ((T1 + T3) - (T2 + T4)), Sy,
            c.cb * tau2 - c.cA * Sy, c.cB * tau2 + c.cb * Sy)


def rk4(rhs: _Rhs, y: Any, u: Comps, h: Any, k1: Any = None, ns: Ops = SCALAR) -> Any:
    """One classic Runge-Kutta 4 step of ``dy/dt = rhs(y, u)`` with ``u`` held (``k1``: the
    first stage, ``rhs(y, u)``, when it is known already). ``y``: a list of floats, or a
    ``(k, B)`` array with ``ns`` :data:`~quadnn_core.ops.ROWS`."""
    hh = 0.5 * h
    if not ns.scalar:
        st = ns.stack
        if k1 is None:
            k1 = st(rhs(y, u))
        k2 = st(rhs(y + hh * k1, u))
        k3 = st(rhs(y + hh * k2, u))
        k4 = st(rhs(y + h * k3, u))
        return y + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
    if k1 is None:
        k1 = rhs(y, u)
    k2 = rhs([a + hh * b for a, b in zip(y, k1, strict=True)], u)
    k3 = rhs([a + hh * b for a, b in zip(y, k2, strict=True)], u)
    k4 = rhs([a + h * b for a, b in zip(y, k3, strict=True)], u)
    h6 = h / 6.0
    return [
        a + h6 * (b + 2.0 * (c + d) + e)
        for a, b, c, d, e in zip(y, k1, k2, k3, k4, strict=True)
    ]


def newton_orthonormalize(R: Comps, ns: Ops = SCALAR) -> tuple[list[Any], Any]:
    """One Newton step of the polar decomposition of ``R`` (row-major 9) and ``max |E|``.

    ``R <- R (3 I - R^T R) / 2 = R (I - E / 2)`` with ``E = R^T R - I`` squares the deviation;
    an RK4 step leaves ``|E| ~ 1e-13``. Beyond :data:`_ORTHO_NEWTON_MAX` the caller takes the
    SVD (:func:`~quadnn_core.so3.orthonormalize`) instead.
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    e00 = r00 * r00 + r10 * r10 + r20 * r20 - 1.0
    e11 = r01 * r01 + r11 * r11 + r21 * r21 - 1.0
    e22 = r02 * r02 + r12 * r12 + r22 * r22 - 1.0
    e01 = r00 * r01 + r10 * r11 + r20 * r21
    e02 = r00 * r02 + r10 * r12 + r20 * r22
    e12 = r01 * r02 + r11 * r12 + r21 * r22
    if ns.scalar:
        err = max(abs(e00), abs(e11), abs(e22), abs(e01), abs(e02), abs(e12))
    else:
        err = ns.max_abs(e00, e11, e22, e01, e02, e12)
    e00 *= 0.5
    e11 *= 0.5
    e22 *= 0.5
    e01 *= 0.5
    e02 *= 0.5
    e12 *= 0.5
    return [
        r00 - (r00 * e00 + r01 * e01 + r02 * e02),
        r01 - (r00 * e01 + r01 * e11 + r02 * e12),
        r02 - (r00 * e02 + r01 * e12 + r02 * e22),
        r10 - (r10 * e00 + r11 * e01 + r12 * e02),
        r11 - (r10 * e01 + r11 * e11 + r12 * e12),
        r12 - (r10 * e02 + r11 * e12 + r12 * e22),
        r20 - (r20 * e00 + r21 * e01 + r22 * e02),
        r21 - (r20 * e01 + r21 * e11 + r22 * e12),
        r22 - (r20 * e02 + r21 * e12 + r22 * e22),
    ], err


def floor_contact(floor: Any, pz: Any, vz: Any, depth: Any, ns: Ops = SCALAR
                  ) -> tuple[Any, Any]:
    """The floor's backstop: a vehicle ``depth`` m (``contact.max_penetration``) below
    ``z = 0`` stops there and loses its downward speed (m, m/s); the contact force of
    :mod:`.contact` keeps it shallower."""
    contact = floor & (pz >= depth)
    if contact if ns.scalar else ns.any(contact):
        pz = ns.where(contact, depth, pz)
        vz = ns.where(contact & (vz > 0.0), 0.0, vz)
    return pz, vz


class WindConstants(NamedTuple):
    """``rate ⊙ mean``, ``rate ⊙ gain``, the same while the fan blows (Sec. V-F), its window."""

    rm: tuple[Any, Any, Any]
    rg: tuple[Any, Any, Any]
    frm: tuple[Any, Any, Any]
    frg: tuple[Any, Any, Any]
    fan_on: Any  # s
    fan_off: Any

    @staticmethod
    def of(w: WindParams) -> WindConstants:
        def t3(x: Any) -> tuple[Any, Any, Any]:
            return (x[0], x[1], x[2])

        return WindConstants(
            t3([r * mu for r, mu in zip(w.rate, w.mean, strict=True)]),
            t3([r * g for r, g in zip(w.rate, w.gain, strict=True)]),
            t3([r * (mu + f) for r, mu, f in zip(w.rate, w.mean, w.fan_mean, strict=True)]),
            t3([r * g for r, g in zip(w.rate, w.fan_gain, strict=True)]), w.fan_on, w.fan_off)


def wind_input(wd: Comps, fan: Any, w: WindConstants, ns: Ops = SCALAR) -> list[Any]:
    """``c_w = rate ⊙ (mean + gain ⊙ w_d)`` (Sec. V-B), with the fan's mean and gain while
    ``fan`` (a bool or a row)."""
    m, g = (w.frm, w.frg) if fan is True else (w.rm, w.rg) if fan is False else (
        ns.where(fan, w.frm, w.rm), ns.where(fan, w.frg, w.rg))
    return [m[0] + g[0] * wd[0], m[1] + g[1] * wd[1], m[2] + g[2] * wd[2]]


def _same_command(a: Command, b: Command) -> bool:
    # by value: a Command's tau is a writable array
    return bool(a.T == b.T) and a.tau.tolist() == b.tau.tolist()


class Airframe:
    """The simulated vehicle; stateless apart from its parameters.

    Parameters
    ----------
    params : airframe parameters (defaults: the paper's vehicle with every effect on).
    """

    def __init__(self, params: AirframeParams | None = None) -> None:
        self.params = params if params is not None else AirframeParams()
        p = self.params
        self.allocation = RotorAllocation(p.rotors)
        self._rc, rf = rhs_constants(p)
        self._rhs = make_rhs(self._rc, rf)
        #: The last :meth:`derivative` evaluation ``(state, cmd, T_c, saturated, y, u, rhs(y,
        #: u))``: the allocation and first RK4 stage of a step from that state with that
        #: command (:meth:`_first_stage`).
        self._stage: tuple[AirframeState, Command, tuple[float, float, float, float], bool,
                           list[float], list[float], list[float]] | None = None
        #: The last :meth:`step`'s ``(next_state, its integrator state)``: a step from that
        #: state starts from these floats instead of unpacking its arrays again.
        self._packed: tuple[AirframeState, list[float]] | None = None
        self._lag = p.rotors.time_constant > 0.0
        self._inv_tau = 1.0 / p.rotors.time_constant if self._lag else 0.0
        self._wind_on = p.wind.enabled
        self._wind_Ts = p.wind.sample_time
        self._wind_std = noise_std(p.wind)
        self._wind_c = WindConstants.of(p.wind)
        self._fan_window = (p.wind.fan_on, p.wind.fan_off)
        self._floor = p.floor
        self._depth = p.contact.max_penetration
        self._moment_map = _frozen(self.allocation.matrix[1:4].copy())

    @property
    def dt(self) -> float:
        """The integrator step ``1 / integrator_rate``, s."""
        return self.params.dt

    def initial_state(
        self,
        p0: FloatArray | Sequence[float],
        v0: FloatArray | Sequence[float] | None = None,
        R0: FloatArray | None = None,
        Omega0: FloatArray | Sequence[float] | None = None,
        t0: float = 0.0,
        rotor_thrust0: FloatArray | Sequence[float] | None = None,
    ) -> AirframeState:
        """State at ``t0`` with the wind at its mean (zero if disabled).

        ``p0``, ``v0`` NED (m, m/s; ``v0`` defaults to zero), ``R0`` body->NED (default
        identity), ``Omega0`` body rad/s (default zero). ``rotor_thrust0`` (4,) N is the initial
        motor state; it defaults to hover thrust ``m g / 4`` per rotor (it only matters with
        motor lag, or for :meth:`disturbance` before the first step). The first wind noise
        sample is drawn at the first step. A ``p0`` on or below the floor (NED z >= 0) starts
        at rest on it (:func:`~quadnn_core.airframe.contact.starts_on_floor`): at the
        contact's resting depth, rotors stopped by default.
        """
        p = self.params
        p0 = np.array(p0, dtype=np.float64).reshape(3)
        on_floor = starts_on_floor(p, float(p0[2]))
        if on_floor:
            p0[2] = resting_depth(p)
        if rotor_thrust0 is None:
            rotor_thrust0 = [0.0 if on_floor else min(p.hover_thrust / 4.0,
                                                      p.rotors.thrust_max)] * 4
        v_w = p.wind.mean if p.wind.enabled else (0.0, 0.0, 0.0)
        return AirframeState(
            t=float(t0),
            p=_frozen(p0),
            v=_frozen(np.zeros(3) if v0 is None else np.array(v0, dtype=np.float64).reshape(3)),
            R=_frozen(np.eye(3) if R0 is None else np.array(R0, dtype=np.float64).reshape(3, 3)),
            Omega=_frozen(
                np.zeros(3) if Omega0 is None else np.array(Omega0, dtype=np.float64).reshape(3)
            ),
            v_w=_frozen(np.array(v_w, dtype=np.float64)),
            w_d=_frozen(np.zeros(3)),
            t_next_wind=float(t0),
            rotor_thrust=_frozen(np.array(rotor_thrust0, dtype=np.float64).reshape(4)),
        )

    # -- internals ---------------------------------------------------------------------------

    def _first_stage(self, state: AirframeState, y: list[float], u: list[float]
                     ) -> list[float] | None:
        """``rhs(y, u)`` if :meth:`accelerations` evaluated exactly it at ``state`` (the
        simulator logs the true accelerations at each tick, then steps from there)."""
        st = self._stage
        if st is not None and st[0] is state and st[4] == y and st[5] == u:
            return st[6]
        return None

    def _pack(self, state: AirframeState) -> list[float]:
        """The integrator state (:func:`make_rhs`: the rotor thrusts only with motor lag)."""
        packed = self._packed
        if packed is not None and packed[0] is state:
            return list(packed[1])
        y: list[float] = (
            state.p.tolist() + state.v.tolist() + state.R.ravel().tolist()
            + state.Omega.tolist() + state.v_w.tolist()
        )
        if self._lag:
            y += state.rotor_thrust.tolist()
        return y

    def _inputs(self, T_c: Sequence[float], w_d: Sequence[float], t: float) -> list[float]:
        it = self._inv_tau
        on, off = self._fan_window
        u = [T_c[0] * it, T_c[1] * it, T_c[2] * it, T_c[3] * it, *wind_input(
            w_d, on - _TIME_TOL <= t < off - _TIME_TOL, self._wind_c)]
        if not self._lag:
            u += rotor_terms(T_c[0], T_c[1], T_c[2], T_c[3], self._rc)
        return u

    def _command(self, cmd: Command) -> tuple[tuple[float, float, float, float], bool]:
        tau = cmd.tau
        al = self.allocation
        T_c, sat = allocate(float(cmd.T), float(tau[0]), float(tau[1]), float(tau[2]), al._c1,
                            al._c3, al.thrust_max)
        eff = self.params.rotors.efficiency
        if eff != (1.0, 1.0, 1.0, 1.0):
            T_c = (T_c[0] * eff[0], T_c[1] * eff[1], T_c[2] * eff[2], T_c[3] * eff[3])
        return T_c, sat

    # -- public API --------------------------------------------------------------------------

    def step(
        self, state: AirframeState, cmd: Command, dt: float, rng: np.random.Generator
    ) -> tuple[AirframeState, StepInfo]:
        """Advance ``state`` by ``dt`` seconds with ``cmd`` held.

        Parameters
        ----------
        state : current state.
        cmd : collective thrust (N) and body torque (3,) N m; allocated to the rotors and
            clipped to ``[0, thrust_max]``.
        dt : step, s (normally :attr:`dt`). A step that crosses a wind-sample boundary is split
            there, so any ``dt`` keeps the noise held for exactly ``sample_time``.
        rng : the run's generator; wind noise samples are drawn from it when due.

        Returns
        -------
        next_state, info
        """
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0, got {dt!r}")
        if self._lag and dt > MAX_LAG_STEP_RATIO * self.params.rotors.time_constant:
            raise ValueError(
                f"dt = {dt} s exceeds {MAX_LAG_STEP_RATIO} x the motor time constant "
                f"{self.params.rotors.time_constant} s (RK4 would be unstable)"
            )
        st = self._stage
        if st is not None and st[0] is state and _same_command(st[1], cmd):
            T_c, saturated, y = st[2], st[3], list(st[4])  # derivative() has them
        else:
            T_c, saturated = self._command(cmd)
            y = self._pack(state)
        rhs = self._rhs
        t = state.t
        t_end = t + dt
        w_d = state.w_d
        t_next = state.t_next_wind
        if self._wind_on:
            Ts = self._wind_Ts
            wd: list[float] = w_d.tolist()
            while True:
                if t >= t_next - _TIME_TOL:
                    wd = (self._wind_std * rng.standard_normal(3)).tolist()
                    t_next += Ts
                    while t_next <= t + _TIME_TOL:
                        t_next += Ts
                u = self._inputs(T_c, wd, t_next - Ts)
                k1 = self._first_stage(state, y, u) if t == state.t else None
                if t_next < t_end - _TIME_TOL:
                    # the noise sample changes inside this step: integrate up to the boundary
                    y = rk4(rhs, y, u, t_next - t, k1)
                    self._post(y)
                    t = t_next
                    continue
                y = rk4(rhs, y, u, t_end - t, k1)
                break
            w_d = _frozen(np.array(wd))
        else:
            u = self._inputs(T_c, (0.0, 0.0, 0.0), t)
            y = rk4(rhs, y, u, dt, self._first_stage(state, y, u))
        self._post(y)
        ya = _frozen(np.array(y if self._lag else [*y, *T_c]))
        nxt = AirframeState(
            t=t_end,
            p=ya[_P:_V],
            v=ya[_V:_R],
            R=ya[_R:_W].reshape(3, 3),
            Omega=ya[_W:_VW],
            v_w=ya[_VW:_TR],
            w_d=w_d,
            t_next_wind=t_next,
            rotor_thrust=ya[_TR:_N],
        )
        self._packed = (nxt, y)
        s12 = T_c[0] + T_c[1]
        s34 = T_c[2] + T_c[3]
        info = StepInfo(
            saturated=saturated,
            T_c=T_c,
            T=s12 + s34,
            moment_map=self._moment_map,
        )
        return nxt, info

    def _post(self, y: list[float]) -> None:
        """Re-orthonormalise R and enforce the floor, in place."""
        R, err = newton_orthonormalize(y[_R:_W])
        if err > _ORTHO_NEWTON_MAX:
            R = orthonormalize(np.array(y[_R:_W]).reshape(3, 3)).ravel().tolist()
        y[_R:_W] = R
        if self._floor and y[_P + 2] >= self._depth:  # the backstop (rarely reached)
            y[_P + 2], y[_V + 2] = floor_contact(True, y[_P + 2], y[_V + 2], self._depth)

    def accelerations(self, state: AirframeState, cmd: Command) -> tuple[FloatArray, FloatArray]:
        """True ``(dv/dt (3,) NED m/s^2, dOmega/dt (3,) body rad/s^2)`` at ``state`` under ``cmd``.

        The rotor thrusts are the clipped allocation of ``cmd`` without motor lag, and the motor
        state ``state.rotor_thrust`` with lag. The floor's contact force is included.
        """
        k = self.derivative(state, cmd)
        return np.array(k[_V:_R]), np.array(k[_W:_VW])

    def derivative(self, state: AirframeState, cmd: Command) -> list[float]:
        """The integrator state's derivative at ``state`` under ``cmd`` (:func:`make_rhs`'s
        layout, floats); it is the first RK4 stage of the next :meth:`step` from there."""
        T_c, sat = self._command(cmd)
        y = self._pack(state)
        u = self._inputs(T_c, state.w_d.tolist(), state.t_next_wind - self._wind_Ts)
        k = self._rhs(y, u)
        self._stage = (state, cmd, T_c, sat, y, u, k)
        return k

    def disturbance(self, state: AirframeState) -> tuple[FloatArray, FloatArray]:
        """Disturbance ``(f_d (3,) NED N, tau_d (3,) body N m)`` at ``state``, eq. (5).

        ``f_d = f_aero + f_w + f_g + f_floor`` and ``tau_d = tau_aero + tau_floor`` with the
        rotor thrusts ``state.rotor_thrust``; each term only if its model is enabled.
        """
        p = self.params
        f = np.zeros(3)
        tau = np.zeros(3)
        v_w = state.v_w if p.wind.enabled else np.zeros(3)
        if p.aero.enabled:
            v_air = v_w if p.wind.in_rotor_airspeed else np.zeros(3)
            fa, ta = aero_wrench(
                p.aero, state.R, state.v, v_air, state.Omega, self.allocation.positions,
                state.rotor_thrust,
            )
            f += fa
            tau += ta
        if p.wind.enabled:
            f += wind_force(p.wind, v_w)
        if p.ground.enabled:
            f[2] += ground_effect_z(p.ground, -float(state.p[2]),
                                    float(state.rotor_thrust.sum()) / p.hover_thrust)
        if p.floor:
            R, v, w = state.R, state.v, state.Omega
            cw = contact_wrench(float(state.p[2]), float(v[0]), float(v[1]), float(v[2]),
                                float(R[2, 0]), float(R[2, 1]), float(w[0]), float(w[1]),
                                float(w[2]), ContactConstants.of(p))
            f += np.array(cw[:3])
            tau += np.array(cw[3:])
        return f, tau
