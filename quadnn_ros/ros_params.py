"""ROS parameters declared from the core's config dataclasses (one declaration, two readers).

:func:`declare_config` declares every field of a config dataclass (see
:func:`quadnn_core.config.specs`) as a ROS parameter under a prefix, with a descriptor carrying
the type, unit, description, range and read-only flag; values given by ``--params-file``
override the defaults (rclpy refuses a wrong type or an out-of-range value at declaration).
:func:`read_config` builds the validated dataclass back from the node's parameters, and
:func:`unknown_overrides` lists keys a params file set that nothing declared (rclpy ignores
them silently). :func:`check_params_files` refuses a ``--params-file`` that sets nothing for the
node (rcl would run the defaults without a word).
"""

from __future__ import annotations

import sys
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

import yaml
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
)
from rclpy.node import Node

from msg_bridge.interfaces import key_matches, params_key
from quadnn_core.config import ConfigError, ParamSpec, from_mapping, specs

T = TypeVar("T")

_TYPES = {
    "double": ParameterType.PARAMETER_DOUBLE,
    "int": ParameterType.PARAMETER_INTEGER,
    "bool": ParameterType.PARAMETER_BOOL,
    "string": ParameterType.PARAMETER_STRING,
    "double_array": ParameterType.PARAMETER_DOUBLE_ARRAY,
    "string_array": ParameterType.PARAMETER_STRING_ARRAY,
}
_ARRAYS = frozenset({"double_array", "string_array"})
_BIG = sys.float_info.max


def descriptor(spec: ParamSpec, name: str, *, read_only: bool = False) -> ParameterDescriptor:
    """The ROS descriptor of one declared field (range only for scalars)."""
    text = spec.doc
    if spec.unit:
        text = f"{text} [{spec.unit}]"
    if spec.lo is not None or spec.hi is not None:
        text = f"{text}; range {spec.describe_range()}"
    if spec.choices:
        text = f"{text}; one of {', '.join(spec.choices)}"
    d = ParameterDescriptor(name=name, type=_TYPES[spec.kind], description=text,
                            read_only=read_only)
    if spec.kind == "double" and (spec.lo is not None or spec.hi is not None):
        d.floating_point_range = [FloatingPointRange(
            from_value=-_BIG if spec.lo is None else float(spec.lo),
            to_value=_BIG if spec.hi is None else float(spec.hi), step=0.0)]
    elif spec.kind == "int" and (spec.lo is not None or spec.hi is not None):
        d.integer_range = [IntegerRange(
            from_value=-(2**62) if spec.lo is None else int(spec.lo),
            to_value=2**62 if spec.hi is None else int(spec.hi), step=0)]
    return d


def _default(spec: ParamSpec) -> Any:
    return list(spec.default) if spec.kind in _ARRAYS else spec.default


def declare_config(node: Node, cls: type, prefix: str = "", *, read_only: bool = False,
                   defaults: Mapping[str, Any] | None = None) -> list[str]:
    """Declare every field of ``cls`` as ``prefix + dotted key``; returns the names declared.
    ``defaults`` (dotted key -> value) replaces the dataclass defaults (a per-vehicle copy
    of the node's own values)."""
    names = []
    for spec in specs(cls):
        name = f"{prefix}{spec.key}"
        value = _default(spec) if defaults is None or spec.key not in defaults else \
            (list(defaults[spec.key]) if spec.kind in _ARRAYS else defaults[spec.key])
        node.declare_parameter(name, value, descriptor(spec, name, read_only=read_only))
        names.append(name)
    return names


def read_config(node: Node, cls: type[T], prefix: str = "", *, source: str = "",
                overrides: dict[str, Any] | None = None) -> T:
    """Build ``cls`` from the node's current parameter values (plus pending ``overrides``,
    keyed by full parameter name, for validating a live change before it is applied)."""
    values: dict[str, Any] = {}
    for spec in specs(cls):
        name = f"{prefix}{spec.key}"
        if overrides and name in overrides:
            v = overrides[name]
        else:
            v = node.get_parameter(name).value
        values[spec.key] = list(v) if spec.kind in _ARRAYS else v
    return from_mapping(cls, values, source=source or node.get_name())


def unknown_overrides(node: Node) -> list[str]:
    """Parameter names set by ``--params-file``/``-p`` for this node that were never declared."""
    overrides: dict[str, Any] = getattr(node, "_parameter_overrides", {}) or {}
    return sorted(n for n in overrides if not node.has_parameter(n) and n != "use_sim_time")


def ros_args_files(argv: Sequence[str]) -> Iterator[str]:
    """The ``--params-file`` paths of the ``--ros-args`` sections of ``argv`` (as rcl reads
    them: a section runs to ``--`` or the end)."""
    inside = False
    it = iter(argv)
    for a in it:
        if a == "--ros-args":
            inside = True
        elif a == "--":
            inside = False
        elif inside and a == "--params-file":
            path = next(it, None)
            if path is not None:
                yield path


def check_params_files(argv: Sequence[str], fqn: str) -> None:
    """Refuse a ``--params-file`` that sets no parameter of the node ``fqn`` (``/ns/name``):
    an empty file, or one keyed only for other nodes (rcl ignores it silently).

    Raises :class:`ConfigError` naming the file, its keys and the keys that would apply.
    """
    name = fqn.rsplit("/", 1)[-1]
    for path in ros_args_files(argv):
        try:
            doc = yaml.safe_load(Path(path).read_text())
        except (OSError, yaml.YAMLError):
            continue  # rcl's own parser refuses it, with its own message
        keys = [str(k) for k in doc] if isinstance(doc, Mapping) else []
        sets = any(key_matches(k, fqn) and isinstance(doc[k], Mapping)
                   and isinstance(doc[k].get("ros__parameters"), Mapping)
                   and doc[k]["ros__parameters"] for k in keys)
        if not sets:
            found = ", ".join(keys) or "none"
            raise ConfigError(path, "<node key>", (
                f"sets no parameter of node {fqn} (node keys in the file: {found}); key the "
                f"block '{params_key(name)}:' (this node under any namespace), '{fqn}:' or "
                "'/**:'"))


def usage_requested(argv: Sequence[str]) -> bool:
    """``-h`` or ``--help`` before any ``--ros-args`` (then print usage, start no node)."""
    for a in argv[1:]:
        if a == "--ros-args":
            return False
        if a in ("-h", "--help"):
            return True
    return False
