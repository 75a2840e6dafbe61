"""The smooth projection operator of Cai, de Queiroz and Dawson (2006), as printed in the paper.

For an estimate ``x_hat`` and an update direction ``y`` (both in R^m)::

    Proj(y, x_hat) = y - eta1 * eta2 / (2 (eps1^2 + 2 eps1 B)^4 B^2) * x_hat
    eta1 = (x_hat^T x_hat - B^2)^4  if x_hat^T x_hat > B^2, else 0
    eta2 = x_hat^T y + sqrt((x_hat^T y)^2 + eps2^2)

It guarantees, in continuous time, ``||x_hat|| <= B + eps1`` and, for any ``||x|| <= B``,
``(x - x_hat)^T Proj(y, x_hat) >= (x - x_hat)^T y``  (eq. (19)).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def projection_gain(B: float, eps1: float) -> float:
    """``1 / (2 (eps1^2 + 2 eps1 B)^4 B^2)``, the constant of eq. (19)."""
    return 1.0 / (2.0 * (eps1 * eps1 + 2.0 * eps1 * B) ** 4 * (B * B))


def projection_scale(xx: Any, xy: Any, B2: Any, c: Any, eps2sq: Any,
                     sqrt: Callable[[Any], Any] = math.sqrt) -> Any:
    """``eta1 eta2 c``: ``Proj(y, x) = y - scale x`` where ``xx = x.x > B2`` (floats or rows).

    ``xx = x^T x``, ``xy = x^T y``, ``B2 = B^2``, ``c`` :func:`projection_gain`, ``eps2sq =
    eps2^2``; ``sqrt`` of the caller's namespace (:mod:`quadnn_core.ops`). The one place the
    formula lives: every law and both simulators call it.
    """
    # eq. (19): eta1 = (x^T x - B^2)^4, eta2 = x^T y + sqrt((x^T y)^2 + eps2^2)
    d2 = (xx - B2) * (xx - B2)
    return c * (d2 * d2) * (xy + sqrt(xy * xy + eps2sq))


def smooth_projection(
    y: FloatArray, x_hat: FloatArray, B: float, eps1: float, eps2: float
) -> FloatArray:
    """``Proj(y, x_hat)`` for one vector; ``y`` and ``x_hat`` have shape (m,)."""
    xx = float(x_hat @ x_hat)
    if xx <= B * B:
        return y
    scale = projection_scale(xx, float(x_hat @ y), B * B, projection_gain(B, eps1), eps2 * eps2)
    return np.asarray(y - scale * x_hat, dtype=np.float64)


def smooth_projection_rows(
    Y: FloatArray, X_hat: FloatArray, B: float, eps1: float, eps2: float,
    xx: FloatArray | None = None,
) -> tuple[FloatArray, BoolArray]:
    """Row-wise ``Proj`` for stacked vectors ``Y, X_hat`` of shape (k, m).

    Each row is projected independently (the paper projects each column of ``theta_hat``; we
    store ``theta_hat^T`` so columns are rows). ``xx`` may pass the precomputed squared row norms
    of ``X_hat``. Returns the projected rows and a (k,) boolean mask of rows where the
    projection was active (``||x_hat|| > B``).
    """
    if xx is None:
        xx = np.einsum("ij,ij->i", X_hat, X_hat)
    B2 = B * B
    active = xx > B2
    if not active.any():
        return Y, active
    xy = np.einsum("ij,ij->i", X_hat, Y)
    scale = np.where(active, projection_scale(xx, xy, B2, projection_gain(B, eps1),
                                              eps2 * eps2, np.sqrt), 0.0)
    return Y - scale[:, None] * X_hat, active
