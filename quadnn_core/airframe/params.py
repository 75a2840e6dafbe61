"""Parameters of the simulated airframe (rigid body, rotors, aerodynamics, ground effect, wind).

Every field is declared with :func:`quadnn_core.config.param` (unit, range, description); build a
set with ``from_mapping(AirframeParams, mapping, source=...)``. Frames as in :mod:`quadnn_core`:
inertial NED, body FRD, height above the floor ``p_z = -z``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from quadnn_core.config import ConfigError, param

_HOVER_MASS = 0.247
_GRAVITY = 9.81

#: Largest ``dt / time_constant`` accepted for the motor lag: RK4 is stable on the negative real
#: axis for ``dt / tau < 2.785``; keep a margin.
MAX_LAG_STEP_RATIO = 2.5


@dataclass(frozen=True)
class RotorParams:
    """Four identical rotors in an X layout (see :mod:`quadnn_core.airframe.rotors`)."""

    arm_length: float = param(
        0.1, unit="m", lo=0.0, lo_open=True, read_only=True,
        doc="Distance from the centre of mass to each rotor hub; rotors at 45 deg off the axes.",
    )
    thrust_max: float = param(
        2.25 * _HOVER_MASS * _GRAVITY / 4.0, unit="N", lo=0.0, lo_open=True,
        doc="Largest thrust of one rotor (thrusts are clipped to [0, thrust_max]); the default "
            "gives a total of 2.25 x the hover weight.",
    )
    yaw_moment_coeff: float = param(
        0.016, unit="m", lo=0.0, lo_open=True,
        doc="k_m: rotor drag torque about the body z axis is +-k_m T_i (sign from the spin).",
    )
    time_constant: float = param(
        0.0, unit="s", lo=0.0,
        doc="First-order motor lag from commanded to actual rotor thrust; 0 turns it off "
            "(the paper's simulation has no lag).",
    )
    efficiency: tuple[float, ...] = param(
        (1.0, 1.0, 1.0, 1.0), lo=0.0, hi=1.0,
        doc="Fraction of its commanded (clipped) thrust each rotor produces (a motor fault).",
    )


@dataclass(frozen=True)
class AeroParams:
    """Blade flapping and induced drag (Sec. V-A, Mahony et al. 2012), per unit rotor thrust.

    Rotor ``i`` with thrust ``T_i`` feels the body-frame force
    ``-T_i ([c_a, -c_b, 0; c_b, c_a, 0; 0, 0, 0] + diag(c_dx, c_dy, 0)) v_ri`` with the rotor
    airspeed ``v_ri = R^T (v_Q - v_w) + Omega x d_i`` (``T_i = c_t varpi_i^2``, so ``c_t``
    cancels).
    """

    enabled: bool = param(True, doc="Apply blade flapping and induced drag.")
    c_a: float = param(0.015, unit="s/m", lo=0.0, doc="Blade flapping coefficient (in-line).")
    c_b: float = param(0.005, unit="s/m", lo=0.0, doc="Blade flapping coefficient (cross).")
    c_dx: float = param(0.01, unit="s/m", lo=0.0, doc="Induced drag coefficient, body x.")
    c_dy: float = param(0.01, unit="s/m", lo=0.0, doc="Induced drag coefficient, body y.")


GROUND_FORMS = ("bounded", "printed", "thrust_scaled")


@dataclass(frozen=True)
class GroundEffectParams:
    """Ground effect on the collective lift (Sec. V-A, corrected in docs/design.md section 4)."""

    enabled: bool = param(True, doc="Apply the ground-effect force.")
    c_g: float = param(2.6e-3, unit="N m^2", lo=0.0, doc="Ground-effect coefficient c_g.")
    z0: float = param(
        0.5, unit="m", lo=0.0, lo_open=True,
        doc="Height above the floor below which the ground effect acts.",
    )
    p_z_min: float = param(
        0.02, unit="m", lo=0.0, lo_open=True,
        doc="Floor of the height used in the formula (keeps the force finite at the floor).",
    )
    form: str = param(
        "bounded", choices=GROUND_FORMS,
        doc="'bounded': f_g = -c_g (1/(4 p_z^2) - 1/(4 z0^2)) e3, zero at z0; 'printed': the "
            "paper's -(c_g/(4 p_z^2) - c_g/(z0 - p_z)^2) e3, which is singular at z0; "
            "'thrust_scaled': the bounded force times T / (m g) (no lift without thrust).",
    )

    def __post_init__(self) -> None:
        if self.p_z_min >= self.z0:
            raise ConfigError(
                "", "ground.p_z_min", f"must be below ground.z0 = {self.z0} m, got {self.p_z_min}"
            )


#: Largest ``dt x`` rate of a contact mode accepted (RK4's real-axis limit is 2.785).
MAX_CONTACT_STEP_RATIO = 2.0


@dataclass(frozen=True)
class ContactParams:
    """The floor at ``z = 0`` (NED): a stiff, damped, frictional contact (:mod:`.contact`).

    Defaults: the Blade 200 QX (0.247 kg) resting 0.5 mm deep, critically damped; each
    vehicle profile scales them (docs/design.md section 4).
    """

    stiffness: float = param(5000.0, unit="N/m", lo=0.0, lo_open=True,
                             doc="Normal force per metre of penetration below z = 0.")
    damping: float = param(70.0, unit="N s/m", lo=0.0,
                           doc="Normal force per m/s of penetration rate (never pulling).")
    friction: float = param(0.5, lo=0.0, doc="Coulomb friction coefficient mu (x/y and yaw).")
    slip_speed: float = param(0.01, unit="m/s", lo=0.0, lo_open=True,
                              doc="Friction is regularised below this sliding speed.")
    foot_radius: float = param(0.1, unit="m", lo=0.0, lo_open=True,
                               doc="Feet from the centre: tilt restoring and yaw friction arm.")
    angular_damping: float = param(0.01, unit="m s", lo=0.0,
                                   doc="Body-rate damping torque per N of normal force per "
                                       "rad/s (roll, pitch).")
    max_penetration: float = param(0.01, unit="m", lo=0.0, lo_open=True,
                                   doc="Backstop: the vehicle is clamped at this depth and "
                                       "its downward speed removed.")


@dataclass(frozen=True)
class WindParams:
    """Brownian wind (Sec. V-B, as corrected in docs/design.md section 4).

    ``dv_w/dt = rate ⊙ (-(v_w - mean) + gain ⊙ w_d)``, ``w_d`` a Gaussian sample of variance
    ``noise_power / sample_time`` held for ``sample_time`` (Simulink band-limited white noise);
    force ``f_w = drag ⊙ v_w ⊙ |v_w|`` in NED.
    """

    enabled: bool = param(True, doc="Simulate the wind (off: v_w = 0, no force, no draws).")
    rate: tuple[float, ...] = param(
        (1.65, 1.5, 1.9), unit="1/s", lo=0.0, lo_open=True,
        doc="Per-axis (NED) inverse time constant of the wind velocity.",
    )
    gain: tuple[float, ...] = param(
        (80.0, 75.0, 24.0), unit="m/s", lo=0.0, doc="Per-axis gain on the noise sample w_d.",
    )
    noise_power: float = param(
        1e-3, unit="1/Hz", lo=0.0, doc="Noise power (PSD height) of the band-limited white noise.",
    )
    sample_time: float = param(
        0.01, unit="s", lo=0.0, lo_open=True, doc="Hold time of each noise sample w_d.",
    )
    drag: tuple[float, ...] = param(
        (0.0035, 0.0035, 0.0246), unit="N s^2/m^2", lo=0.0,
        doc="Per-axis drag coefficient (area x density) of the wind force.",
    )
    signed_square: bool = param(
        True,
        doc="f_w = drag ⊙ v_w ⊙ |v_w| (True) or the paper's literal unsigned drag ⊙ v_w^2.",
    )
    mean: tuple[float, ...] = param(
        (0.0, 0.0, 0.0), unit="m/s",
        doc="Constant mean wind velocity (NED) the Brownian part fluctuates around (e.g. a fan).",
    )
    in_rotor_airspeed: bool = param(
        True, doc="The wind enters the rotor airspeed v_ri of the blade-flapping model.",
    )
    fan_mean: tuple[float, ...] = param(
        (0.0, 0.0, 0.0), unit="m/s",
        doc="Extra mean wind (NED) while the fan blows, t in [fan_on, fan_off) (Sec. V-F).",
    )
    fan_gain: tuple[float, ...] = param(
        (0.0, 0.0, 0.0),
        doc="Noise gain used instead of 'gain' while the fan blows (the fan's gusts).",
    )
    fan_on: float = param(1e9, unit="s", lo=0.0,
                          doc="Fan switch-on time (applied at the next wind-sample boundary).")
    fan_off: float = param(1e9, unit="s", lo=0.0, doc="Fan switch-off time.")


@dataclass(frozen=True)
class FlightBoardParams:
    """The vehicle's own flight board: a body-rate damping loop run from its gyro.

    The paper's vehicle received 45 Hz commands through the stock Blade 200 QX board, which runs
    its own gyro loop at a high rate (docs/design.md 3). With ``enabled`` the simulator adds
    ``tau_board = -rate_damping * clip(Omega, -rate_limit, rate_limit)`` (body FRD, per axis) to
    the held command, re-evaluated at ``rate`` from the true body rate.
    """

    enabled: bool = param(False, doc="Apply the onboard rate-damping torque.")
    rate_damping: tuple[float, ...] = param(
        (0.098, 0.0952, 0.0), unit="N m s", lo=0.0,
        doc="Damping per body axis; the defaults are the law's K_d S(e3) sat(Omega) term, "
            "[j1 K_d[1], j2 K_d[0], 0] / |delta|, for Table I.",
    )
    rate_limit: float = param(10.0, unit="rad/s", lo=0.0, lo_open=True,
                              doc="Saturation of the gyro rate in the damping (Omega_max).")
    rate: float = param(1000.0, unit="Hz", lo=0.0, lo_open=True,
                        doc="Board loop rate (sample and hold of the gyro).")


@dataclass(frozen=True)
class AirframeParams:
    """The simulated vehicle: rigid body (eqs. 4-5) plus rotors and disturbance models."""

    mass: float = param(_HOVER_MASS, unit="kg", lo=0.0, lo_open=True, doc="Vehicle mass m.")
    inertia: tuple[float, ...] = param(
        (7e-4, 7e-4, 1.3e-3), unit="kg m^2", lo=0.0, lo_open=True,
        doc="Principal moments of inertia J = diag(j1, j2, j3) in the body (FRD) axes.",
    )
    gravity: float = param(_GRAVITY, unit="m/s^2", lo=0.0, doc="Gravitational acceleration g.")
    rotors: RotorParams = dataclasses.field(default_factory=RotorParams)
    aero: AeroParams = dataclasses.field(default_factory=AeroParams)
    ground: GroundEffectParams = dataclasses.field(default_factory=GroundEffectParams)
    wind: WindParams = dataclasses.field(default_factory=WindParams)
    board: FlightBoardParams = dataclasses.field(default_factory=FlightBoardParams)
    floor: bool = param(
        True, doc="A floor at z = 0 (NED) with contact (the 'contact' parameters).",
    )
    contact: ContactParams = dataclasses.field(default_factory=ContactParams)
    integrator_rate: float = param(
        1000.0, unit="Hz", lo=0.0, lo_open=True, doc="Rate of the fixed-step RK4 integrator.",
    )

    def __post_init__(self) -> None:
        j1, j2, j3 = self.inertia
        if j1 + j2 < j3 or j2 + j3 < j1 or j3 + j1 < j2:
            raise ConfigError(
                "", "inertia", f"{self.inertia} breaks the triangle inequality of a rigid body"
            )
        weight = self.mass * self.gravity
        if 4.0 * self.rotors.thrust_max <= weight:
            raise ConfigError(
                "", "rotors.thrust_max",
                f"4 x {self.rotors.thrust_max} N cannot lift the weight {weight:.4g} N",
            )
        tau_m = self.rotors.time_constant
        if tau_m > 0.0 and tau_m * self.integrator_rate < 1.0 / MAX_LAG_STEP_RATIO:
            raise ConfigError(
                "", "rotors.time_constant",
                f"{tau_m} s is too short for RK4 at integrator_rate = {self.integrator_rate} Hz "
                f"(need dt <= {MAX_LAG_STEP_RATIO} x time_constant)",
            )
        if self.floor:
            for name, rate in self.contact_rates().items():
                if rate * self.dt > MAX_CONTACT_STEP_RATIO:
                    raise ConfigError(
                        "", f"contact.{name}",
                        f"{getattr(self.contact, name)} makes a contact mode of {rate:.4g} 1/s, "
                        f"too fast for RK4 at integrator_rate = {self.integrator_rate} Hz "
                        f"(need rate x dt <= {MAX_CONTACT_STEP_RATIO})")

    def contact_rates(self) -> dict[str, float]:
        """The fastest rate (1/s) of each contact mode with the weight on the floor, by the
        parameter that sets it: bounce ``sqrt(k/m)``, its damping ``c/m``, sliding ``mu g /
        v_s``, tilt damping ``m g c_w / j``, yaw friction ``mu m g r_f^2 / (v_s j3)``."""
        c = self.contact
        mg = self.hover_thrust
        j_min = min(self.inertia[0], self.inertia[1])
        return {
            "stiffness": math.sqrt(c.stiffness / self.mass),
            "damping": c.damping / self.mass,
            "slip_speed": max(c.friction * self.gravity / c.slip_speed,
                              c.friction * mg * c.foot_radius ** 2
                              / (c.slip_speed * self.inertia[2])),
            "angular_damping": mg * c.angular_damping / j_min,
        }

    @property
    def dt(self) -> float:
        """Integrator step ``1 / integrator_rate``, s."""
        return 1.0 / self.integrator_rate

    @property
    def hover_thrust(self) -> float:
        """Collective thrust ``m g`` that balances gravity, N."""
        return self.mass * self.gravity
