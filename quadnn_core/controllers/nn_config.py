"""Gains and model of the NN adaptive controller (paper Table I, docs/design.md section 2).

Loaded from ``params/controller.yaml`` (ROS ``--params-file`` format) through
:func:`quadnn_core.config.from_mapping`; every field states its unit. Construction validates the
stability conditions of the paper's Theorem 1 and refuses gains that break one, naming it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from quadnn_core.config import ConfigError, param
from quadnn_core.controllers.rbf import CollinearRBF


@dataclass(frozen=True)
class VehicleModel:
    """The controller's (nominal) model of the vehicle: what it believes, not the true airframe."""

    mass: float = param(0.247, unit="kg", doc="nominal mass m", lo=0.0, lo_open=True)
    inertia: tuple[float, float, float] = param(
        (7e-4, 7e-4, 13e-4), unit="kg m^2", doc="nominal diag(J) = [j1, j2, j3]", lo=0.0,
        lo_open=True,
    )
    gravity: float = param(9.81, unit="m/s^2", doc="gravitational acceleration g", lo=0.0,
                           lo_open=True)
    delta: float = param(
        -0.005, unit="m", read_only=True,
        doc="virtual-point offset along body z (FRD, down); negative = above the CoM",
    )

    def __post_init__(self) -> None:
        if self.delta == 0.0:
            raise ConfigError("", "model.delta", "delta = 0 makes A A^T singular (eq. (12))")
        if self.delta > 0.0:
            raise ConfigError(
                "", "model.delta",
                f"delta = {self.delta} > 0 puts the virtual point below the CoM: the internal "
                "pendulum is inverted and diverges (docs/design.md section 2); use delta < 0",
            )


@dataclass(frozen=True)
class NNGains:
    """Feedback gains of the law (12)-(14)."""

    K_p: tuple[float, float, float] = param((3.8, 3.8, 3.8), unit="1/s^2", lo=0.0, lo_open=True,
                                            doc="diag(K_p), position-error gain")
    k_lambda: float = param(0.11, unit="1/s", lo=0.0, lo_open=True, doc="k_Lambda in z_v (7)")
    K_v: tuple[float, float, float] = param((2.5, 2.5, 2.5), unit="1/s", lo=0.0, lo_open=True,
                                            doc="diag(K_v), velocity-error gain")
    beta: float = param(0.5, unit="1/s", lo=0.0, lo_open=True, doc="beta in beta z_p + z_v")
    K_d: tuple[float, float, float] = param((0.68, 0.7, 1.2), unit="m/s", lo=0.0, lo_open=True,
                                            doc="diag(K_d), body-rate damping gain in (12)")
    damping: str = param(
        "controller", choices=("controller", "onboard"),
        doc="where K_d S(e3) sat(Omega) of (12) runs: in this law, or on the vehicle's flight "
            "board from its gyro (then omitted here; docs/design.md section 3)",
    )
    Omega_max: float = param(10.0, unit="rad/s", lo=0.0, lo_open=True,
                             doc="saturation of Omega in the damping term sat(Omega)")
    eps_tanh: float = param(0.05, unit="m/s", lo=0.0, lo_open=True,
                            doc="epsilon of T(x) = diag(tanh(x / epsilon))")
    k_gamma: float = param(1.2, unit="1/s", lo=0.0,
                           doc="k_gamma: yaw-rate damping, gammadot = Omega_3 (eq. (9))")
    yaw_hold: bool = param(False, doc="add k_yaw (yaw - yaw_d) to gammadot")
    k_yaw: float = param(1.0, unit="1/s", lo=0.0, doc="yaw-hold gain (used when yaw_hold)")

    def __post_init__(self) -> None:
        check_stability(self)

    def board_damping(self, model: VehicleModel) -> tuple[float, float, float]:
        """Per-axis body-rate damping (N m s) equal to this law's ``K_d S(e3) sat(Omega)`` term.

        From the closed form ``tau1 = j1 w2 / delta, tau2 = -j2 w1 / delta`` the term is
        ``tau = -[j1 K_d[1], j2 K_d[0], 0] / |delta| * sat(Omega)``: set a flight board to this
        when ``damping = "onboard"``.
        """
        j1, j2, _ = model.inertia
        d = abs(model.delta)
        return (j1 * self.K_d[1] / d, j2 * self.K_d[0] / d, 0.0)


@dataclass(frozen=True)
class NetworkConfig:
    """Gaussian RBF network: n neurons, width sigma, collinear centres c * Delta_i.

    ``kind = "constant"`` replaces the network by one neuron of constant activation 1, the
    paper's "degenerate NN" (Sec. VI): the law becomes integral action (the IA controller).
    """

    kind: str = param("rbf", choices=("rbf", "constant"), read_only=True,
                      doc="rbf: the paper's network; constant: one unit neuron (IA)")
    n: int = param(1024, lo=2, read_only=True, doc="number of neurons (even)")
    sigma: float = param(7.07, lo=0.0, lo_open=True, read_only=True, doc="Gaussian width")
    h_p: float = param(2.5, unit="m", lo=0.0, lo_open=True, read_only=True,
                       doc="centre scale for R^T z_p (and 2.5 h_p for p_z)")
    h_v: float = param(1.5, unit="m/s", lo=0.0, lo_open=True, read_only=True,
                       doc="centre scale for R^T z_v (and 2.5 h_v for v_Q)")
    h_pz_factor: float = param(2.5, lo=0.0, lo_open=True, read_only=True,
                               doc="centre scale of p_z is h_pz_factor * h_p")
    h_vq_factor: float = param(2.5, lo=0.0, lo_open=True, read_only=True,
                               doc="centre scale of v_Q is h_vq_factor * h_v")
    h_omega: float = param(10.0, unit="rad/s", lo=0.0, lo_open=True, read_only=True,
                           doc="centre scale for Omega (the text's '101' is 10 * 1)")

    def __post_init__(self) -> None:
        if self.n % 2:
            raise ConfigError("", "network.n", f"n = {self.n}: expected an even number")

    @property
    def n_features(self) -> int:
        """Number of activations: ``n`` for the RBF network, 1 for the constant neuron."""
        return self.n if self.kind == "rbf" else 1

    def activation_norm(self) -> float:
        """``||W(0)||``, the activations' norm at ``nu = 0`` (1 for the constant neuron).

        It scales the network's output: ``|theta_i^T W| <= ||theta_i|| ||W||``. Off the centre
        line ``||W(nu)||`` falls by ``exp(-d^2 / sigma^2)`` for a distance ``d`` from it
        (README, "The disturbance bound").
        """
        if self.kind != "rbf":
            return 1.0
        W = CollinearRBF(self.centre_direction(), self.n, self.sigma)(np.zeros(13))
        return float(np.sqrt(W @ W))

    def centre_direction(self) -> np.ndarray:
        """The centre line ``c`` (13,) for ``nu = [R^T z_p, R^T z_v, p_z, v_Q, Omega]``."""
        return np.array(
            [self.h_p] * 3 + [self.h_v] * 3 + [self.h_pz_factor * self.h_p]
            + [self.h_vq_factor * self.h_v] * 3 + [self.h_omega] * 3
        )


@dataclass(frozen=True)
class AdaptationConfig:
    """Adaptive laws (15)-(18) and the projection bounds (docs/design.md section 2)."""

    enabled: bool = param(True, doc="integrate the adaptive laws (False = 'NN off')")
    K_theta: float = param(0.15, lo=0.0, lo_open=True, doc="K_theta (scalar times identity)")
    K_psi: float = param(0.01, lo=0.0, lo_open=True, doc="K_psi (scalar times identity)")
    k1: float = param(0.01, lo=0.0, lo_open=True, doc="leakage k_1 in (16)")
    k2: float = param(0.01, lo=0.0, lo_open=True, doc="leakage k_2 in (18)")
    theta_B: float = param(0.25, unit="m/s^2", lo=0.0, lo_open=True,
                           doc="projection bound B per column of theta_hat")
    theta_eps1: float = param(0.05, unit="m/s^2", lo=0.0, lo_open=True,
                              doc="projection boundary layer eps_1 for theta_hat")
    theta_eps2: float = param(1e-3, lo=0.0, lo_open=True, doc="projection eps_2 for theta_hat")
    psi_B: float = param(2.0, unit="m/s^2", lo=0.0, lo_open=True,
                         doc="projection bound B for psi_hat")
    psi_eps1: float = param(0.2, unit="m/s^2", lo=0.0, lo_open=True,
                            doc="projection boundary layer eps_1 for psi_hat")
    psi_eps2: float = param(1e-3, lo=0.0, lo_open=True, doc="projection eps_2 for psi_hat")
    max_disturbance: float = param(
        0.0, unit="m/s^2", lo=0.0,
        doc="largest disturbance per axis the network must output; sets theta_B = "
            "max_disturbance / ||W(0)||. 0: theta_B as given (the paper's)",
    )

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_disturbance) and self.max_disturbance >= 0.0):
            raise ConfigError("", "adaptation.max_disturbance",
                              f"value {self.max_disturbance!r}: expected a finite number >= 0 "
                              "m/s^2 (0 = use theta_B as given)")


@dataclass(frozen=True)
class NNControllerConfig:
    """Everything the NN adaptive controller needs; one ``params/controller.yaml`` block."""

    model: VehicleModel = dataclasses.field(default_factory=VehicleModel)
    gains: NNGains = dataclasses.field(default_factory=NNGains)
    network: NetworkConfig = dataclasses.field(default_factory=NetworkConfig)
    adaptation: AdaptationConfig = dataclasses.field(default_factory=AdaptationConfig)

    def theta_bound(self) -> float:
        """The projection bound ``B`` (per column of ``theta_hat``) the law flies.

        ``adaptation.max_disturbance / network.activation_norm()`` when a disturbance bound is
        set: the network then outputs ``max_disturbance`` per axis at ``nu = 0`` before the
        projection acts (the hard cap is ``(B + eps_1) ||W||``). Otherwise ``theta_B``.
        """
        d_max = self.adaptation.max_disturbance
        if d_max > 0.0:
            return d_max / self.network.activation_norm()
        return self.adaptation.theta_B


def lyapunov_w1_matrix(g: NNGains) -> np.ndarray:
    """The 6x6 matrix whose smallest eigenvalue is ``w1`` (proof of Theorem 1).

    ``[[(k_L + beta) K_p, beta/2 (k_L I + K_v)], [beta/2 (k_L I + K_v), K_v - beta I]]``
    """
    Kp, Kv, I3 = np.diag(g.K_p), np.diag(g.K_v), np.eye(3)
    off = 0.5 * g.beta * (g.k_lambda * I3 + Kv)
    return np.block([[(g.k_lambda + g.beta) * Kp, off], [off, Kv - g.beta * I3]])


def check_stability(g: NNGains) -> None:
    """Raise :class:`ConfigError` naming the first violated condition of Theorem 1."""
    kp_min = min(g.K_p)
    if not g.beta**2 < kp_min:
        raise ConfigError(
            "", "gains.beta",
            f"stability condition beta^2 < lambda_min(K_p) violated: beta^2 = {g.beta**2:.4g} "
            f">= {kp_min:.4g} (V_1 not positive definite)",
        )
    if not min(g.K_v) > g.beta:
        raise ConfigError(
            "", "gains.K_v",
            f"stability condition K_v - beta I > 0 violated: min(K_v) = {min(g.K_v):.4g} <= "
            f"beta = {g.beta:.4g} (W_1 not positive)",
        )
    w1 = float(np.linalg.eigvalsh(lyapunov_w1_matrix(g)).min())
    if not w1 > 0.5:
        raise ConfigError(
            "", "gains",
            f"stability condition w1 > 1/2 violated: w1 = lambda_min([(k_L+beta)K_p, "
            f"beta/2(k_L I+K_v); beta/2(k_L I+K_v), K_v-beta I]) = {w1:.4g} (Theorem 1)",
        )
