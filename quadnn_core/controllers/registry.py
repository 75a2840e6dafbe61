"""The one registry of control laws: each kind's config, construction and parameter keys.

Everything that depends on which law flies asks here (or the law itself, through the contract
of :mod:`quadnn_core.controllers.base`); adding a law touches this module and its own.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from quadnn_core.config import ConfigError, flatten, from_mapping, param
from quadnn_core.controllers.base import Controller
from quadnn_core.controllers.geometric_nn import GeometricNNController
from quadnn_core.controllers.gnn_config import GNNControllerConfig
from quadnn_core.controllers.nn_adaptive import NNAdaptiveController
from quadnn_core.controllers.nn_config import NNControllerConfig

# Keys of the controller params block that are not gains (read by the node itself).
NODE_KEYS = frozenset({"controller", "control_rate", "mocap_is_ned", "stale_timeout", "topics",
                       "reference", "estimator", "use_sim_time", "failsafe", "limits",
                       "max_stamp_offset", "trigger", "pose_wait", "frame_id", "flight",
                       "phases"})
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
            theta_eps2=ia.eps2, max_disturbance=0.0,
        ),
    )


def _nn_off_config(params: Mapping[str, Any], *, source: str = "",
                   lenient: bool = False) -> NNControllerConfig:
    """NN off: the NN law's config with adaptation disabled (weights frozen at zero)."""
    cfg = nn_config(params, source=source, lenient=lenient)
    return dataclasses.replace(cfg, adaptation=dataclasses.replace(cfg.adaptation,
                                                                   enabled=False))


ConfigBuilder = Callable[..., Any]


@dataclass(frozen=True)
class ControllerKind:
    """One law of the registry.

    Attributes
    ----------
    name : what ``controller:`` says and logs record.
    doc : one line for help texts.
    config : ``(params block, source=, lenient=) -> config`` (validated, frozen dataclass).
    build : ``config -> Controller`` (a fresh law at its initial state).
    groups : ``(prefix, dataclass)`` of the parameters it declares (``""`` top level, ``"ia."``,
        ``"gnn.gains."``, ...); the geometric law's ``model`` is the NN law's top-level one.
    section : the params-block section holding this law's own gains (None: the top level).
    reads_top_level : whether the NN law's top-level gain sections configure it (the geometric
        law reads only its section and the shared ``model``).
    """

    name: str
    doc: str
    config: ConfigBuilder
    build: Callable[[Any], Controller]
    groups: tuple[tuple[str, type], ...]
    section: str | None = None
    reads_top_level: bool = True

    def reads(self, section: str) -> bool:
        """Whether the top-level params-block ``section`` configures this law."""
        if section in NODE_KEYS:
            return False
        if section in OWN_SECTIONS:
            return section == self.section
        return self.reads_top_level or section == "model"


def _named(name: str, build: Callable[[Any], Controller]) -> Callable[[Any], Controller]:
    def make(cfg: Any) -> Controller:
        ctrl = build(cfg)
        ctrl.name = name
        return ctrl
    return make


_NN_GROUPS: tuple[tuple[str, type], ...] = (("", NNControllerConfig),)
#: The geometric law's sections except the ``model`` it shares with the NN law.
_GNN_GROUPS: tuple[tuple[str, type], ...] = tuple(
    (f"{GNN_SECTION}.{f.name}.", f.default_factory)  # type: ignore[misc]
    for f in dataclasses.fields(GNNControllerConfig) if f.name != "model")

REGISTRY: dict[str, ControllerKind] = {k.name: k for k in (
    ControllerKind("nn", "the paper's NN adaptive law", nn_config,
                   _named("nn", NNAdaptiveController), _NN_GROUPS),
    ControllerKind("nn_off", "the same law with the weights frozen at zero", _nn_off_config,
                   _named("nn_off", NNAdaptiveController), _NN_GROUPS),
    ControllerKind("ia", "integral action: the law with one constant neuron", ia_config,
                   _named("ia", NNAdaptiveController),
                   (*_NN_GROUPS, (f"{IA_SECTION}.", IAConfig)), section=IA_SECTION),
    ControllerKind("gnn", "geometric SE(3) law with multilayer NNs (Bisheban & Lee)",
                   gnn_config, _named("gnn", GeometricNNController),
                   _GNN_GROUPS, section=GNN_SECTION,
                   reads_top_level=False),
)}
#: The registered laws' names.
CONTROLLERS = tuple(REGISTRY)
#: Params-block sections that belong to one law each.
OWN_SECTIONS = frozenset(k.section for k in REGISTRY.values() if k.section is not None)


def kind(name: str, *, source: str = "") -> ControllerKind:
    """The registry entry of ``name``; ConfigError naming the known ones."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise ConfigError(source, "controller", f"unknown controller {name!r} "
                          f"(expected one of {', '.join(CONTROLLERS)})") from None


def controller_config(name: str, params: Mapping[str, Any], *, source: str = "",
                      lenient: bool = False) -> Any:
    """The validated config of law ``name`` from a params block."""
    return kind(name, source=source).config(params, source=source, lenient=lenient)


def build_controller(name: str, config: Any) -> Controller:
    """A fresh law ``name`` from its config (:func:`controller_config`)."""
    return kind(name).build(config)


def make_controller(name: str, params: Mapping[str, Any], *, source: str = "",
                    lenient: bool = False) -> Controller:
    """A fresh law ``name`` (one of :data:`CONTROLLERS`) from a params block."""
    return build_controller(name, controller_config(name, params, source=source,
                                                    lenient=lenient))


def param_groups() -> list[tuple[str, type]]:
    """``(prefix, dataclass)`` of the whole controller params block: every law's parameters,
    each group once (what the node declares)."""
    out: list[tuple[str, type]] = []
    for k in REGISTRY.values():
        for prefix, cls in k.groups:
            if (prefix, cls) not in out:
                out.append((prefix, cls))
    return out


def controller_keys(name: str, keys: set[str]) -> set[str]:
    """The dotted params-block ``keys`` that configure law ``name`` (the rest it ignores)."""
    k = kind(name)
    return {key for key in keys if k.reads(key.split(".", 1)[0])}


__all__ = ["CONTROLLERS", "REGISTRY", "ControllerKind", "build_controller",
           "controller_config", "controller_keys", "kind", "make_controller", "param_groups"]
