"""ROS parameters declared from the core's config dataclasses (one declaration, two readers).

:func:`declare_config` declares every field of a config dataclass (see
:func:`quadnn_core.config.specs`) as a ROS parameter under a prefix, with a descriptor carrying
the type, unit, description, range and read-only flag; values given by ``--params-file``
override the defaults (rclpy refuses a wrong type or an out-of-range value at declaration).
:func:`read_config` builds the validated dataclass back from the node's parameters, and
:func:`unknown_overrides` lists keys a params file set that nothing declared (rclpy ignores
them silently).
"""

from __future__ import annotations

import sys
from typing import Any, TypeVar

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
)
from rclpy.node import Node

from quadnn_core.config import ParamSpec, from_mapping, specs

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


def declare_config(node: Node, cls: type, prefix: str = "", *,
                   read_only: bool = False) -> list[str]:
    """Declare every field of ``cls`` as ``prefix + dotted key``; returns the names declared."""
    names = []
    for spec in specs(cls):
        name = f"{prefix}{spec.key}"
        node.declare_parameter(name, _default(spec),
                               descriptor(spec, name, read_only=read_only))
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
