"""The controller node's parameters as plain data: names, specs, and the validated settings.

ROS-free (no rclpy import): the node (:mod:`quadnn_ros.nodes.controller`) declares these
parameters and builds its :class:`Settings` with :func:`build_settings` from its parameter
values; ``quadnn replay --check`` builds the same :class:`Settings` from the parameters a bag
recorded (:func:`settings_from_values`). One function, so a recorded flight is recomputed with
exactly the configuration the node flew.

Layout of the parameters (see the node's docstring for their meaning):

- the controller block of ``params/controller.yaml``: :class:`NNControllerConfig` at ``""``,
  :class:`IAConfig` at ``ia.``, the geometric NN's sections at ``gnn.`` (it shares
  ``model.*``);
- :class:`NodeConfig` at ``""``, :class:`EstimatorParams` at ``estimator.``,
  :class:`FailsafeParams` at ``failsafe.``, :class:`OutputLimits` at ``limits.`` (the node's
  ``topics.*`` are an interface, not a setting: ``msg_bridge.interfaces.TopicNames``);
- the reference: ``reference.type`` and, flat under ``reference.``, the union of every
  trajectory's fields (:func:`reference_specs`);
- the flight phases' limits: :class:`~quadnn_core.control.phases.PhaseParams` at ``phases.``
  (used with ``flight: commanded``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import partial
from typing import Any, TypeVar

from quadnn_core.config import ConfigError, ParamSpec, from_mapping, param, specs
from quadnn_core.control.phases import PhaseParams
from quadnn_core.controllers.registry import CONTROLLERS, REGISTRY, param_groups
from quadnn_core.estimation import EstimatorParams
from quadnn_core.failsafe import FailsafeParams
from quadnn_core.guards import OutputLimits
from quadnn_core.trajectories import TRAJECTORIES, Trajectory, make_trajectory

T = TypeVar("T")

#: Parameters every rclpy node has (not the controller's own).
ROS_OWN_PARAMETERS = frozenset({"use_sim_time", "start_type_description_service"})
#: The node's command-channel parameters (quadnn_ros.outputs.OutputParams): recorded with a
#: flight, but they do not change what the law computes, so a replay ignores them.
OUTPUT_PARAMETERS = frozenset({"output", "vehicle_profile"})
OUTPUT_PREFIXES = ("mavlink.", "crazyflie.")

NODE_NAME = "quadnn_controller"
#: The sim's world and body frames (REP-103 ENU / FLU); msg_bridge re-exports them.
WORLD_FRAME = "world"
BODY_FRAME = "base_link"
ESTIMATOR_PREFIX = "estimator."
FAILSAFE_PREFIX = "failsafe."
LIMITS_PREFIX = "limits."
REFERENCE_PREFIX = "reference."
PHASES_PREFIX = "phases."
#: ``flight`` values: the paper's fixed trajectory from the first pose, or flight phases.
FLIGHT_FIXED, FLIGHT_COMMANDED = "fixed", "commanded"


@dataclass(frozen=True)
class NodeConfig:
    """The node's own scheduling parameters (not gains)."""

    controller: str = param("nn", choices=CONTROLLERS, doc="control law")
    control_rate: float = param(45.0, unit="Hz", lo=0.0, lo_open=True, hi=1000.0,
                                doc="command rate (timer on the node clock)")
    mocap_is_ned: bool = param(False, doc="mocap poses are NED/FRD already (else ENU/FLU)")
    stale_timeout: float = param(0.1, unit="s", lo=0.0, lo_open=True,
                                 doc="deprecated alias of failsafe.stale_timeout (used when "
                                     "only this one is changed from the default)")
    max_stamp_offset: float = param(0.5, unit="s", lo=0.0, lo_open=True,
                                    doc="a pose whose stamp is further than this from the node "
                                        "clock is rejected (stamp_offset)")
    trigger: str = param("timer", choices=("timer", "pose"),
                         doc="timer: compute at every timer tick (deterministic, lockstep); "
                             "pose: when a tick is due, compute on the first pose that "
                             "arrives (lowest pose-to-command latency on a real vehicle), or "
                             "on the timer if no pose comes within pose_wait (needs a live "
                             "pose stream: not for the lockstep sim, which waits for the "
                             "command before it publishes the next frame)")
    pose_wait: float = param(0.015, unit="s", lo=0.0, hi=1.0,
                             doc="trigger pose: longest wait for a pose after a tick is due")
    flight: str = param(FLIGHT_FIXED, choices=(FLIGHT_FIXED, FLIGHT_COMMANDED),
                        doc="fixed: fly reference.type from the first pose; commanded: wait on "
                            "the floor for ~/arm, ~/takeoff, goals, trajectories, ~/land "
                            "(fixed at start-up)")
    frame_id: str = param(WORLD_FRAME,
                          doc="header.frame_id the poses must carry (others are rejected as "
                              "frame_id); '' accepts any")


@dataclass(frozen=True)
class ReferenceSelect:
    """Which trajectory ``reference.*`` configures."""

    type: str = param("hover", choices=tuple(TRAJECTORIES), doc="reference trajectory")


@dataclass(frozen=True)
class LoopParams:
    """What the stack needs besides the law and the reference.

    Attributes
    ----------
    estimator, failsafe, limits : the estimator's gates, the failsafe's timeouts and HOLD
        command, the output box.
    control_rate : Hz, the nominal tick rate (the hover low-pass step when a tick's dt is
        unknown).
    max_stamp_offset : s, a pose stamped further than this from ``now`` is rejected.
    frame_id : the frame a pose must be in when its runner passes one; '' accepts any.
    """

    estimator: EstimatorParams
    failsafe: FailsafeParams
    limits: OutputLimits
    control_rate: float
    max_stamp_offset: float = 0.5
    frame_id: str = ""


@dataclass(frozen=True)
class Settings:
    """One validated, complete configuration of the node (built by :func:`build_settings`)."""

    node: NodeConfig
    estimator: EstimatorParams
    failsafe: FailsafeParams
    limits: OutputLimits
    block: Mapping[str, Any]  # the controller params block, nested as in controller.yaml
    trajectory: Trajectory
    phases: PhaseParams = dataclasses.field(default_factory=PhaseParams)
    #: every trajectory type built from ``reference.*``, by name (``~/start/<name>``)
    trajectories: Mapping[str, Trajectory] = dataclasses.field(default_factory=dict)

    def loop_params(self) -> LoopParams:
        """The control stack's settings (:class:`~quadnn_core.control.loop.ControlLoop`)."""
        return LoopParams(self.estimator, self.failsafe, self.limits, self.node.control_rate,
                          self.node.max_stamp_offset, self.node.frame_id)


#: Default of the deprecated top-level ``stale_timeout`` (and of ``failsafe.stale_timeout``).
STALE_DEFAULT = FailsafeParams().stale_timeout


def resolve_failsafe(stale_timeout: float, fs: FailsafeParams) -> FailsafeParams:
    """Apply the deprecated alias ``stale_timeout`` and check the timeouts' order.

    The alias is used when it alone was changed from the default; set with a different
    ``failsafe.stale_timeout`` it is refused. ``disarm_timeout`` must exceed ``stale_timeout``
    (else HOLD would be skipped). Raises :class:`ConfigError` naming the parameter.
    """
    if stale_timeout not in (STALE_DEFAULT, fs.stale_timeout):
        if fs.stale_timeout != STALE_DEFAULT:
            raise ConfigError(NODE_NAME, "stale_timeout",
                              f"deprecated alias of failsafe.stale_timeout: {stale_timeout!r} s "
                              f"conflicts with failsafe.stale_timeout = {fs.stale_timeout!r} s "
                              "(set failsafe.stale_timeout only)")
        fs = dataclasses.replace(fs, stale_timeout=stale_timeout)
    if not fs.disarm_timeout > fs.stale_timeout:
        raise ConfigError(NODE_NAME, f"{FAILSAFE_PREFIX}disarm_timeout",
                          f"value {fs.disarm_timeout!r} must exceed failsafe.stale_timeout = "
                          f"{fs.stale_timeout!r} s")
    return fs


def reference_specs() -> dict[str, tuple[ParamSpec, tuple[str, ...]]]:
    """Union of every trajectory's fields: key -> (spec, trajectory names using it).

    Raises ``RuntimeError`` if two trajectories declare one key differently (a programming
    error: the flat ``reference.*`` layout needs the names to agree).
    """
    out: dict[str, tuple[ParamSpec, tuple[str, ...]]] = {}
    for name, cls in TRAJECTORIES.items():
        for s in specs(cls):
            if s.key in out:
                old, users = out[s.key]
                if (old.kind, old.default, old.unit) != (s.kind, s.default, s.unit):
                    raise RuntimeError(f"reference.{s.key} is declared differently by "
                                       f"{users[0]} and {name}")
                out[s.key] = (old, (*users, name))
            else:
                out[s.key] = (s, (name,))
    return out


def block_classes() -> list[tuple[str, type]]:
    """``(prefix, dataclass)`` of the controller params block (every registered law's gains)."""
    return param_groups()


def block_names() -> list[str]:
    """Names of the controller-block parameters."""
    return [f"{prefix}{s.key}" for prefix, cls in block_classes() for s in specs(cls)]


def structural_names() -> set[str]:
    """Parameters whose change resets the adaptive state (the core marks them read-only)."""
    out = {"controller"}
    for prefix, cls in block_classes():
        out |= {f"{prefix}{s.key}" for s in specs(cls) if s.read_only}
    return out


def estimator_names() -> list[str]:
    return [f"{ESTIMATOR_PREFIX}{s.key}" for s in specs(EstimatorParams)]


def all_specs() -> dict[str, ParamSpec]:
    """Every parameter the node declares: full name -> spec (for defaults and types)."""
    out: dict[str, ParamSpec] = {}
    groups: list[tuple[str, type]] = [
        *block_classes(), ("", NodeConfig),
        (ESTIMATOR_PREFIX, EstimatorParams), (FAILSAFE_PREFIX, FailsafeParams),
        (LIMITS_PREFIX, OutputLimits), (REFERENCE_PREFIX, ReferenceSelect),
        (PHASES_PREFIX, PhaseParams)]
    for prefix, cls in groups:
        for s in specs(cls):
            out[f"{prefix}{s.key}"] = s
    for key, (s, _users) in reference_specs().items():
        out[f"{REFERENCE_PREFIX}{key}"] = s
    return out


def plain(value: Any) -> Any:
    """rclpy array values (``array.array``, tuples) -> list; scalars unchanged."""
    return value if isinstance(value, bool | int | float | str) or value is None \
        else list(value)


def nest(flat: Mapping[str, Any]) -> dict[str, Any]:
    """Dotted keys -> nested mapping (the layout of the ``ros__parameters`` block)."""
    out: dict[str, Any] = {}
    for key, value in flat.items():
        *path, leaf = key.split(".")
        d = out
        for part in path:
            d = d.setdefault(part, {})
        d[leaf] = value
    return out


def _prefixed(prefix: str, build: Callable[[], T]) -> T:
    """Run ``build``; a ConfigError gets the node as source and its key ``prefix``, so that it
    names the ROS parameter."""
    try:
        return build()
    except ConfigError as exc:
        key = exc.key if exc.key.startswith(prefix) else f"{prefix}{exc.key}"
        raise ConfigError(NODE_NAME, key, exc.message) from None


def _read(cls: type[T], prefix: str, value: Callable[[str], Any]) -> T:
    values = {s.key: value(f"{prefix}{s.key}") for s in specs(cls)}
    return from_mapping(cls, values, source=NODE_NAME)


def build_settings(value: Callable[[str], Any]) -> Settings:
    """Validate and build the whole configuration; ``value(name)`` is a parameter's value.

    Every law's config is validated, not only the selected one (a live switch of
    ``controller`` then cannot meet a config that never built). Raises :class:`ConfigError`
    naming the parameter.
    """
    def get(name: str) -> Any:
        return plain(value(name))

    node = _read(NodeConfig, "", get)
    est = _prefixed(ESTIMATOR_PREFIX, lambda: _read(EstimatorParams, ESTIMATOR_PREFIX, get))
    fs = resolve_failsafe(node.stale_timeout, _prefixed(
        FAILSAFE_PREFIX, lambda: _read(FailsafeParams, FAILSAFE_PREFIX, get)))
    limits = _prefixed(LIMITS_PREFIX, lambda: _read(OutputLimits, LIMITS_PREFIX, get))
    block = nest({n: get(n) for n in block_names()})
    for law in REGISTRY.values():
        law.config(block, source=NODE_NAME)
    kind = _prefixed(REFERENCE_PREFIX,
                     lambda: _read(ReferenceSelect, REFERENCE_PREFIX, get)).type
    # every type built and validated: a live change may select it, ~/start/<name> flies it
    named = {name: _prefixed(REFERENCE_PREFIX, partial(
        make_trajectory, name, {s.key: get(f"{REFERENCE_PREFIX}{s.key}") for s in specs(cls)}))
        for name, cls in TRAJECTORIES.items()}
    phases = _prefixed(PHASES_PREFIX, lambda: _read(PhaseParams, PHASES_PREFIX, get))
    return Settings(node, est, fs, limits, block, named[kind], phases, named)


def settings_from_values(values: Mapping[str, Any], *, source: str = NODE_NAME) -> Settings:
    """:func:`build_settings` from a flat name -> value mapping (missing names: defaults).

    Names the node does not declare are refused (a recorded parameter set from another
    version of the node would otherwise be recomputed with silently different gains).
    """
    table = all_specs()
    unknown = sorted(n for n in values if n not in table and n not in ROS_OWN_PARAMETERS
                     and n not in OUTPUT_PARAMETERS
                     and not n.startswith(("qos_overrides.", *OUTPUT_PREFIXES)))
    if unknown:
        raise ConfigError(source, unknown[0], f"unknown parameter (not declared by {NODE_NAME})")

    def value(name: str) -> Any:
        return values[name] if name in values else table[name].default

    return build_settings(value)


__all__ = [
    "FLIGHT_COMMANDED",
    "FLIGHT_FIXED",
    "NODE_NAME",
    "PHASES_PREFIX",
    "LoopParams",
    "NodeConfig",
    "ReferenceSelect",
    "Settings",
    "all_specs",
    "build_settings",
    "resolve_failsafe",
    "settings_from_values",
]
