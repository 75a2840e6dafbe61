"""The few operations a numerical kernel needs beyond arithmetic, for floats and for rows.

Every model of :mod:`quadnn_core` that both simulators evaluate (airframe derivative, rotor
allocation, NN law and adaptation, projection, disturbance, mocap sensor, estimator, SO(3)
helpers) is written once, on scalars: ``a * b + c`` works on Python floats (one run) and on
``(B,)`` numpy rows (a batch of runs) alike. What differs is looked up in a namespace, the
way Drake writes a system once for several scalar types: :data:`SCALAR` (``math``, builtins;
the sequential path stays on plain floats) or :data:`ROWS` (numpy ufuncs). Kernels bind the
functions they use to locals once per call (or per closure), so a float run pays no lookups.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

#: Components of a vector or matrix: floats (one run) or rows, as a sequence or a ``(k, B)``
#: array.
Comps = Sequence[Any] | NDArray[Any]


def _where(c: Any, a: Any, b: Any) -> Any:
    return a if c else b


def _stack_list(xs: list[Any]) -> list[Any]:
    return xs


def _stack_rows(xs: list[Any]) -> Any:
    """``(len(xs), B)`` array of equally shaped rows."""
    return np.array(xs)


_TWO_PI = 2.0 * math.pi


def _wrap_pi(x: float) -> float:
    # remainder(inf) raises; a non-finite angle stays non-finite
    return math.remainder(x, _TWO_PI) if math.isfinite(x) else x


def _wrap_pi_rows(x: Any) -> Any:
    return x - _TWO_PI * np.rint(x / _TWO_PI)


def _max_abs(a: float, b: float, c: float, d: float, e: float, f: float) -> float:
    return max(abs(a), abs(b), abs(c), abs(d), abs(e), abs(f))


def _max_abs_rows(*xs: Any) -> Any:
    a = np.array(xs)  # (not np.stack: its Python-level checks cost more than the reduction)
    return np.abs(a, out=a).max(axis=0)


@dataclass(frozen=True)
class Ops:
    """Operations that differ between float and row evaluation (each ``f(x)`` elementwise).

    ``any``/``all`` reduce a condition to one Python bool (a branch every run may skip; hot
    kernels test ``c if ns.scalar else ns.any(c)``, which costs a float run no call);
    ``stack`` turns a list of values into what the engine carries (list, or ``(k, B)``).
    """

    scalar: bool
    where: Callable[..., Any]
    maximum: Callable[..., Any]
    minimum: Callable[..., Any]
    abs: Callable[..., Any]
    sqrt: Callable[..., Any]
    tanh: Callable[..., Any]
    exp: Callable[..., Any]
    expm1: Callable[..., Any]
    sin: Callable[..., Any]
    cos: Callable[..., Any]
    acos: Callable[..., Any]
    atan2: Callable[..., Any]
    isfinite: Callable[..., Any]
    isnan: Callable[..., Any]
    any: Callable[[Any], bool]
    all: Callable[[Any], bool]
    stack: Callable[[list[Any]], Any]
    max_abs: Callable[..., Any]
    wrap_pi: Callable[..., Any]  # an angle to [-pi, pi]


SCALAR = Ops(True, _where, max, min, abs, math.sqrt, math.tanh, math.exp, math.expm1, math.sin,
             math.cos, math.acos, math.atan2, math.isfinite, math.isnan, bool, bool,
             _stack_list, _max_abs, _wrap_pi)


_count = np.count_nonzero  # (a C call: several times cheaper than ndarray.any on a row)


def _any_rows(c: Any) -> bool:
    return bool(_count(c))


def _all_rows(c: Any) -> bool:
    return bool(_count(c) == np.size(c))


ROWS = Ops(False, np.where, np.maximum, np.minimum, np.abs, np.sqrt, np.tanh, np.exp, np.expm1,
           np.sin, np.cos, np.arccos, np.arctan2, np.isfinite, np.isnan, _any_rows, _all_rows,
           _stack_rows, _max_abs_rows, _wrap_pi_rows)


def rows_of(per_run: Sequence[Any]) -> Any:
    """Per-run constants (floats, tuples, NamedTuples of them) as the same of ``(B,)`` rows."""
    first = per_run[0]
    if isinstance(first, tuple):
        cols = [rows_of([r[i] for r in per_run]) for i in range(len(first))]
        return first._make(cols) if hasattr(first, "_fields") else tuple(cols)  # type: ignore
    return np.array(per_run)
