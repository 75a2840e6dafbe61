"""Thrust calibration from the hover segments of a flight (``quadnn calibrate``).

Frames and units: inertial NED (z down), SI. In a hover the airframe's translational dynamics
(eq. (1) of the paper, drag and ground effect negligible at hover height and speed) reduce to::

    m (g e3 - a) = T_true R e3        so        T_true = m ||g e3 - a||

with ``a`` the window's mean acceleration (a straight-line fit of the velocity). The commanded
thrust ``T_cmd`` is what the controller asked for, converted to newtons with the profile's
constants; the ratio ``T_true / T_cmd`` over the hover windows is the factor by which every
thrust-per-command-unit constant of the profile is off. Hover alone cannot tell a thrust
constant error from a mass error (both scale ``T / (m g)``): the mass ``m`` is taken as weighed
(the profile's model mass) and the whole ratio is attributed to the thrust constants.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadnn_core.config import ConfigError
from quadnn_core.types import FloatArray


@dataclass(frozen=True)
class HoverCriteria:
    """What counts as a hover window (NED, SI)."""

    max_speed: float = 0.1  # m/s, largest speed in the window
    min_duration: float = 1.0  # s, shortest window kept
    min_thrust: float = 0.5  # fraction of m g the command must reach (airborne, not spooling)
    trim: float = 0.25  # s dropped at each end (the hover's entry and exit transients)
    min_height: float = 0.5  # m above the floor (NED z = 0): clear of the ground effect


@dataclass(frozen=True)
class HoverWindow:
    """One hover window: its span (s), mean commanded and inferred true thrust (N)."""

    t0: float
    t1: float
    thrust_cmd: float
    thrust_true: float
    accel: tuple[float, float, float]  # mean acceleration, m/s^2 (NED)

    @property
    def scale(self) -> float:
        """True thrust per commanded newton in this window."""
        return self.thrust_true / self.thrust_cmd


@dataclass(frozen=True)
class ThrustCalibration:
    """Result of :func:`calibrate_thrust`.

    Attributes
    ----------
    scale : float
        True thrust per commanded newton (duration-weighted over the windows): multiply the
        profile's thrust constants by it.
    windows : tuple of HoverWindow
        The hover windows used.
    mass : float
        Mass taken as weighed, kg.
    mass_equivalent : float
        Mass the commanded hover thrust holds up at the profile's constants, kg
        (``mass / scale``).
    """

    scale: float
    windows: tuple[HoverWindow, ...]
    mass: float
    mass_equivalent: float

    @property
    def spread(self) -> float:
        """Largest minus smallest per-window scale (0 for one window)."""
        s = [w.scale for w in self.windows]
        return max(s) - min(s)

    @property
    def hover_time(self) -> float:
        """Total duration of the windows, s."""
        return sum(w.t1 - w.t0 for w in self.windows)


def hover_windows(t: FloatArray, v: FloatArray, T: FloatArray, hover_thrust: float,
                  criteria: HoverCriteria = HoverCriteria(),
                  height: FloatArray | None = None) -> list[tuple[int, int]]:
    """Index spans ``[i0, i1)`` of the rows that hover.

    Parameters
    ----------
    t : (N,) s, increasing.  v : (N, 3) velocity, m/s (NED).  T : (N,) commanded thrust, N.
    height : (N,) m above the floor (``-p_z``); None: not checked.
    hover_thrust : float
        ``m g`` of the weighed mass, N (the airborne test is ``T >= min_thrust m g``).
    """
    ok = np.isfinite(v).all(axis=1) & np.isfinite(T)
    ok &= np.linalg.norm(np.where(np.isfinite(v), v, 0.0), axis=1) <= criteria.max_speed
    ok &= T >= criteria.min_thrust * hover_thrust
    if height is not None:
        ok &= height >= criteria.min_height
    spans: list[tuple[int, int]] = []
    i, n = 0, len(t)
    while i < n:
        if not ok[i]:
            i += 1
            continue
        j = i
        while j < n and ok[j]:
            j += 1
        lo = int(np.searchsorted(t, t[i] + criteria.trim))
        hi = int(np.searchsorted(t, t[j - 1] - criteria.trim, side="right"))
        if hi - lo >= 3 and t[hi - 1] - t[lo] >= criteria.min_duration:
            spans.append((lo, hi))
        i = j
    return spans


def calibrate_thrust(t: FloatArray, v: FloatArray, T: FloatArray, *, mass: float,
                     gravity: float, criteria: HoverCriteria = HoverCriteria(),
                     height: FloatArray | None = None,
                     source: str = "flight") -> ThrustCalibration:
    """Thrust scale ``T_true / T_cmd`` from the hover windows of a flight (module docstring).

    Parameters
    ----------
    t : (N,) s.  v : (N, 3) m/s, NED.  T : (N,) commanded collective thrust, N.
    height : (N,) m above the floor; None: the ``min_height`` criterion is not applied.
    mass : float
        Weighed mass, kg.
    gravity : float
        m/s^2.
    source : str
        Names the flight in errors.

    Raises
    ------
    ConfigError
        Without a hover window (the criteria are named).
    """
    t = np.asarray(t, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    T = np.asarray(T, dtype=np.float64)
    spans = hover_windows(t, v, T, mass * gravity, criteria, height)
    if not spans:
        raise ConfigError(source, "hover", (
            f"no hover window: none of at least {criteria.min_duration:g} s with speed <= "
            f"{criteria.max_speed:g} m/s, thrust >= {criteria.min_thrust:g} m g and height >= "
            f"{criteria.min_height:g} m (fly a hover of a few seconds clear of the ground "
            "effect, e.g. the mission's hold after take-off)"))
    windows = []
    e3g = np.array([0.0, 0.0, gravity])
    for lo, hi in spans:
        tw = t[lo:hi]
        accel = np.polyfit(tw - tw[0], v[lo:hi], 1)[0]  # slope per axis, m/s^2
        windows.append(HoverWindow(
            float(tw[0]), float(tw[-1]), float(np.mean(T[lo:hi])),
            float(mass * np.linalg.norm(e3g - accel)), (float(accel[0]), float(accel[1]),
                                                         float(accel[2]))))
    dur = np.array([w.t1 - w.t0 for w in windows])
    scale = float(np.dot(dur, [w.thrust_true for w in windows])
                  / np.dot(dur, [w.thrust_cmd for w in windows]))
    return ThrustCalibration(scale, tuple(windows), mass, mass / scale)
