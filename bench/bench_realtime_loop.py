"""The realtime closed loop: three processes on the wall clock, against lockstep.

Flies ``clelia_mass`` through ``python -m quadnn_ros.closed_loop`` (controller, recorder, sim
as separate processes) once in lockstep, then ``--runs`` times with the sim in
``mode: realtime``, optionally with another process keeping one core busy (``--busy``: a
``while 1: pass`` loop) and optionally with the sim stalled once on purpose (``--stall AT:DUR``:
``stall.at``, ``stall.duration``). Prints, per run, the steady-state error (t >= ``--ss-start``)
against lockstep's, the sim's real-time factor, its lag behind the wall clock (largest, mean),
the behind-episodes it warned about and the command delay (sim s from a command's stamp to its
use). Exit 1 if a run diverged or missed 2x the lockstep error.

Run: ``.venv/bin/python bench/bench_realtime_loop.py --runs 5 --duration 30 --busy``.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from quadnn_ros.closed_loop import run_closed_loop


def fly(mode: str, out: Path, args: argparse.Namespace,
        sim_extra: dict[str, Any] | None = None) -> dict[str, Any]:
    m = run_closed_loop(args.scenario, out, duration=args.duration, ss_start=args.ss_start,
                        mode=mode, sim_extra=sim_extra)
    s = m["closed_loop"]["sim"]
    log = (out / "logs" / "sim.log").read_text(errors="replace")
    err = m["ss_mean_err_m"]
    return {"err_cm": math.inf if err is None else 100.0 * err, "status": m["status"],
            "rtf": s.get("real_time_factor"), "lag_max": s.get("lag_max_s"),
            "lag_mean": s.get("lag_mean_s"), "episodes": s.get("behind_episodes"),
            "warnings": log.count("behind real time by"),
            "delay_ms": 1e3 * s["command_delay_median_s"] if "command_delay_median_s" in s
            else None,
            "received": s.get("commands_received"), "behind": s.get("commands_received_behind")}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="clelia_mass")
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--duration", type=float, default=30.0)
    p.add_argument("--ss-start", type=float, default=20.0)
    p.add_argument("--busy", action="store_true", help="keep one core busy meanwhile")
    p.add_argument("--stall", default=None, metavar="AT:DUR",
                   help="also one realtime run with the sim paused DUR wall s at sim time AT")
    p.add_argument("--out", type=Path, default=None,
                   help="keep every run's folder (bag, logs, metrics) here")
    args = p.parse_args()
    busy = subprocess.Popen([sys.executable, "-c", "while 1: pass"]) if args.busy else None
    failed = False
    try:
        with tempfile.TemporaryDirectory() as scratch:
            tmp = str(args.out) if args.out is not None else scratch
            base = fly("lockstep", Path(tmp) / "lockstep", args)
            print(f"lockstep: {base['err_cm']:.2f} cm ({base['status']}), "
                  f"x{base['rtf']:.2f} real time", flush=True)
            runs = [("realtime", None)] * args.runs
            if args.stall:
                at, dur = (float(x) for x in args.stall.split(":"))
                runs.append(("realtime+stall", {"stall": {"at": at, "duration": dur}}))
            for i, (name, extra) in enumerate(runs):
                r = fly("realtime", Path(tmp) / f"rt{i}", args, extra)
                ok = r["status"] == "completed" and r["err_cm"] <= 2.0 * base["err_cm"]
                failed |= not ok
                print(f"{name} {i + 1}: {r['err_cm']:.2f} cm ({r['status']}, "
                      f"{r['err_cm'] / base['err_cm']:.2f}x lockstep), x{r['rtf']:.3f} real "
                      f"time, lag max {r['lag_max']:.3f} s mean {r['lag_mean']:.3f} s, "
                      f"{r['episodes']} episode(s) > max_lag ({r['warnings']} warning(s)), "
                      f"command delay median {r['delay_ms']:.1f} ms, {r['behind']} of "
                      f"{r['received']} commands taken while behind"
                      f"{'' if ok else '  <-- FAIL'}", flush=True)
    finally:
        if busy is not None:
            busy.kill()
            busy.wait()
    print(f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} "
          f"(busy core: {'yes' if args.busy else 'no'})")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
