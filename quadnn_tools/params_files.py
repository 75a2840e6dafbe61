"""Parameter files and scenarios: YAML on disk -> the core's typed configs.

Parameter files use the ROS 2 ``--params-file`` layout (``node: {ros__parameters: {...}}``),
so the same file configures ``quadnn sim`` and the ROS nodes. Scenario files
(``params/scenarios/NAME.yaml``) overlay the base files. Every error names the file and key.
"""

from __future__ import annotations

import copy
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from msg_bridge.interfaces import (
    CONTROLLER_NODE,
    SIM_NODE,
    VEHICLE_BLOCK,
    fully_qualified,
    key_matches,
    params_key,
)
from quadnn_core.airframe import AirframeParams
from quadnn_core.config import ConfigError, from_mapping, specs
from quadnn_core.sim import SimConfig
from quadnn_core.trajectories import TRAJECTORIES
from quadnn_core.vehicles import VehicleParams


def params_dir() -> Path:
    """Where the shipped parameter files live.

    ``$QUADNN_PARAMS`` if set; else the source tree's ``params/`` (editable install); else the
    installed ``share/quadnn_ros/params`` of the current prefix.
    """
    env = os.environ.get("QUADNN_PARAMS")
    if env:
        return Path(env)
    src = Path(__file__).resolve().parents[1] / "params"
    if src.is_dir():
        return src
    import sys

    return Path(sys.prefix) / "share" / "quadnn_ros" / "params"


def read_yaml(path: Path) -> Any:
    """Parse a YAML file, turning every failure into a one-line :class:`ConfigError`."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(str(path), "<file>", f"cannot read: {exc.strerror}") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(str(path), "<file>", f"invalid YAML{where}") from None


def load_params_file(path: Path, node: str) -> dict[str, Any]:
    """The ``ros__parameters`` of ``node`` (in the root namespace) in a ROS params file: every
    block whose key applies to it (``node``, ``/node``, ``/**``, ``/**/node``, ...; see
    :func:`msg_bridge.interfaces.key_matches`), merged in file order as rcl does."""
    doc = read_yaml(path)
    if not isinstance(doc, Mapping):
        raise ConfigError(str(path), "<file>", "expected a mapping of node names")
    out: dict[str, Any] | None = None
    for key, block in doc.items():
        if not key_matches(str(key), fully_qualified(node)):
            continue
        if not isinstance(block, Mapping) or not isinstance(block.get("ros__parameters"),
                                                              Mapping):
            raise ConfigError(str(path), str(key), "expected a 'ros__parameters' mapping")
        out = deep_merge(out or {}, block["ros__parameters"])
    if out is None:
        raise ConfigError(str(path), node, f"no parameters for node '{node}' (keys: "
                                           f"{', '.join(map(str, doc)) or 'none'}; expected "
                                           f"'{params_key(node)}' or '/**')")
    return out


def deep_merge(base: Mapping[str, Any], overlay: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``overlay`` merged in recursively (overlay wins; dotted keys allowed)."""
    out = copy.deepcopy(dict(base))
    for k, v in overlay.items():
        if "." in k:
            head, rest = k.split(".", 1)
            v = {rest: v}
            k = head
        if isinstance(v, Mapping):  # a new section too: its own dotted keys nest
            out[k] = deep_merge(out[k] if isinstance(out.get(k), Mapping) else {}, v)
        else:
            out[k] = copy.deepcopy(v)
    return out


@dataclass(frozen=True)
class Scenario:
    """A named experiment: trajectory, airframe/sim overrides and controller overrides."""

    name: str
    path: Path
    description: str
    trajectory: dict[str, Any]
    airframe: dict[str, Any] = field(default_factory=dict)
    sim: dict[str, Any] = field(default_factory=dict)
    controller: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)


SCENARIO_KEYS = {"description", "trajectory", "airframe", "sim", "controller", "metrics"}


def scenario_names(base: Path | None = None) -> list[str]:
    """Names of the shipped scenarios."""
    d = (base or params_dir()) / "scenarios"
    return sorted(p.stem for p in d.glob("*.yaml"))


def load_scenario(name_or_path: str, base: Path | None = None) -> Scenario:
    """Load ``params/scenarios/NAME.yaml`` (or a path to such a file)."""
    p = Path(name_or_path)
    if p.suffix not in (".yaml", ".yml"):
        p = (base or params_dir()) / "scenarios" / f"{name_or_path}.yaml"
        if not p.exists():
            raise ConfigError(
                str(p), "scenario",
                f"unknown scenario '{name_or_path}' (known: {', '.join(scenario_names(base))})",
            )
    doc = read_yaml(p)
    if not isinstance(doc, Mapping):
        raise ConfigError(str(p), "<file>", "expected a mapping")
    traj = doc.get("trajectory")
    if not isinstance(traj, Mapping) or "type" not in traj:
        raise ConfigError(str(p), "trajectory", "expected a mapping with a 'type'")
    for key in ("airframe", "sim", "controller", "metrics"):
        if not isinstance(doc.get(key, {}) or {}, Mapping):
            raise ConfigError(str(p), key, "expected a mapping")
    extra = {k: v for k, v in doc.items() if k not in SCENARIO_KEYS}
    return Scenario(
        name=p.stem, path=p, description=str(doc.get("description", "")),
        trajectory=dict(traj), airframe=dict(doc.get("airframe") or {}),
        sim=dict(doc.get("sim") or {}), controller=dict(doc.get("controller") or {}),
        metrics=dict(doc.get("metrics") or {}), extra=extra,
    )


@dataclass(frozen=True)
class RunConfig:
    """Everything one simulated run needs, resolved from files."""

    scenario: Scenario
    airframe: AirframeParams
    sim: SimConfig
    controller_params: dict[str, Any]
    controller_source: str


def load_overlay(path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """The controller and sim blocks of an overlay params file (either may be absent, not both).

    An overlay sets only some keys (``quadnn tune``'s result, ``params/profiles/*.yaml``); it is
    merged over the scenario as a second ROS ``--params-file`` is merged over the first.
    """
    blocks: list[dict[str, Any]] = []
    for node in (CONTROLLER_NODE, SIM_NODE):
        try:
            blocks.append(load_params_file(path, node))
        except ConfigError as exc:
            if exc.key != node:  # unreadable, invalid YAML, a bad block: not "no block"
                raise
            blocks.append({})
    if not blocks[0] and not blocks[1]:
        raise ConfigError(str(path), "<file>", "an overlay needs a "
                          f"'{params_key(CONTROLLER_NODE)}' or '{params_key(SIM_NODE)}' block "
                          "with parameters")
    return blocks[0], blocks[1]


def resolve_run(scenario: Scenario, *, base: Path | None = None,
                controller_file: Path | None = None, sim_file: Path | None = None,
                sim_overrides: Mapping[str, Any] | None = None,
                overlays: tuple[Path, ...] = ()) -> RunConfig:
    """Merge the base params files with the scenario's overrides, then the ``overlays``
    (:func:`load_overlay`, in order), and validate them."""
    base = base or params_dir()
    cfile = controller_file or base / "controller.yaml"
    sfile = sim_file or base / "sim.yaml"
    ctrl = deep_merge(load_params_file(cfile, CONTROLLER_NODE), scenario.controller)
    simp = load_params_file(sfile, SIM_NODE)
    srcs = ""
    for path in overlays:
        over_ctrl, over_sim = load_overlay(path)
        ctrl, simp = deep_merge(ctrl, over_ctrl), deep_merge(simp, over_sim)
        srcs += f" + {path}"
    unknown = sorted(set(simp) - {"airframe", "sim"})
    if unknown:
        raise ConfigError(str(sfile), unknown[0], "unknown parameter (known: airframe, sim)")
    air_map = deep_merge(simp.get("airframe", {}), scenario.airframe)
    sim_map = deep_merge(simp.get("sim", {}), scenario.sim)
    for path in overlays:  # over the scenario too
        _, over_sim = load_overlay(path)
        air_map = deep_merge(air_map, over_sim.get("airframe", {}))
        sim_map = deep_merge(sim_map, over_sim.get("sim", {}))
    if sim_overrides:
        sim_map = deep_merge(sim_map, sim_overrides)
    src = f"{sfile} + {scenario.path}{srcs}"
    airframe = from_mapping(AirframeParams, air_map, source=src)
    sim = from_mapping(SimConfig, sim_map, source=src)
    return RunConfig(scenario, airframe, sim, ctrl, f"{cfile} + {scenario.path}{srcs}")


def profile_scenario(path: Path) -> Scenario:
    """A vehicle profile (params/vehicles/*.yaml) as a scenario that changes nothing: the
    trajectory is the controller's own ``reference.*``, the sim and controller blocks are the
    profile's (pass it as both params files to :func:`resolve_run`)."""
    ref = dict(load_params_file(path, CONTROLLER_NODE).get("reference") or {})
    kind = ref.get("type", "hover")
    if kind not in TRAJECTORIES:
        raise ConfigError(str(path), "reference.type",
                          f"{kind!r} is not one of {sorted(TRAJECTORIES)}")
    used = {s.key for s in specs(TRAJECTORIES[kind])}
    traj = {"type": kind, **{k: v for k, v in ref.items() if k in used}}
    return Scenario(name=path.stem, path=path, description=f"vehicle profile {path.stem}",
                    trajectory=traj)


def load_vehicle(path: Path) -> VehicleParams:
    """The ``quadnn_vehicle`` block of a vehicle profile, validated."""
    return from_mapping(VehicleParams, load_params_file(path, VEHICLE_BLOCK), source=str(path))
