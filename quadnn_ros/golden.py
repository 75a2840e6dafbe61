"""Regenerate the golden bags of ``test/data/``: one real closed-loop flight per controller.

``make golden`` (``python -m quadnn_ros.golden [--out test/data] [--duration 10]``) flies
``clelia_mass`` (seed 0, lockstep) through the three ROS nodes with each controller (``nn``,
``nn_off``, ``ia``, ``gnn``), copies each recorded ``flight.mcap`` to
``OUT/golden_<controller>.mcap`` and checks it with ``quadnn replay --check`` before keeping
it. Regenerate them when a controller's behaviour changes on purpose, and say why in the commit;
CI replays every golden bag against the current code (``test/test_bags.py``).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

from quadnn_core.controllers.registry import CONTROLLERS

GOLDEN_SCENARIO = "clelia_mass"
GOLDEN_DURATION = 10.0
MAX_BYTES = 2_000_000


def golden_path(out: Path, controller: str) -> Path:
    return out / f"golden_{controller}.mcap"


def regenerate(out: Path, *, duration: float = GOLDEN_DURATION,
               controllers: tuple[str, ...] = CONTROLLERS) -> list[Path]:
    """Fly, check and copy one golden bag per controller; returns the files written."""
    from quadnn_ros.closed_loop import run_closed_loop
    from quadnn_tools.replay import check_bag

    out.mkdir(parents=True, exist_ok=True)
    written = []
    for ctrl in controllers:
        with tempfile.TemporaryDirectory(prefix=f"golden_{ctrl}_") as tmp:
            m = run_closed_loop(GOLDEN_SCENARIO, tmp, duration=duration, seed=0, controller=ctrl)
            bag = Path(tmp) / "flight.mcap"
            report = check_bag(bag)
            if not report.ok:
                raise RuntimeError(f"{ctrl}: the fresh bag fails its own check:\n{report.text()}")
            size = bag.stat().st_size
            if size > MAX_BYTES:
                raise RuntimeError(f"{ctrl}: {size} bytes > {MAX_BYTES}: shorten --duration")
            dst = golden_path(out, ctrl)
            shutil.copyfile(bag, dst)
            written.append(dst)
            print(f"{dst}: {size} bytes, {report.compared} commands, status {m['status']}, "
                  f"mean error {100 * m['mean_err_m']:.2f} cm")
    return written


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m quadnn_ros.golden", description=__doc__)
    ap.add_argument("--out", type=Path, default=Path("test/data"))
    ap.add_argument("--duration", type=float, default=GOLDEN_DURATION)
    ap.add_argument("--controllers", nargs="+", choices=CONTROLLERS, default=list(CONTROLLERS))
    args = ap.parse_args(argv)
    regenerate(args.out, duration=args.duration, controllers=tuple(args.controllers))
    return 0


if __name__ == "__main__":
    sys.exit(main())
