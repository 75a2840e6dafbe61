"""Each vehicle profile's mission in simulation (README, "Vehicle profiles"): mean error per
flight phase for each controller.

    .venv/bin/python bench/profile_missions.py --controllers nn ia

Flies ``quadnn sim --profile params/vehicles/NAME.yaml --mission params/missions/clelia.yaml``
(from the floor: arm, take off to 1 m, the profile's reference for 30 s, land, disarm; seed 0,
the profile's mocap path) for ``--duration`` s and prints a markdown table of the per-phase mean
errors (``metrics.json``'s ``phases``) and whether the mission ended disarmed on the floor.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PHASES = ("takeoff", "hover", "track", "land")


def fly(profile: Path, controller: str, duration: float) -> dict:
    from quadnn_tools.cli import main

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "m.json"
        with contextlib.redirect_stdout(io.StringIO()):  # the per-phase lines of each run
            main(["sim", "--profile", str(profile), "--controller", controller, "--quiet",
                  "--mission", str(ROOT / "params/missions/clelia.yaml"),
                  "--duration", str(duration), "--json", str(out)])
        return json.loads(out.read_text())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--controllers", nargs="+", default=["nn", "ia"])
    ap.add_argument("--duration", type=float, default=80.0)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    profiles = sorted((ROOT / "params/vehicles").glob("*.yaml"))
    jobs = [(p, c) for p in profiles for c in args.controllers]
    with ProcessPoolExecutor(args.workers) as ex:
        results = list(ex.map(fly, *zip(*jobs, strict=True), [args.duration] * len(jobs)))
    print("| profile | controller | " + " | ".join(PHASES) + " | mission |")
    print("|---|---|" + "---|" * len(PHASES) + "---|")
    for (p, c), m in zip(jobs, results, strict=True):
        cells = [f"{100 * m['phases'][ph]['mean_err_m']:.2f} cm" if ph in m["phases"] else "-"
                 for ph in PHASES]
        mission = m["mission"]
        end = "done" if mission["done"] else f"not done ({mission['failed'] or 'time'})"
        print(f"| `{p.stem}` | {c} | " + " | ".join(cells) + f" | {end} |")


if __name__ == "__main__":
    main()
