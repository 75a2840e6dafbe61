"""``quadnn calibrate BAG --profile P``: the thrust per command unit from a flight's hovers.

In a hover (speed, tilt and vertical acceleration small, above the ground-effect height) the
vertical force balance (NED, eq. of motion ``m vdot_z = m g - k T R_33``) gives the ratio ``k``
of the thrust the vehicle really made to the thrust ``T`` the law commanded in the profile's
units (``/cmd/wrench``): ``k = m (g - vdot_z) / (T R_33)``, with the profile's (weighed) mass
``m``. The stack's thrust per command unit is then ``k`` times the profile's, and the mass the
network absorbed (the extra weight the law acted against) is ``T R_33 / (g - vdot_z) - m``.
The corrected profile scales the flight stack's thrust constants (Crazyflie
``motor_thrust_max``, PX4 ``CA_ROTORn_CT``) by ``k``; nothing else changes.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from msg_bridge.interfaces import (
    CONTROLLER_NODE,
    VEHICLE_BLOCK,
    WRENCH,
    fully_qualified,
    key_matches,
)
from quadnn_core.config import ConfigError, from_mapping
from quadnn_core.controllers.nn_config import VehicleModel
from quadnn_core.sim.log import SimLog
from quadnn_core.vehicles import Px4Allocation, VehicleParams
from quadnn_tools.params_files import load_params_file, load_vehicle, read_yaml


@dataclass(frozen=True)
class HoverLimits:
    """What counts as hovering (per log row) and how long a segment must last."""

    max_speed: float = 0.1  # m/s
    max_tilt_deg: float = 5.0
    max_vertical_accel: float = 0.5  # m/s^2
    min_height: float = 0.5  # m above the floor (z = 0): clear of the ground effect
    min_duration: float = 1.0  # s


@dataclass(frozen=True)
class Calibration:
    """The estimate (see the module); ``thrust_ratio`` = real / commanded thrust."""

    thrust_ratio: float
    thrust_per_unit_profile: float  # N per stack command unit, as the profile says
    thrust_per_unit: float  # N per unit, estimated
    mass_absorbed: float  # kg
    mass: float  # kg, the profile's
    hover_rows: int
    segments: list[tuple[float, float]]  # (start, end) s

    def as_dict(self) -> dict[str, Any]:
        return {"thrust_ratio": self.thrust_ratio,
                "thrust_per_unit_profile_N": self.thrust_per_unit_profile,
                "thrust_per_unit_N": self.thrust_per_unit,
                "mass_absorbed_kg": self.mass_absorbed, "mass_kg": self.mass,
                "hover_rows": self.hover_rows, "hover_segments_s": self.segments}


def thrust_per_unit(vehicle: VehicleParams, source: str) -> float:
    """N of collective thrust per unit of the stack's thrust command."""
    if vehicle.stack == "crazyflie":
        return vehicle.crazyflie.thrust_per_unit
    if vehicle.stack == "px4":
        return Px4Allocation.from_params(vehicle.px4).thrust_per_unit
    raise ConfigError(source, "stack", f"'{vehicle.stack}': no thrust command unit to "
                                       "calibrate (expected px4 or crazyflie)")


def hover_rows(log: SimLog, limits: HoverLimits) -> tuple[np.ndarray, np.ndarray]:
    """(mask of hover rows, vertical acceleration vdot_z NED m/s^2) of a flight log."""
    t = np.asarray(log.t)
    vz_dot = np.gradient(log.v[:, 2], t) if len(t) > 2 else np.full(len(t), np.nan)
    speed = np.linalg.norm(log.v, axis=1)
    tilt = np.degrees(np.arccos(np.clip(log.R[:, 2, 2], -1.0, 1.0)))
    ok = ((speed < limits.max_speed) & (tilt < limits.max_tilt_deg)
          & (np.abs(vz_dot) < limits.max_vertical_accel) & (-log.p[:, 2] > limits.min_height)
          & np.isfinite(log.T) & (log.T > 0.0))
    # keep runs of at least min_duration
    keep = np.zeros_like(ok)
    i = 0
    while i < len(ok):
        if not ok[i]:
            i += 1
            continue
        j = i
        while j + 1 < len(ok) and ok[j + 1]:
            j += 1
        if t[j] - t[i] >= limits.min_duration:
            keep[i:j + 1] = True
        i = j + 1
    return keep, vz_dot


def calibrate(log: SimLog, model: VehicleModel, tpu_profile: float,
              limits: HoverLimits | None = None) -> Calibration:
    """Estimate from the hover rows of ``log`` (``ValueError`` if there are none)."""
    lim = limits or HoverLimits()
    mask, vz_dot = hover_rows(log, lim)
    if not mask.any():
        raise ValueError(f"no hover segment in the flight (speed < {lim.max_speed} m/s, tilt "
                         f"< {lim.max_tilt_deg} deg, |vdot_z| < {lim.max_vertical_accel} m/s^2, "
                         f"height > {lim.min_height} m, for {lim.min_duration} s)")
    g, m = model.gravity, model.mass
    vertical = log.T[mask] * log.R[mask, 2, 2]  # N, the commanded thrust's vertical part
    need = m * (g - vz_dot[mask])  # N, what the rotors really gave
    ratio = float(np.median(need / vertical))
    absorbed = float(np.median(vertical / (g - vz_dot[mask]))) - m
    t = log.t
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    segments = [(float(t[a]), float(t[b - 1])) for a, b in zip(edges[::2], edges[1::2],
                                                             strict=True)]
    return Calibration(ratio, tpu_profile, ratio * tpu_profile, absorbed, m,
                       int(mask.sum()), segments)


def corrected_profile(path: Path, ratio: float) -> dict[str, Any]:
    """The profile's document with the stack's thrust constants scaled by ``ratio``."""
    doc = read_yaml(path)
    if not math.isfinite(ratio) or ratio <= 0.0:
        raise ValueError(f"thrust ratio {ratio!r}: expected a positive number")
    for key, block in doc.items():
        if not key_matches(str(key), fully_qualified(VEHICLE_BLOCK)):
            continue
        params = block["ros__parameters"]
        if "crazyflie" in params and params.get("stack") == "crazyflie":
            cf = params["crazyflie"]
            cf["motor_thrust_max"] = float(cf.get("motor_thrust_max", 0.12)) * ratio
        if "px4" in params and params.get("stack") == "px4":
            params["px4"]["ct"] = [float(c) * ratio for c in params["px4"]["ct"]]
    return dict(doc)


def cmd_calibrate(args: argparse.Namespace) -> int:
    from quadnn_tools.flight_bag import read_flight

    profile = Path(args.profile)
    vehicle = load_vehicle(profile)
    tpu = thrust_per_unit(vehicle, str(profile))
    model_map = load_params_file(profile, CONTROLLER_NODE).get("model") or {}
    model = from_mapping(VehicleModel, model_map, source=str(profile))
    log, _ = read_flight(Path(args.bag))
    lim = HoverLimits(min_height=args.min_height, min_duration=args.min_duration)
    try:
        cal = calibrate(log, model, tpu, lim)
    except ValueError as exc:
        print(f"quadnn calibrate: {args.bag}: {exc}", file=sys.stderr)
        return 1
    print(f"{cal.hover_rows} hover rows in {len(cal.segments)} segment(s); thrust per unit "
          f"{cal.thrust_per_unit:.6g} N (profile {cal.thrust_per_unit_profile:.6g} N, ratio "
          f"{cal.thrust_ratio:.4f}); mass the network absorbed {cal.mass_absorbed:+.4g} kg "
          f"(profile mass {cal.mass:g} kg)")
    if args.json:
        Path(args.json).write_text(json.dumps(cal.as_dict(), indent=2) + "\n")
    if args.out:
        doc = corrected_profile(profile, cal.thrust_ratio)
        head = (f"# {profile.name} calibrated by quadnn calibrate {Path(args.bag).name}: "
                f"stack thrust constants x {cal.thrust_ratio:.6f}\n")
        Path(args.out).write_text(head + yaml.safe_dump(doc, sort_keys=False))
        print(f"corrected profile written to {args.out}")
    return 0


def add_calibrate_parser(sub: Any) -> None:
    c = sub.add_parser("calibrate", help="thrust per command unit from a flight's hovers")
    c.add_argument("bag", help=f"the flight (MCAP or rosbag2) with {WRENCH.name} and a state")
    c.add_argument("--profile", required=True, help="the profile it flew "
                                                    "(params/vehicles/NAME.yaml)")
    c.add_argument("--out", help="write the corrected profile here")
    c.add_argument("--json", help="write the estimate as JSON here")
    c.add_argument("--min-height", type=float, default=HoverLimits.min_height,
                   help="m above the floor a hover row must be (ground effect)")
    c.add_argument("--min-duration", type=float, default=HoverLimits.min_duration,
                   help="s a hover segment must last")
    c.set_defaults(func=cmd_calibrate)


__all__ = ["Calibration", "HoverLimits", "add_calibrate_parser", "calibrate",
           "corrected_profile", "thrust_per_unit"]
