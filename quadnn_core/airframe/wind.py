"""Brownian wind (paper Sec. V-B, as corrected in docs/design.md section 4).

The wind state is its velocity ``v_w`` (3,) in NED plus the held noise sample ``w_d`` (3,):

    dv_w/dt = rate ⊙ (-(v_w - mean) + gain ⊙ w_d)

``w_d`` is redrawn every ``sample_time`` from the run's generator as a zero-mean Gaussian of
variance ``noise_power / sample_time`` (Simulink's band-limited white noise of power
``noise_power``). The force on the vehicle is the drag ``f_w = drag ⊙ v_w ⊙ |v_w|`` in NED (the
paper's "components of w_d" is a typo for ``v_w``; the literal unsigned square is an option).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from quadnn_core.airframe.params import WindParams

FloatArray = NDArray[np.float64]


def noise_std(params: WindParams) -> float:
    """Standard deviation of one held noise sample, ``sqrt(noise_power / sample_time)``."""
    return math.sqrt(params.noise_power / params.sample_time)


def draw_noise(params: WindParams, rng: np.random.Generator) -> FloatArray:
    """A fresh held noise sample ``w_d`` (3,) from ``rng``."""
    w_d: FloatArray = noise_std(params) * rng.standard_normal(3)
    return w_d


def wind_rate(params: WindParams, v_w: FloatArray, w_d: FloatArray) -> FloatArray:
    """``dv_w/dt`` (3,) NED, m/s^2, for wind velocity ``v_w`` and held sample ``w_d``."""
    rate = np.asarray(params.rate, dtype=np.float64)
    dev = np.asarray(v_w, dtype=np.float64) - np.asarray(params.mean, dtype=np.float64)
    drive = np.asarray(params.gain, dtype=np.float64) * np.asarray(w_d, dtype=np.float64)
    out: FloatArray = rate * (drive - dev)
    return out


def wind_force(params: WindParams, v_w: FloatArray) -> FloatArray:
    """Drag force of the wind on the vehicle, (3,) NED, N."""
    vw = np.asarray(v_w, dtype=np.float64)
    sq = vw * np.abs(vw) if params.signed_square else vw * vw
    out: FloatArray = np.asarray(params.drag, dtype=np.float64) * sq
    return out


def stationary_std(params: WindParams) -> FloatArray:
    """Stationary standard deviation (3,) of ``v_w`` about ``mean``, m/s, for held noise.

    Exactly discretised over one hold, ``v_w[k+1] - mean = phi (v_w[k] - mean) +
    (1 - phi) gain w_d[k]`` with ``phi = exp(-rate Ts)``, so the stationary variance is
    ``gain^2 (noise_power / Ts) (1 - phi) / (1 + phi) = gain^2 noise_power tanh(rate Ts/2) / Ts``,
    which tends to the continuous-time ``rate gain^2 noise_power / 2`` as ``Ts -> 0``.
    """
    rate = np.asarray(params.rate)
    gain = np.asarray(params.gain)
    Ts = params.sample_time
    return np.sqrt(gain**2 * params.noise_power * np.tanh(0.5 * rate * Ts) / Ts)
