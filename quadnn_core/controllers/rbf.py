"""Gaussian RBF network with collinear centres (paper Sec. V-C, docs/design.md section 2).

``w_i(nu) = exp(-||nu - mu_i||^2 / sigma^2)`` with centres ``mu_i = c * Delta_i`` on one line,
``Delta = (2/n) (-n/2, ..., n/2 - 1)``. Because the centres are collinear,

    ||nu - c Delta_i||^2 = ||nu||^2 - 2 Delta_i (c . nu) + Delta_i^2 ||c||^2,

so one evaluation costs one dot product and O(n) scalar work instead of n distance computations.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class CollinearRBF:
    """Gaussian RBF layer ``W(nu)`` of ``n`` neurons with centres ``c * Delta_i``.

    Parameters
    ----------
    c : (p,) direction/scale of the centre line (unit of each input component).
    n : number of neurons (even).
    sigma : Gaussian width, same units as ``nu``.
    """

    def __init__(self, c: FloatArray, n: int, sigma: float) -> None:
        if n < 2 or n % 2:
            raise ValueError(f"RBF neuron count n = {n}: expected an even integer >= 2")
        if not sigma > 0.0:
            raise ValueError(f"RBF width sigma = {sigma}: expected > 0")
        self.c = np.asarray(c, dtype=np.float64).copy()
        self.n = n
        self.sigma = float(sigma)
        self.Delta = (2.0 / n) * np.arange(-n // 2, n // 2, dtype=np.float64)
        inv_s2 = 1.0 / (sigma * sigma)
        self._inv_s2 = inv_s2
        self._a = -(self.Delta**2) * float(self.c @ self.c) * inv_s2
        self._b = 2.0 * self.Delta * inv_s2

    @property
    def centres(self) -> FloatArray:
        """Centres ``mu``, shape (p, n): ``c (x) Delta``."""
        return np.outer(self.c, self.Delta)

    def __call__(self, nu: FloatArray) -> FloatArray:
        """Activations ``W(nu)``, shape (n,), in (0, 1]."""
        s = float(self.c @ nu)
        nn = float(nu @ nu)
        arg = self._a + self._b * s
        arg -= nn * self._inv_s2
        return np.asarray(np.exp(arg), dtype=np.float64)

    def direct(self, nu: FloatArray) -> FloatArray:
        """Reference evaluation from the distances to every centre (for tests)."""
        diff = nu[:, None] - self.centres
        return np.asarray(np.exp(-np.sum(diff * diff, axis=0) / (self.sigma * self.sigma)))


class ConstantFeature:
    """A single neuron whose activation is always 1: ``W(nu) = [1]``.

    With it ``theta_hat^T W = theta_hat`` and the adaptive law (15)-(16) becomes the integral
    action ``dd_hat/dt = K Proj(beta z_p + z_v - k d_hat)`` -- the paper's "degenerate NN"
    (Sec. VI), our IA controller.
    """

    n = 1

    def __call__(self, nu: FloatArray) -> FloatArray:
        """Activations ``[1.0]``, shape (1,)."""
        return np.ones(1)

    def direct(self, nu: FloatArray) -> FloatArray:
        """Same as calling (for the tests' literal transcriptions)."""
        return np.ones(1)
