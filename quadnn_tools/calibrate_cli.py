"""``quadnn calibrate BAG --profile P``: the thrust per command unit from a flight's hovers.

Reads the flight (commands and vehicle state, :func:`quadnn_tools.flight_bag.read_flight`),
finds its hover windows and estimates the factor by which the profile's thrust constants are
off (:mod:`quadnn_core.vehicles.calibration`); ``--out`` writes the profile with every
thrust-per-command-unit constant multiplied by it. The mass is the profile's model mass (as
weighed): hover cannot separate a mass error from a thrust-constant error.
"""

from __future__ import annotations

import argparse
import copy
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from msg_bridge.interfaces import (
    CONTROLLER_NODE,
    SIM_NODE,
    VEHICLE_BLOCK,
    fully_qualified,
    key_matches,
)
from quadnn_core.config import ConfigError
from quadnn_core.controllers.registry import controller_config
from quadnn_core.vehicles.calibration import HoverCriteria, ThrustCalibration, calibrate_thrust
from quadnn_tools.params_files import load_params_file, read_yaml

#: Thrust-per-command-unit constants of a profile, per block: (path of keys) in ros__parameters.
SCALED = {
    CONTROLLER_NODE: (("limits", "thrust_max"), ("limits", "torque_max")),
    SIM_NODE: (("airframe", "rotors", "thrust_max"), ("sim", "limits", "thrust_max"),
               ("sim", "limits", "torque_max")),
    VEHICLE_BLOCK: (("px4", "ct"), ("crazyflie", "motor_thrust_max")),
}


def calibrate_bag(bag: Path, profile: Path, topics: Any = None,
                  criteria: HoverCriteria | None = None) -> ThrustCalibration:
    """The thrust calibration of the flight in ``bag`` against ``profile``'s model mass."""
    from quadnn_tools.flight_bag import read_flight

    cfg = controller_config("nn", load_params_file(profile, CONTROLLER_NODE),
                            source=str(profile))
    log, _counts = read_flight(bag, topics)
    return calibrate_thrust(log.t, log.v, log.T, mass=cfg.model.mass,
                            gravity=cfg.model.gravity, criteria=criteria or HoverCriteria(),
                            height=-log.p[:, 2], source=str(bag))


def _scale_at(block: dict[str, Any], path: tuple[str, ...], scale: float) -> bool:
    node: Any = block
    for key in path[:-1]:
        node = node.get(key) if isinstance(node, Mapping) else None
    if not isinstance(node, dict) or path[-1] not in node:
        return False
    value = node[path[-1]]
    node[path[-1]] = ([float(x) * scale for x in value] if isinstance(value, list)
                      else float(value) * scale)
    return True


def corrected_profile(doc: Mapping[str, Any], scale: float) -> tuple[dict[str, Any], list[str]]:
    """``doc`` (a profile's YAML) with its thrust constants times ``scale``; the keys changed."""
    out = copy.deepcopy(dict(doc))
    changed: list[str] = []
    for key, block in out.items():
        params = block.get("ros__parameters") if isinstance(block, Mapping) else None
        if not isinstance(params, dict):
            continue
        for node, paths in SCALED.items():
            if not (str(key) == node or key_matches(str(key), fully_qualified(node))):
                continue
            changed += [f"{key}: {'.'.join(p)}" for p in paths if _scale_at(params, p, scale)]
    return out, changed


def report(cal: ThrustCalibration, profile: Path) -> str:
    """Human-readable result: the windows and the scale."""
    lines = [f"hover windows ({cal.hover_time:.1f} s in all), mass {cal.mass:g} kg "
             f"({profile.name} model mass, as weighed):"]
    for w in cal.windows:
        lines.append(f"  {w.t0:7.2f}-{w.t1:7.2f} s  commanded {w.thrust_cmd:8.4f} N  "
                     f"true {w.thrust_true:8.4f} N  scale {w.scale:.4f}")
    lines.append(f"thrust per commanded newton: {cal.scale:.4f} (windows spread "
                 f"{cal.spread:.4f}); the commanded hover holds up {cal.mass_equivalent:.4g} kg "
                 "at the profile's constants")
    return "\n".join(lines)


def cmd_calibrate(args: argparse.Namespace) -> int:
    from quadnn_tools.bag_cli import topics_of

    profile = Path(args.profile)
    criteria = HoverCriteria(max_speed=args.max_speed, min_duration=args.min_duration,
                             min_height=args.min_height)
    cal = calibrate_bag(Path(args.bag), profile, topics_of(args), criteria)
    print(report(cal, profile))
    if args.json:
        Path(args.json).write_text(json.dumps({
            "scale": cal.scale, "spread": cal.spread, "hover_s": cal.hover_time,
            "mass_kg": cal.mass, "mass_equivalent_kg": cal.mass_equivalent,
            "mass_absorbed_kg": cal.mass_equivalent - cal.mass,
            "windows": [[w.t0, w.t1, w.thrust_cmd, w.thrust_true] for w in cal.windows]},
            indent=2))
    if args.out:
        doc = read_yaml(profile)
        if not isinstance(doc, Mapping):
            raise ConfigError(str(profile), "<file>", "expected a mapping of node names")
        new, changed = corrected_profile(doc, cal.scale)
        head = (f"# {profile.name} calibrated by quadnn calibrate {Path(args.bag).name}: thrust "
                f"constants x {cal.scale:.4f}\n# ({', '.join(changed)})\n")
        Path(args.out).write_text(head + yaml.safe_dump(new, sort_keys=False))
        print(f"wrote {args.out}: {len(changed)} constants x {cal.scale:.4f}")
    return 0


def add_calibrate_parser(sub: Any) -> None:
    from quadnn_tools.bag_cli import BAG_HELP, add_topic_options

    c = sub.add_parser("calibrate", help="thrust per command unit from a flight's hovers")
    c.add_argument("bag", type=Path, help=BAG_HELP)
    c.add_argument("--profile", type=Path, required=True,
                   help="params/vehicles/NAME.yaml the flight was flown with")
    c.add_argument("--out", type=Path, default=None,
                   help="write the corrected profile here")
    c.add_argument("--json", type=Path, default=None,
                   help="also write the result here (scale, windows, masses)")
    c.add_argument("--max-speed", type=float, default=HoverCriteria.max_speed,
                   metavar="M_S", help="hover: largest speed, m/s")
    c.add_argument("--min-duration", type=float, default=HoverCriteria.min_duration,
                   metavar="S", help="hover: shortest window, s")
    c.add_argument("--min-height", type=float, default=HoverCriteria.min_height,
                   metavar="M", help="hover: lowest height above the floor, m (ground effect)")
    add_topic_options(c)
    c.set_defaults(func=cmd_calibrate)
