"""Gains and networks of the geometric multilayer-NN controller (docs/design.md section 6).

Bisheban & Lee, "Geometric Adaptive Control With Neural Networks for a Quadrotor in Wind
Fields", IEEE TCST 2021, built on Lee, Leok & McClamroch, "Geometric tracking control of a
quadrotor UAV on SE(3)", CDC 2010. Loaded from the ``gnn`` section of ``params/controller.yaml``
(with the shared ``model`` section) through :func:`quadnn_core.config.from_mapping`.

Units: the feedback gains are absolute, not per unit mass or inertia: ``k_x`` in N/m, ``k_v``
in N s/m, ``k_R`` in N m/rad, ``k_Omega`` in N m s/rad. The starting gains (design.md 6) for the
0.247 kg vehicle are ``k_x = 1.48 = 6.0 m``, ``k_v = 0.99 = 4.0 m`` (per unit mass 6 1/s^2 and
4 1/s) and ``k_R = 0.21``, ``k_Omega = 0.07`` (300 1/s^2 and 100 1/s per unit j1).

Construction checks the sufficient conditions of Lee 2010, Prop. 1 and 2, written for this
controller's Lyapunov functions (see :func:`check_lee_conditions`) and refuses gains that break
one, naming the key.

Damping (``gains.damping``; README, "The 45 Hz problem"). ``"controller"``: ``-k_Omega e_Omega``
on every axis, as printed. ``"onboard"``: the vehicle's flight board applies ``-D Omega`` from
its gyro at 1 kHz (``D = gains.board_damping``, which must equal the sim's
``airframe.board.rate_damping``), so the law omits ``-D_i Omega_i`` on each axis the board damps
(``D_i > 0``: roll and pitch) and uses ``k_Omega = D_i`` there in the remaining term, the
feed-forward ``+D_i (R^T R_d Omega_d)_i``; law plus board torque is then exactly Lee's law with
``k_Omega = diag(D_1, D_2, k_Omega)`` (for ``|Omega| <= board.rate_limit``). Keeping ``k_Omega``
in the feed-forward instead would leave a residual ``(k_Omega - D) R^T R_d Omega_d``, a
rate-tracking bias, so ``D`` it is. ``k_Omega`` then acts on yaw only (the board has no yaw
loop). The moment network's error ``e_Omega + c2 e_R`` is unchanged.

Experimental-path gains (``params/controller.yaml``; the dataclass defaults above stay Lee's /
docs/design.md 6, the ideal path). Measured with ``damping = onboard`` unless stated, seeds
0-1, mean steady-state error in cm on clelia_mass / fan_hover / ground_effect, and the time
(s) a rotor was clipped; each row changes the row above it unless it says "Lee" (``c2 0.5``
until the ``c2`` row, which shows it does not matter):

- Lee's gains, ``damping = controller``: diverges on all three.
- Lee's gains: 2.95 / 4.54 / 1.67, clipped 10 / 8 / 6 s (yaw: ``k_Omega / j3 = 54 1/s``
  limit-cycles at 45 Hz and the weak yaw authority clips the rotors).
- ``k_Omega 0.02``: 2.80 on clelia_mass, clipped 0.02 s. ``k_Omega`` 0.01 / 0.015 / 0.03 give
  the same errors (it is yaw only); 0.03 clips 0.1-0.2 s.
- ``k_R`` 0.35 / 0.5 / 0.7 (``c2 0.5``): 2.62/3.52/1.43, 2.47/3.18/1.40, 2.33/2.95/1.38; 0.7
  clips 0.1-0.6 s (``k_R`` also sets the yaw stiffness). ``k_R 1.0``: 3.0-97 on clelia_mass
  (``k_Omega`` 0.07 / 0.02 / 0.01), clipped 11-39 s; ``k_R 2.0``: 5.9-126, clipped 28-40 s.
- ``k_R 0.5``, force ``gamma_W`` 2 or 5: 51-130 (the force loop limit-cycles), any ``c1``;
  force ``gamma_V 2``: no change.
- ``c1`` 1.0 / 1.5 / 2.0: 2.32/2.85/1.09, 2.04/2.98/0.96, 1.85/3.53/0.94, no clipping.
- ``gamma_W 1.0`` with ``c1`` 1.0 / 1.5 / 2.0: 2.06/4.70/1.17, 19/26/8.7, 61/58/40;
  ``gamma_W 0.75`` with ``c1`` 1.0 / 1.5: 1.74/2.89/1.02, 1.85/3.85/1.17.
- ``c1 1.0, k_R 0.6``: 2.24/2.65/1.07, clipped 0.06 s.
- ``c2`` 0.5 vs 2.0: within 0.03. Moment ``gamma_W 0.05`` (``W_bound`` 0.01 or 0.03): 0.2-0.4
  worse; ``0.002``: within 0.1.

Chosen: ``k_R = 0.5, k_Omega = 0.02, c1 = 1.0, c2 = 2.0``, networks as docs/design.md 6. ``k_R`` is
bounded by yaw (the scalar gain also sets the yaw stiffness, ``k_R / j3``; above ~0.6 the yaw
loop clips rotors at 45 Hz) and ``gamma_W c1`` by the force network's integral-like loop (it
limit-cycles at about twice the chosen product), so the choice keeps a factor ~2 margin there
rather than taking the best clelia_mass number (gamma_W 0.75). Seeds 0-4 (``quadnn compare
--controllers gnn nn``): 2.26 / 3.12 / 1.11 cm, none diverged, clipped <= 0.03 s (nn 1.67 /
2.38 / 1.15 cm). On the ideal path (clelia_wind) these gains with ``damping = controller`` gave
6.8 cm against Lee's 11.7 (seeds 0-2); the scenarios keep Lee's there, as printed.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from quadnn_core.config import ConfigError, param
from quadnn_core.controllers.nn_config import VehicleModel


def _require_positive(obj: object, section: str, names: tuple[str, ...]) -> None:
    for name in names:
        x = getattr(obj, name)
        if not (isinstance(x, int | float) and math.isfinite(x) and x > 0.0):
            raise ConfigError("", f"{section}.{name}", f"expected a finite value > 0, got {x!r}")


@dataclass(frozen=True)
class GNNGains:
    """Lee's SE(3) feedback gains and the error-combination constants of the weight laws."""

    k_x: float = param(1.48, unit="N/m", lo=0.0, lo_open=True, doc="position-error gain k_x")
    k_v: float = param(0.99, unit="N s/m", lo=0.0, lo_open=True, doc="velocity-error gain k_v")
    k_R: float = param(0.21, unit="N m/rad", lo=0.0, lo_open=True, doc="attitude-error gain k_R")
    k_Omega: float = param(0.07, unit="N m s/rad", lo=0.0, lo_open=True,
                           doc="angular-velocity-error gain k_Omega")
    c1: float = param(0.5, unit="1/s", lo=0.0, lo_open=True,
                      doc="c_1 in e_v + c_1 e_x (force weight law and Lyapunov cross term)")
    c2: float = param(2.0, unit="1/s", lo=0.0, lo_open=True,
                      doc="c_2 in e_Omega + c_2 e_R (moment weight law and Lyapunov cross term)")
    damping: str = param(
        "controller", choices=("controller", "onboard"),
        doc="where the body-rate damping runs: in this law (-k_Omega e_Omega, as printed), or "
            "on the vehicle's flight board from its gyro on every axis with board_damping > 0 "
            "(then the law is Lee's with k_Omega = board_damping there; see omega_gains)",
    )
    board_damping: tuple[float, float, float] = param(
        (0.098, 0.0952, 0.0), unit="N m s", lo=0.0, length=3,
        doc="the flight board's per-axis rate damping D (= airframe.board.rate_damping of the "
            "sim); used only when damping = onboard",
    )

    def __post_init__(self) -> None:
        _require_positive(self, "gains", ("k_x", "k_v", "k_R", "k_Omega", "c1", "c2"))
        if self.damping == "onboard" and not any(d > 0.0 for d in self.board_damping):
            raise ConfigError("", "gains.board_damping",
                              f"{self.board_damping!r}: damping = onboard needs a board that "
                              "damps at least one axis (else use damping = controller)")

    def omega_gains(self) -> tuple[float, float, float]:
        """Per-axis ``k_Omega`` of the effective law (the controller's and the board's parts).

        ``damping = "controller"``: ``k_Omega`` on every axis. ``"onboard"``: ``D_i`` on each axis
        the board damps (``D_i > 0``; roll and pitch with the shipped board) and ``k_Omega`` on
        the others (yaw), so that the law plus the board torque ``-D Omega`` is Lee's law with
        these gains.
        """
        if self.damping != "onboard":
            return (self.k_Omega, self.k_Omega, self.k_Omega)
        k0, k1, k2 = (d if d > 0.0 else self.k_Omega for d in self.board_damping)
        return (k0, k1, k2)

    def board_part(self) -> tuple[float, float, float]:
        """The damping ``D_i`` the board supplies and the law omits (0 where the law damps)."""
        if self.damping != "onboard":
            return (0.0, 0.0, 0.0)
        d0, d1, d2 = (float(d) for d in self.board_damping)
        return (d0, d1, d2)


@dataclass(frozen=True)
class ForceNetworkConfig:
    """One-hidden-layer sigmoid network estimating the disturbance force Delta_x (N, NED).

    Input ``x_bar = [e_x, e_v, v, 1]`` (10,); output ``W^T [sigma(V^T x_bar); 1]``.
    """

    hidden: int = param(10, lo=1, read_only=True, doc="hidden-layer size L")
    gamma_W: float = param(0.5, unit="N/m", lo=0.0, lo_open=True,
                           doc="output-weight adaptation gain gamma_W")
    gamma_V: float = param(0.5, lo=0.0, lo_open=True,
                           doc="input-weight adaptation gain gamma_V (SI units of x_bar)")
    W_bound: float = param(1.0, unit="N", lo=0.0, lo_open=True,
                           doc="projection bound on ||W||_F (|Delta_hat| <= W_bound sqrt(L+1))")
    V_bound: float = param(4.0, lo=0.0, lo_open=True, doc="projection bound on ||V||_F")
    V_init_norm: float = param(1.0, lo=0.0, read_only=True,
                               doc="||V(0)||_F; V(0) is a seeded Gaussian draw scaled to it")

    def __post_init__(self) -> None:
        _check_network(self, "force_network")


@dataclass(frozen=True)
class MomentNetworkConfig:
    """One-hidden-layer sigmoid network estimating the disturbance moment Delta_R (N m, FRD).

    Input ``x_bar = [R (row-major, 9), Omega, 1]`` (13,); output ``W^T [sigma(V^T x_bar); 1]``.
    """

    hidden: int = param(10, lo=1, read_only=True, doc="hidden-layer size L")
    gamma_W: float = param(0.01, unit="N m/rad", lo=0.0, lo_open=True,
                           doc="output-weight adaptation gain gamma_W")
    gamma_V: float = param(0.5, lo=0.0, lo_open=True,
                           doc="input-weight adaptation gain gamma_V (SI units of x_bar)")
    W_bound: float = param(0.01, unit="N m", lo=0.0, lo_open=True,
                           doc="projection bound on ||W||_F (|Delta_hat| <= W_bound sqrt(L+1))")
    V_bound: float = param(4.0, lo=0.0, lo_open=True, doc="projection bound on ||V||_F")
    V_init_norm: float = param(1.0, lo=0.0, read_only=True,
                               doc="||V(0)||_F; V(0) is a seeded Gaussian draw scaled to it")

    def __post_init__(self) -> None:
        _check_network(self, "moment_network")


def _check_network(net: ForceNetworkConfig | MomentNetworkConfig, section: str) -> None:
    if isinstance(net.hidden, bool) or not isinstance(net.hidden, int) or net.hidden < 1:
        raise ConfigError("", f"{section}.hidden", f"expected an integer >= 1, got {net.hidden!r}")
    _require_positive(net, section, ("gamma_W", "gamma_V", "W_bound", "V_bound"))
    if not (math.isfinite(net.V_init_norm) and 0.0 <= net.V_init_norm < net.V_bound):
        raise ConfigError(
            "", f"{section}.V_init_norm",
            f"{net.V_init_norm!r} must lie in [0, V_bound = {net.V_bound}) so that V(0) starts "
            "inside its projection set",
        )


@dataclass(frozen=True)
class GNNAdaptationConfig:
    """Weight laws on/off, the projection's smoothing and the seed of the initial V."""

    enabled: bool = param(True, doc="integrate the weight laws (False = plain Lee control)")
    seed: int = param(0, lo=0, read_only=True,
                      doc="seed of numpy.random.default_rng drawing V(0) of both networks")
    proj_margin: float = param(0.1, lo=0.0, lo_open=True,
                               doc="projection boundary layer eps_1 as a fraction of each bound")
    proj_eps2: float = param(1e-3, lo=0.0, lo_open=True,
                             doc="projection smoothing eps_2 (units of weight x update)")

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError("", "adaptation.seed",
                              f"expected an integer >= 0, got {self.seed!r}")
        _require_positive(self, "adaptation", ("proj_margin", "proj_eps2"))


@dataclass(frozen=True)
class GNNControllerConfig:
    """Everything the geometric NN controller needs (``model`` is shared with ``nn``).

    ``model.delta`` is unused: this law controls the centre of mass.
    """

    model: VehicleModel = dataclasses.field(default_factory=VehicleModel)
    gains: GNNGains = dataclasses.field(default_factory=GNNGains)
    force_network: ForceNetworkConfig = dataclasses.field(default_factory=ForceNetworkConfig)
    moment_network: MomentNetworkConfig = dataclasses.field(default_factory=MomentNetworkConfig)
    adaptation: GNNAdaptationConfig = dataclasses.field(default_factory=GNNAdaptationConfig)

    def __post_init__(self) -> None:
        check_lee_conditions(self.gains, self.model)


def c1_limit(g: GNNGains, model: VehicleModel) -> float:
    """Largest admissible ``c_1`` (1/s): ``min(sqrt(k_x/m), 4 k_x k_v / (k_v^2 + 4 m k_x))``.

    With ``V_1 = k_x |e_x|^2/2 + m |e_v|^2/2 + c_1 m e_x . e_v`` (so that the disturbance
    enters ``dV_1/dt`` as ``(e_v + c_1 e_x) . Delta_x``), the first bound makes ``V_1``
    positive definite and the second makes the nominal ``dV_1/dt`` negative definite. This is
    Lee 2010, Prop. 2's condition on ``c_1`` with Lee's ``c_1 = m c_1`` and the attitude
    coupling bound ``alpha`` set to 0 (a necessary condition; Lee's is stricter for ``alpha > 0``).
    """
    m = model.mass
    return min(math.sqrt(g.k_x / m), 4.0 * g.k_x * g.k_v / (g.k_v**2 + 4.0 * m * g.k_x))


def c2_limit(g: GNNGains, model: VehicleModel) -> float:
    """Largest admissible ``c_2`` (1/s): ``min(sqrt(k_R l_m)/l_M, 4 k_R k_m/(k_M^2 + 4 k_R l_M))``.

    With ``V_2 = e_Omega . J e_Omega / 2 + k_R Psi + c_2 e_R . J e_Omega`` (the disturbance
    enters as ``(e_Omega + c_2 e_R) . Delta_R``), ``l_m, l_M`` the extreme eigenvalues of ``J``,
    ``Psi >= |e_R|^2 / 2`` and ``|de_R/dt| <= |e_Omega|`` (Lee 2010, Prop. 1), the first bound
    makes ``V_2`` positive definite and the second makes the nominal ``dV_2/dt`` negative
    definite (it also implies ``c_2 < k_m / l_M``). ``k_m, k_M`` are the smallest and largest
    per-axis damping gains of :meth:`GNNGains.omega_gains` (both ``k_Omega`` with
    ``damping = "controller"``, where this is Lee's condition; with a diagonal gain the cross
    term is bounded by ``k_M`` and the damping from below by ``k_m``).
    """
    lm, lM = min(model.inertia), max(model.inertia)
    kO = g.omega_gains()
    kR, km, kM = g.k_R, min(kO), max(kO)
    return min(math.sqrt(kR * lm) / lM, 4.0 * kR * km / (kM**2 + 4.0 * kR * lM))


def check_lee_conditions(g: GNNGains, model: VehicleModel) -> None:
    """Raise :class:`ConfigError` naming ``gains.c1`` or ``gains.c2`` if it is too large."""
    lim1 = c1_limit(g, model)
    if not g.c1 < lim1:
        raise ConfigError(
            "", "gains.c1",
            f"c1 = {g.c1:.4g} 1/s >= {lim1:.4g} = min(sqrt(k_x/m), 4 k_x k_v/(k_v^2 + 4 m k_x)) "
            "(Lee 2010, Prop. 2: V_1 not positive definite or dV_1/dt not negative)",
        )
    lim2 = c2_limit(g, model)
    if not g.c2 < lim2:
        raise ConfigError(
            "", "gains.c2",
            f"c2 = {g.c2:.4g} 1/s >= {lim2:.4g} = min(sqrt(k_R l_min(J))/l_max(J), "
            "4 k_R k_min/(k_max^2 + 4 k_R l_max(J))), k_min, k_max the per-axis damping gains "
            "(Lee 2010, Prop. 1: V_2 not positive definite or dV_2/dt not negative)",
        )
