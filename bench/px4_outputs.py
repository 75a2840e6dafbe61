"""PX4 outputs: each against the wrench path over the ROS closed loop, and where
thrust-and-torque mode flies.

1. ``--closed-loop``: flies each PX4 output's profile twice through the three processes
   (``python -m quadnn_ros.closed_loop --profile P --output O``): once with the wrench output,
   once with the PX4 output against the sim's PX4 test double; prints both steady-state errors.
2. Always: the law-damping setting of ``px4_thrust_torque`` (100 Hz, ``gains.damping:
   controller``, ``K_d x 0.5``, no board loop) on the x500 airframe (25 ms motor lag) and with
   its lag set to 0, in the core simulator (``quadnn sim --profile`` on a modified copy of
   params/vehicles/x500.yaml written to a temporary folder).

Run: ``.venv/bin/python bench/px4_outputs.py [--closed-loop] [--duration 60]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

import yaml

from msg_bridge.interfaces import CONTROLLER_NODE, SIM_NODE, params_key
from quadnn_tools.cli import main as quadnn

REPO = Path(__file__).resolve().parents[1]
VEHICLES = REPO / "params" / "vehicles"
PAIRS = (("x500", "px4_rates"), ("blade_px4_thrust_torque", "px4_thrust_torque"))


def law_damping_x500(out: Path, motor_lag: float | None) -> Path:
    """x500.yaml with px4_thrust_torque's setting (and ``motor_lag`` s if given)."""
    doc: dict[str, Any] = yaml.safe_load((VEHICLES / "x500.yaml").read_text())
    c = doc[params_key(CONTROLLER_NODE)]["ros__parameters"]
    s = doc[params_key(SIM_NODE)]["ros__parameters"]
    c["control_rate"] = s["sim"]["control_rate"] = 100.0
    c["gains"]["damping"] = c["gnn"]["gains"]["damping"] = "controller"
    c["gains"]["K_d"] = [0.5 * k for k in c["gains"]["K_d"]]
    s["airframe"]["board"]["enabled"] = False
    if motor_lag is not None:
        s["airframe"]["rotors"]["time_constant"] = motor_lag
    out.write_text(yaml.safe_dump(doc, sort_keys=False))
    return out


def core_error(profile: Path, duration: float, tmp: Path) -> str:
    js = tmp / f"{profile.stem}.json"
    quadnn(["sim", "--profile", str(profile), "--duration", str(duration), "--json", str(js),
            "--quiet"])
    m = json.loads(js.read_text())
    return "diverged" if m["diverged"] else f"{100 * m['ss_mean_err_m']:.2f} cm"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--closed-loop", action="store_true")
    p.add_argument("--duration", type=float, default=60.0)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        if args.closed_loop:
            from quadnn_ros.closed_loop import run_closed_loop

            for name, output in PAIRS:
                prof = VEHICLES / f"{name}.yaml"
                errs = {o: run_closed_loop("", tmp / f"{name}_{o}", profile=prof, output=o,
                                           duration=args.duration)["ss_mean_err_m"]
                        for o in ("wrench", output)}
                a, b = errs[output], errs["wrench"]
                print(f"{name}: {output} {100 * a:.3f} cm, wrench {100 * b:.3f} cm "
                      f"({100 * (a - b) / b:+.2f} %)")
        for lag in (None, 0.0):
            prof = law_damping_x500(tmp / f"x500_law_damping_{lag}.yaml", lag)
            what = "x500's 25 ms motor lag" if lag is None else "motor lag 0"
            print(f"x500, 100 Hz, damping in the law, K_d x 0.5, {what}: "
                  f"{core_error(prof, args.duration, tmp)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
