"""Wall time of ``quadnn sweep --preset fig3`` (issue 6: 10 x 10 cells x 4 seeds x 60 s).

Runs the sweep into a fresh directory (``--out``, default a temporary one), then prints the
wall time, the CPU time of the sweep and its worker processes, the simulated seconds per wall
second, how many runs each engine flew, and the load average. The machine may be shared:
compare the CPU time as well.

Run: ``.venv/bin/python bench/bench_sweep.py [--workers 2] [--seeds 4] [--duration 60]``
(``--seeds`` / ``--duration`` below the preset's measure a fraction of the study). Any other
sweep: ``--scenario clelia_mass --controller nn --param gains.beta=0.3:0.7:5`` (``--param``
repeatable; without it the preset's h_p, h_v grid).
"""

from __future__ import annotations

import argparse
import csv
import multiprocessing
import resource
import shutil
import tempfile
import time
from pathlib import Path

from quadnn_tools.cli import main as quadnn


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--batch", type=int, default=100)
    ap.add_argument("--scenario", default=None, help="(the preset's: clelia_wind)")
    ap.add_argument("--controller", default=None, help="(the preset's: nn)")
    ap.add_argument("--param", action="append", default=[], help="as quadnn sweep --param")
    ap.add_argument("--out", default=None, help="sweep directory (deleted first)")
    a = ap.parse_args()
    out = Path(a.out or tempfile.mkdtemp(prefix="bench_sweep_"))
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    extra = [x for p in a.param for x in ("--param", p)]
    for flag, v in (("--scenario", a.scenario), ("--controller", a.controller)):
        if v is not None:
            extra += [flag, v]
    load0 = Path("/proc/loadavg").read_text().split()[:3]
    code = quadnn(["sweep", "--preset", "fig3", "--out", str(out), "--workers", str(a.workers),
                   "--seeds", str(a.seeds), "--duration", str(a.duration),
                   "--batch", str(a.batch), "--quiet", *extra])
    wall = time.perf_counter() - t0
    deadline = time.monotonic() + 30.0  # reap the pool's workers: their CPU time counts
    while multiprocessing.active_children() and time.monotonic() < deadline:
        time.sleep(0.05)
    ru_s, ru_c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(
        resource.RUSAGE_CHILDREN)
    cpu = ru_s.ru_utime + ru_s.ru_stime + ru_c.ru_utime + ru_c.ru_stime
    with open(out / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    flown = sum(float(r["duration_s"] or 0.0) for r in rows)
    engines = {e: sum(r["engine"] == e for r in rows) for e in ("batch", "sequential")}
    load1 = Path("/proc/loadavg").read_text().split()[:3]
    print(f"exit {code}; {len(rows)} runs ({engines['batch']} batched, "
          f"{engines['sequential']} sequential), {flown:.0f} simulated s in {wall:.1f} s wall "
          f"({flown / wall:.0f} sim s / wall s), {cpu:.1f} s CPU; load average "
          f"{' '.join(load0)} before, {' '.join(load1)} after; {out}")


if __name__ == "__main__":
    main()
