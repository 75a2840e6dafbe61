"""Fault injection for the simulator: mocap drops, blackouts, latency, jitter, outlier bursts,
rotor thrust loss and a mass change mid-flight.

A fault is written ``KIND:ARGS`` (the ``quadnn sim --fault`` syntax):

=================================  ==========================================================
``drops:P``                        each mocap frame is lost with probability P
``blackout:T0:DUR``                no mocap frame captured in [T0, T0 + DUR) s
``latency:S``                      every frame arrives S seconds after capture
``jitter:S``                       stamp and arrival jitter, std S seconds
``outliers:T0:N:MAG``              the first N frames captured at or after T0 are MAG metres off
                                   (along +x of the inertial frame)
``motor:T0:DUR:I:FRAC``            rotor I (0-3) produces FRAC of its thrust in [T0, T0 + DUR)
``mass:T0:FACTOR``                 the true mass becomes FACTOR times its value at T0
=================================  ==========================================================
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, NamedTuple

from quadnn_core.config import ConfigError
from quadnn_core.ops import SCALAR, Ops
from quadnn_core.sensing import MocapParams

#: A frame captured closer than this before an outlier burst's start counts as in it (s).
_TIME_TOL = 1e-9

KINDS = {
    "drops": ("P",),
    "blackout": ("T0", "DUR"),
    "latency": ("S",),
    "jitter": ("S",),
    "outliers": ("T0", "N", "MAG"),
    "motor": ("T0", "DUR", "I", "FRAC"),
    "mass": ("T0", "FACTOR"),
}


@dataclass(frozen=True)
class Fault:
    """One parsed fault (see the module table); unused fields are 0."""

    kind: str
    t0: float = 0.0
    duration: float = 0.0
    value: float = 0.0
    count: int = 0
    index: int = 0

    @property
    def t_end(self) -> float:
        """End of the fault's window (s); ``inf`` for persistent faults."""
        if self.kind in ("blackout", "motor"):
            return self.t0 + self.duration
        return math.inf


def parse_fault(text: str) -> Fault:
    """Parse ``KIND:ARGS``; raises :class:`ConfigError` naming the field and expected form."""
    kind, *args = text.strip().split(":")
    if kind not in KINDS:
        raise ConfigError("--fault", text, f"unknown fault kind {kind!r} "
                          f"(expected one of {', '.join(KINDS)})")
    names = KINDS[kind]
    form = f"{kind}:{':'.join(names)}"
    if len(args) != len(names):
        raise ConfigError("--fault", text, f"expected {form}")
    vals: dict[str, float] = {}
    for name, a in zip(names, args, strict=True):
        try:
            x = float(a)
        except ValueError:
            raise ConfigError("--fault", text,
                              f"{name} = {a!r} is not a number ({form})") from None
        if not math.isfinite(x) or x < 0.0:
            raise ConfigError("--fault", text, f"{name} = {a!r}: expected a finite value >= 0")
        vals[name] = x
    if kind == "drops":
        if vals["P"] > 1.0:
            raise ConfigError("--fault", text, "P is a probability in [0, 1]")
        return Fault(kind, value=vals["P"])
    if kind in ("latency", "jitter"):
        return Fault(kind, value=vals["S"])
    if kind == "blackout":
        return Fault(kind, t0=vals["T0"], duration=vals["DUR"])
    if kind == "outliers":
        if vals["N"] != int(vals["N"]) or vals["N"] < 1:
            raise ConfigError("--fault", text, "N is a whole number of frames >= 1")
        return Fault(kind, t0=vals["T0"], count=int(vals["N"]), value=vals["MAG"])
    if kind == "motor":
        if vals["I"] not in (0.0, 1.0, 2.0, 3.0):
            raise ConfigError("--fault", text, "I is a rotor index 0-3")
        if vals["FRAC"] > 1.0:
            raise ConfigError("--fault", text, "FRAC is a thrust fraction in [0, 1]")
        return Fault(kind, t0=vals["T0"], duration=vals["DUR"], index=int(vals["I"]),
                     value=vals["FRAC"])
    if vals["FACTOR"] <= 0.0:
        raise ConfigError("--fault", text, "FACTOR must be > 0")
    return Fault(kind, t0=vals["T0"], value=vals["FACTOR"])


@dataclass(frozen=True)
class FaultSchedule:
    """A set of faults, queried by the vehicle session at frame and step times."""

    faults: tuple[Fault, ...] = ()

    @staticmethod
    def parse(texts: list[str] | tuple[str, ...]) -> FaultSchedule:
        """Schedule from ``--fault`` strings."""
        return FaultSchedule(tuple(parse_fault(t) for t in texts))

    def _of(self, kind: str) -> list[Fault]:
        return [f for f in self.faults if f.kind == kind]

    def mocap_params(self, base: MocapParams) -> MocapParams:
        """``base`` with drop probability, latency and jitter faults folded in."""
        out = base
        for f in self._of("drops"):
            out = dataclasses.replace(out, dropout_prob=max(out.dropout_prob, f.value))
        for f in self._of("latency"):
            out = dataclasses.replace(out, latency=out.latency + f.value)
        for f in self._of("jitter"):
            out = dataclasses.replace(out, jitter=max(out.jitter, f.value))
        return out

    def frame_blocked(self, t: float) -> bool:
        """Whether a frame captured at ``t`` is lost to a blackout."""
        return any(f.t0 <= t < f.t_end for f in self._of("blackout"))

    def outlier_bursts(self) -> list[Fault]:
        """The outlier bursts, in the order given."""
        return self._of("outliers")

    def mass_factor(self, t: float) -> float:
        """Product of the mass factors in force at ``t``."""
        m = 1.0
        for f in self._of("mass"):
            if t >= f.t0:
                m *= f.value
        return m

    def rotor_efficiency(self, t: float) -> tuple[float, float, float, float]:
        """Per-rotor thrust fraction in force at ``t``."""
        eff = [1.0, 1.0, 1.0, 1.0]
        for f in self._of("motor"):
            if f.t0 <= t < f.t_end:
                eff[f.index] *= f.value
        return (eff[0], eff[1], eff[2], eff[3])

    def airframe_change_times(self) -> list[float]:
        """Times at which the true airframe changes (mass, rotor efficiency), sorted."""
        ts: set[float] = set()
        for f in self.faults:
            if f.kind == "mass":
                ts.add(f.t0)
            elif f.kind == "motor":
                ts.update((f.t0, f.t_end))
        return sorted(ts)

    def first_time(self) -> float | None:
        """Start of the earliest time-windowed fault (None if there is none)."""
        ts = [f.t0 for f in self.faults if f.kind in ("blackout", "outliers", "motor", "mass")]
        return min(ts) if ts else None


class FrameFaults(NamedTuple):
    """The frame faults of a schedule (blackouts, outlier bursts) as :meth:`apply` takes them:
    tuples of floats for one run, of ``(B,)`` rows for a batch (padded with empty windows)."""

    bo_t0: tuple[Any, ...]  # blackout windows [t0, t1), s
    bo_t1: tuple[Any, ...]
    burst_t0: tuple[Any, ...]  # outlier bursts: start (s), frames left, offset along +x (m)
    burst_left: tuple[Any, ...]
    burst_mag: tuple[Any, ...]

    @staticmethod
    def of(s: FaultSchedule) -> FrameFaults:
        bo, bu = s._of("blackout"), s.outlier_bursts()
        return FrameFaults(tuple(f.t0 for f in bo), tuple(f.t_end for f in bo),
                           tuple(f.t0 for f in bu), tuple(float(f.count) for f in bu),
                           tuple(f.value for f in bu))

    def apply(self, tf: float, ok: Any, ns: Ops = SCALAR) -> tuple[Any, Any, FrameFaults]:
        """A frame captured at ``tf`` (``ok``: delivered): whether a blackout leaves it, the
        outlier offset (m, +x) of the bursts it falls in, and the bursts' frames left after it.
        """
        for t0, t1 in zip(self.bo_t0, self.bo_t1, strict=True):
            ok = ok & ((tf < t0) | (tf >= t1))
        dx: Any = 0.0
        left = []
        for t0, n, mag in zip(self.burst_t0, self.burst_left, self.burst_mag, strict=True):
            hit = ok & (n > 0.0) & (tf >= t0 - _TIME_TOL)
            dx = dx + ns.where(hit, mag, 0.0)
            left.append(n - ns.where(hit, 1.0, 0.0))
        return ok, dx, self._replace(burst_left=tuple(left))
