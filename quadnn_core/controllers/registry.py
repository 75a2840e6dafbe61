"""Build any controller by name from a parameter mapping (the ``ros__parameters`` block)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from quadnn_core.config import ConfigError, flatten, from_mapping, param
from quadnn_core.controllers.base import Controller
from quadnn_core.controllers.geometric_nn import GeometricNNController
from quadnn_core.controllers.gnn_config import GNNControllerConfig
from quadnn_core.controllers.nn_adaptive import NNAdaptiveController
from quadnn_core.controllers.nn_config import NNControllerConfig

CONTROLLERS = ("nn", "nn_off", "ia", "gnn")

# Keys of the controller params block that are not gains (read by the node itself).
NODE_KEYS = frozenset({"controller", "control_rate", "mocap_is_ned", "stale_timeout", "topics",
                       "reference", "estimator", "use_sim_time", "failsafe", "limits",
                       "max_stamp_offset", "trigger", "pose_wait"})
# Sections of the params block that belong to other controllers than ``nn``.
GNN_SECTION = "gnn"
IA_SECTION = "ia"


@dataclass(frozen=True)
class IAConfig:
    """Integral action: the paper's "degenerate NN" (Sec. VI; docs/design.md section 6).

    The NN law with ``theta_hat^T W`` replaced by an integral estimate ``d_hat`` (m/s^2):
    ``dd_hat/dt = k_I Proj(beta z_p + z_v - k3 d_hat)``, each axis bounded by ``B`` (the
    constant-neuron network of :class:`~quadnn_core.controllers.rbf.ConstantFeature`).
    """

    k_I: float = param(10.0, unit="1/s", lo=0.0, lo_open=True, doc="integral gain")
    k3: float = param(0.01, unit="1/s", lo=0.0, lo_open=True, doc="leakage")
    B: float = param(5.0, unit="m/s^2", lo=0.0, lo_open=True, doc="per-axis bound on d_hat")
    eps1: float = param(0.5, unit="m/s^2", lo=0.0, lo_open=True, doc="projection layer")
    eps2: float = param(1e-3, lo=0.0, lo_open=True, doc="projection eps_2")


def nn_config(params: Mapping[str, Any], *, source: str = "",
              lenient: bool = False) -> NNControllerConfig:
    """The NN controller's config from a params block (node-level keys ignored)."""
    gains = {k: v for k, v in params.items()
             if k not in NODE_KEYS and k not in (GNN_SECTION, IA_SECTION)}
    return from_mapping(NNControllerConfig, gains, source=source, lenient=lenient)


def gnn_config(params: Mapping[str, Any], *, source: str = "",
               lenient: bool = False) -> GNNControllerConfig:
    """The geometric NN controller's config: the ``gnn`` section over the shared ``model``.

    Errors name the key as written in the params block (``gnn.gains.c1``, ``model.mass``).
    """
    flat = flatten({"model": params.get("model", {})})
    flat.update(flatten(params.get(GNN_SECTION, {})))
    try:
        return from_mapping(GNNControllerConfig, flat, source=source, lenient=lenient)
    except ConfigError as exc:
        key = exc.key if exc.key.startswith("model") else f"{GNN_SECTION}.{exc.key}"
        raise ConfigError(exc.source, key, exc.message) from None


def ia_config(params: Mapping[str, Any], *, source: str = "",
              lenient: bool = False) -> NNControllerConfig:
    """The IA controller: the NN law's config with the ``ia`` section's integral estimator."""
    base = nn_config(params, source=source, lenient=lenient)
    try:
        ia = from_mapping(IAConfig, params.get(IA_SECTION, {}), source=source, lenient=lenient)
    except ConfigError as exc:
        raise ConfigError(exc.source, f"{IA_SECTION}.{exc.key}", exc.message) from None
    return dataclasses.replace(
        base,
        network=dataclasses.replace(base.network, kind="constant"),
        adaptation=dataclasses.replace(
            base.adaptation, K_theta=ia.k_I, k1=ia.k3, theta_B=ia.B, theta_eps1=ia.eps1,
            theta_eps2=ia.eps2,
        ),
    )


def make_controller(kind: str, params: Mapping[str, Any], *, source: str = "",
                    lenient: bool = False) -> Controller:
    """A fresh controller of ``kind`` (one of :data:`CONTROLLERS`).

    ``nn_off`` is the NN controller with adaptation disabled (weights frozen at zero);
    ``ia`` the same law with integral action in place of the network (:func:`ia_config`);
    ``gnn`` the geometric multilayer-NN controller built by :func:`gnn_config`.
    """
    if kind not in CONTROLLERS:
        raise ConfigError(source, "controller", f"unknown controller {kind!r} "
                          f"(expected one of {', '.join(CONTROLLERS)})")
    if kind == "gnn":
        return GeometricNNController(gnn_config(params, source=source, lenient=lenient))
    if kind == "ia":
        ctrl = NNAdaptiveController(ia_config(params, source=source, lenient=lenient))
        ctrl.name = "ia"
        return ctrl
    cfg = nn_config(params, source=source, lenient=lenient)
    if kind == "nn_off":
        cfg = dataclasses.replace(
            cfg, adaptation=dataclasses.replace(cfg.adaptation, enabled=False)
        )
    return NNAdaptiveController(cfg)
