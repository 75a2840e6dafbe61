"""Typed, validated parameter sets: frozen dataclasses built from ROS-style parameter mappings.

Every gain or model constant is declared once, as a dataclass field made with :func:`param`,
carrying its unit, range and description. The same declaration serves three readers:

- :func:`from_mapping` builds the dataclass from a (nested) mapping such as the
  ``ros__parameters`` block of a ``--params-file`` YAML, with rclpy's strict typing rules (a
  double must be written ``6.0``; an int is refused), unknown-key detection and range checks;
- :func:`to_mapping` writes it back (for bag metadata and round trips);
- :func:`specs` lists :class:`ParamSpec` entries from which the ROS node builds its parameter
  descriptors.

Errors are :class:`ConfigError` and name the source, the dotted key, the value and what was
expected.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

T = TypeVar("T")

_META = "quadnn"


class ConfigError(ValueError):
    """A parameter was missing, of the wrong type, out of range, unknown, or inconsistent."""

    def __init__(self, source: str, key: str, message: str) -> None:
        self.source = source
        self.key = key
        self.message = message
        where = f"{source}: " if source else ""
        super().__init__(f"{where}parameter '{key}': {message}")

    def __reduce__(self) -> tuple[type[ConfigError], tuple[str, str, str]]:
        """Picklable with its three fields (a worker process's error reaches its parent)."""
        return (ConfigError, (self.source, self.key, self.message))


@dataclass(frozen=True)
class ParamSpec:
    """Declaration of one scalar or vector parameter (see :func:`param`)."""

    key: str
    kind: str  # "double", "int", "bool", "string", "double_array", "string_array"
    default: Any
    unit: str
    doc: str
    lo: float | None
    hi: float | None
    lo_open: bool
    hi_open: bool
    length: int | None
    choices: tuple[str, ...] | None
    read_only: bool

    def describe_range(self) -> str:
        """Human text for the allowed range, e.g. ``(0, inf)``."""
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        left = "(" if self.lo is None or self.lo_open else "["
        right = ")" if self.hi is None or self.hi_open else "]"
        return f"{left}{lo}, {hi}{right}"


def param(
    default: Any,
    *,
    unit: str = "",
    doc: str = "",
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
    length: int | None = None,
    choices: tuple[str, ...] | None = None,
    read_only: bool = False,
) -> Any:
    """Declare a dataclass field as a parameter with unit, range and description.

    Vectors are tuples of floats (immutable, so frozen dataclasses stay hashable); a non-empty
    tuple of strings is a string array (any length unless ``length`` is given).
    ``read_only`` marks structural parameters (changing them resets adaptive state).
    """
    meta = {
        "unit": unit,
        "doc": doc,
        "lo": lo,
        "hi": hi,
        "lo_open": lo_open,
        "hi_open": hi_open,
        "length": length,
        "choices": choices,
        "read_only": read_only,
    }
    return dataclasses.field(default=default, metadata={_META: meta})


def _kind_of(default: Any) -> str:
    if isinstance(default, bool):
        return "bool"
    if isinstance(default, int):
        return "int"
    if isinstance(default, float):
        return "double"
    if isinstance(default, str):
        return "string"
    if isinstance(default, tuple) and default and all(isinstance(x, str) for x in default):
        return "string_array"
    if isinstance(default, tuple):
        return "double_array"
    raise TypeError(f"unsupported parameter default {default!r}")


def specs(cls: type, prefix: str = "") -> list[ParamSpec]:
    """All parameter declarations of a (nested) config dataclass, with dotted keys."""
    out: list[ParamSpec] = []
    for f in dataclasses.fields(cls):
        key = f"{prefix}{f.name}"
        if _META not in f.metadata:
            sub = f.default_factory if f.default_factory is not dataclasses.MISSING else None
            if sub is None or not dataclasses.is_dataclass(sub):
                raise TypeError(f"field {key} of {cls.__name__} is not declared with param()")
            out.extend(specs(sub, prefix=f"{key}."))
            continue
        m = f.metadata[_META]
        kind = _kind_of(f.default)
        out.append(
            ParamSpec(
                key=key,
                kind=kind,
                default=f.default,
                unit=m["unit"],
                doc=m["doc"],
                lo=m["lo"],
                hi=m["hi"],
                lo_open=m["lo_open"],
                hi_open=m["hi_open"],
                length=m["length"] if m["length"] is not None else (
                    len(f.default) if isinstance(f.default, tuple) and kind == "double_array"
                    else None
                ),
                choices=m["choices"],
                read_only=m["read_only"],
            )
        )
    return out


def _check_number(spec: ParamSpec, x: float, source: str, key: str) -> None:
    if not math.isfinite(x):
        raise ConfigError(source, key, f"value {x!r} is not finite")
    if spec.lo is not None and (x < spec.lo or (spec.lo_open and x == spec.lo)):
        raise ConfigError(source, key, f"value {x!r} outside {spec.describe_range()} {spec.unit}")
    if spec.hi is not None and (x > spec.hi or (spec.hi_open and x == spec.hi)):
        raise ConfigError(source, key, f"value {x!r} outside {spec.describe_range()} {spec.unit}")


def _looks_numeric(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def coerce(spec: ParamSpec, value: Any, source: str = "", *, lenient: bool = False) -> Any:
    """Check ``value`` against ``spec`` and return it in the dataclass's representation.

    With ``lenient`` an int is accepted for a double (command-line use); otherwise rclpy's rule
    applies and ``6`` is refused where ``6.0`` is expected.
    """
    key = spec.key
    if spec.kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(source, key, f"expected a bool, got {value!r}")
        return value
    if spec.kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, key, f"expected an integer, got {value!r}")
        _check_number(spec, float(value), source, key)
        return value
    if spec.kind == "double":
        if isinstance(value, str) and _looks_numeric(value):
            raise ConfigError(source, key, f"expected a double, got the string {value!r} "
                              "(YAML 1.1 reads an exponent without a sign as text: write "
                              "1.0e+9, not 1.0e9)")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(source, key, f"expected a double, got {value!r}")
        if isinstance(value, int) and not lenient:
            raise ConfigError(
                source, key, f"expected a double, got the integer {value!r} (write {value}.0)"
            )
        x = float(value)
        _check_number(spec, x, source, key)
        return x
    if spec.kind == "string":
        if not isinstance(value, str):
            raise ConfigError(source, key, f"expected a string, got {value!r}")
        if spec.choices is not None and value not in spec.choices:
            raise ConfigError(source, key, f"value {value!r} not one of {list(spec.choices)}")
        return value
    if spec.kind == "string_array":
        if isinstance(value, str | bytes) or not hasattr(value, "__len__"):
            raise ConfigError(source, key, f"expected a list of strings, got {value!r}")
        items = list(value)
        if spec.length is not None and len(items) != spec.length:
            raise ConfigError(source, key, f"expected a list of {spec.length} strings, got "
                              f"{len(items)} items")
        for i, item in enumerate(items):
            if not isinstance(item, str):
                raise ConfigError(source, key, f"item {i} is {item!r}, expected a string")
        return tuple(items)
    # double_array
    if isinstance(value, str | bytes) or not hasattr(value, "__len__"):
        raise ConfigError(source, key, f"expected a list of {spec.length} doubles, got {value!r}")
    items = list(value)
    if spec.length is not None and len(items) != spec.length:
        raise ConfigError(
            source, key, f"expected a list of {spec.length} doubles, got {len(items)} items"
        )
    out = []
    for i, item in enumerate(items):
        if isinstance(item, bool) or not isinstance(item, int | float):
            raise ConfigError(source, key, f"item {i} is {item!r}, expected a double")
        if isinstance(item, int) and not lenient:
            raise ConfigError(
                source, key,
                f"item {i} is the integer {item!r}, expected a double (write {item}.0)",
            )
        x = float(item)
        _check_number(spec, x, source, f"{key}[{i}]")
        out.append(x)
    return tuple(out)


def flatten(mapping: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten nested mappings to dotted keys (``{'a': {'b': 1}} -> {'a.b': 1}``)."""
    out: dict[str, Any] = {}
    for k, v in mapping.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, prefix=f"{key}."))
        else:
            out[key] = v
    return out


def from_mapping(
    cls: type[T],
    mapping: Mapping[str, Any],
    *,
    source: str = "",
    lenient: bool = False,
    allow_unknown: bool = False,
) -> T:
    """Build the config dataclass ``cls`` from a nested or dotted mapping.

    Missing keys take their declared defaults. Unknown keys raise unless ``allow_unknown``.
    The dataclass's own ``__post_init__`` then checks cross-field conditions.
    """
    flat = flatten(mapping)
    declared = {s.key: s for s in specs(cls)}
    if not allow_unknown:
        unknown = sorted(set(flat) - set(declared))
        if unknown:
            raise ConfigError(
                source, unknown[0], f"unknown parameter (known: {', '.join(sorted(declared))})"
            )
    values = {k: coerce(declared[k], v, source, lenient=lenient) for k, v in flat.items()
              if k in declared}
    return _build(cls, values, "", source)


def _build(cls: type[T], values: Mapping[str, Any], prefix: str, source: str) -> T:
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        key = f"{prefix}{f.name}"
        if _META in f.metadata:
            if key in values:
                kwargs[f.name] = values[key]
        else:
            sub = f.default_factory  # a nested config dataclass
            kwargs[f.name] = _build(sub, values, f"{key}.", source)  # type: ignore[arg-type]
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        if source and not exc.source:
            raise ConfigError(source, exc.key, exc.message) from None
        raise


def to_mapping(obj: Any) -> dict[str, Any]:
    """Nested plain-Python mapping of a config dataclass (tuples become lists)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            out[f.name] = to_mapping(v)
        elif isinstance(v, tuple):
            out[f.name] = list(v)
        else:
            out[f.name] = v
    return out


def replace_dotted(obj: T, updates: Mapping[str, Any], *, source: str = "",
                   lenient: bool = True) -> T:
    """Return a copy of config ``obj`` with dotted-key ``updates`` applied and re-validated."""
    base = flatten(to_mapping(obj))
    declared = {s.key: s for s in specs(type(obj))}
    for k, v in updates.items():
        if k not in declared:
            known = ", ".join(sorted(declared))
            raise ConfigError(source, k, f"unknown parameter (known: {known})")
        base[k] = coerce(declared[k], v, source, lenient=lenient)
    return from_mapping(type(obj), base, source=source, lenient=True)
