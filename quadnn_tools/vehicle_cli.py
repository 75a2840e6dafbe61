"""``quadnn vehicle px4-params|crazyflie-params PROFILE``: the flight stack's parameters a user
loads so that its rate loop applies the board damping the simulator models (docs/vehicles.md).

Both make the board's rate loop P only (I, D, feed-forward zero) with gain ``D`` per axis:
roll and pitch ``D = [j1 K_d[1], j2 K_d[0]] / |delta|`` (``airframe.board.rate_damping``), yaw
``k_gamma j3`` (the law's own yaw damping, carried by the board with the setpoint
``Omega_hat_z + tau_z / K_z``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from msg_bridge.interfaces import CONTROLLER_NODE
from quadnn_core.config import ConfigError
from quadnn_core.controllers.registry import controller_config
from quadnn_core.vehicles import Px4Allocation, VehicleParams
from quadnn_core.vehicles import crazyflie as cf
from quadnn_core.vehicles.px4 import rate_gains
from quadnn_tools.params_files import load_params_file, load_vehicle

#: MAVLink MAV_PARAM_TYPE of a QGroundControl .params row.
REAL32, INT32 = 9, 6
#: PX4 waits this long without OffboardControlMode before its offboard-loss action, s.
OFFBOARD_LOSS_TIMEOUT = 0.5


def board_damping(profile: Path) -> np.ndarray:
    """Damping (3,) N m s/rad for the rate loop: roll, pitch from the law; yaw k_gamma j3."""
    block = load_params_file(profile, CONTROLLER_NODE)
    cfg = controller_config("nn", block, source=str(profile))
    m = cfg.model
    if cfg.gains.damping != "onboard":
        raise ConfigError(str(profile), "gains.damping",
                          f"'{cfg.gains.damping}': body-rate mode needs 'onboard' (the board "
                          "applies the damping)")
    rp = cfg.gains.board_damping(m)
    return np.array([rp[0], rp[1], cfg.gains.k_gamma * m.inertia[2]])


def _vehicle(profile: Path, stack: str) -> VehicleParams:
    v = load_vehicle(profile)
    if v.stack != stack:
        raise ConfigError(str(profile), "stack", f"'{v.stack}', expected '{stack}'")
    return v


def px4_params(profile: Path) -> list[tuple[str, float | int, int]]:
    """(name, value, MAV_PARAM_TYPE) rows of the PX4 parameters for body-rate offboard."""
    v = _vehicle(profile, "px4")
    alloc = Px4Allocation.from_params(v.px4)
    try:
        gains = rate_gains(board_damping(profile), alloc)
    except ValueError as exc:
        raise ConfigError(str(profile), "gains", str(exc)) from None
    rows: list[tuple[str, float | int, int]] = []
    for axis, (k, p) in gains.items():
        rows += [(f"MC_{axis}RATE_K", k, REAL32), (f"MC_{axis}RATE_P", p, REAL32),
                 (f"MC_{axis}RATE_I", 0.0, REAL32), (f"MC_{axis}RATE_D", 0.0, REAL32),
                 (f"MC_{axis}RATE_FF", 0.0, REAL32)]
    rows += [("CA_AIRFRAME", 0, INT32), ("CA_ROTOR_COUNT", len(v.px4.ct), INT32)]
    for i in range(len(v.px4.ct)):
        rows += [(f"CA_ROTOR{i}_PX", v.px4.rotor_px[i], REAL32),
                 (f"CA_ROTOR{i}_PY", v.px4.rotor_py[i], REAL32),
                 (f"CA_ROTOR{i}_PZ", v.px4.rotor_pz[i], REAL32),
                 (f"CA_ROTOR{i}_CT", v.px4.ct[i], REAL32),
                 (f"CA_ROTOR{i}_KM", v.px4.km[i], REAL32)]
    rows += [("THR_MDL_FAC", v.px4.thr_mdl_fac, REAL32),
             ("COM_OF_LOSS_T", OFFBOARD_LOSS_TIMEOUT, REAL32)]
    return rows


def format_px4(rows: list[tuple[str, float | int, int]], profile: Path) -> str:
    """QGroundControl's .params text (tab separated: vehicle, component, name, value, type)."""
    head = ["# Onboard parameters for Vehicle 1", "#", "# Stack: PX4 Pro",
            f"# quadnn vehicle px4-params {profile.name}: P-only rate loop with the board damping",
            "#", "# Vehicle-Id Component-Id Name Value Type"]
    body = [f"1\t1\t{n}\t{value:.18f}\t{t}" if t == REAL32 else f"1\t1\t{n}\t{int(value)}\t{t}"
            for n, value, t in rows]
    return "\n".join(head + body) + "\n"


def crazyflie_params(profile: Path) -> list[tuple[str, float | int]]:
    """(cflib name, value) of the Crazyflie firmware parameters for rate mode."""
    v = _vehicle(profile, "crazyflie")
    kp = cf.rate_kp(board_damping(profile), v.crazyflie)
    rows: list[tuple[str, float | int]] = [("stabilizer.controller", 1),  # PID
                                           ("flightmode.stabModeRoll", 0),  # 0 = rate
                                           ("flightmode.stabModePitch", 0),
                                           ("flightmode.stabModeYaw", 0)]
    for axis, k in zip(("roll", "pitch", "yaw"), kp, strict=True):
        rows += [(f"pid_rate.{axis}_kp", float(k)), (f"pid_rate.{axis}_ki", 0.0),
                 (f"pid_rate.{axis}_kd", 0.0), (f"pid_rate.{axis}_kff", 0.0)]
    return rows


def format_crazyflie(rows: list[tuple[str, float | int]], profile: Path) -> str:
    head = f"# quadnn vehicle crazyflie-params {profile.name}: cflib param name, value\n"
    return head + "".join(f"{n} {v:.9g}\n" if isinstance(v, float) else f"{n} {v}\n"
                          for n, v in rows)


def cmd_vehicle(args: argparse.Namespace) -> int:
    profile = Path(args.profile)
    text = (format_px4(px4_params(profile), profile) if args.which == "px4-params"
            else format_crazyflie(crazyflie_params(profile), profile))
    if args.out:
        Path(args.out).write_text(text)
    else:
        sys.stdout.write(text)
    return 0


def add_vehicle_parser(sub: Any) -> None:
    v = sub.add_parser("vehicle", help="flight-stack parameters of a vehicle profile")
    vs = v.add_subparsers(dest="which", required=True)
    for name, helptext in (("px4-params", "PX4 .params file (QGroundControl format)"),
                           ("crazyflie-params", "Crazyflie firmware params (cflib names)")):
        p = vs.add_parser(name, help=helptext)
        p.add_argument("profile", help="params/vehicles/NAME.yaml")
        p.add_argument("--out", help="write here (default stdout)")
        p.set_defaults(func=cmd_vehicle)
