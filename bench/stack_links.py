"""Each profile's flight on the wrench path and through its stack output and test double.

``mavlink_rates`` (x500, pymavlink over UDP loopback to the MAVLink autopilot double) and
``crazyflie_rates`` (crazyflie21, cflib's UDP link driver to the Crazyflie firmware double),
each against the same flight on the wrench path: mean position error, the ratio, and the
datagrams the double took. Exit 1 if a ratio is above 1.10 (the tests' bound).

Run: ``.venv/bin/python bench/stack_links.py [--duration 20] [--seed 0]``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from quadnn_core.vehicles import Px4Allocation
from quadnn_ros.outputs.crazyflie_link import CrazyflieRatesLink
from quadnn_ros.outputs.mavlink_link import MavlinkRatesLink
from quadnn_ros.stack_doubles.loop import DoubleLoop, crazyflie_double, fly_profile, mavlink_double
from quadnn_tools import vehicle_cli
from quadnn_tools.params_files import load_vehicle

VEHICLES = Path(__file__).resolve().parents[1] / "params" / "vehicles"


def mean_error(log: object) -> float:
    return float(np.linalg.norm(log.p - log.p_d, axis=1).mean())  # type: ignore[attr-defined]


def mavlink(duration: float, seed: int) -> tuple[float, int]:
    profile = VEHICLES / "x500.yaml"
    alloc = Px4Allocation.from_params(load_vehicle(profile).px4)
    double = mavlink_double(profile, "udpin:127.0.0.1:0", armed=True, offboard=True)
    gain = double.gain
    host, port = double.address
    link = MavlinkRatesLink(f"udpout:{host}:{port}", vehicle_cli.board_damping(profile),
                            alloc.thrust_per_unit)
    try:
        log = fly_profile(profile, link=DoubleLoop(link.send, double), gain=gain,
                          duration=duration, seed=seed)
        return mean_error(log), double.setpoints
    finally:
        link.close()
        double.close()


def crazyflie(duration: float, seed: int) -> tuple[float, int]:
    profile = VEHICLES / "crazyflie21.yaml"
    v = load_vehicle(profile)
    double = crazyflie_double(profile, "127.0.0.1", 0, armed=True)
    host, port = double.address
    link = CrazyflieRatesLink(f"udp://{host}:{port}", vehicle_cli.board_damping(profile),
                              v.crazyflie)
    try:
        log = fly_profile(profile, link=DoubleLoop(link.send, double), gain=double.gain,
                          duration=duration, seed=seed)
        return mean_error(log), double.setpoints
    finally:
        link.close()
        double.close()


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    print("| profile | output | wrench path (m) | through the double (m) | ratio | setpoints |")
    print("|---|---|---|---|---|---|")
    worst = 0.0
    for name, output, run in (("x500", "mavlink_rates", mavlink),
                              ("crazyflie21", "crazyflie_rates", crazyflie)):
        ref = mean_error(fly_profile(VEHICLES / f"{name}.yaml", duration=args.duration,
                                     seed=args.seed))
        err, n = run(args.duration, args.seed)
        worst = max(worst, err / ref)
        print(f"| {name} | {output} | {ref:.4f} | {err:.4f} | {err / ref:.4f} | {n} |")
    return 0 if worst <= 1.10 else 1


if __name__ == "__main__":
    sys.exit(main())
