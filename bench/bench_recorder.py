"""Recorder throughput: messages per second written without a drop, and bytes per minute.

Starts ``.venv/bin/recorder`` (the installed console script) on an isolated domain and publishes
the closed loop's topic mix at ``k`` times its rates for ``--seconds`` of wall time each:
``/mocap/pose`` 100 Hz, ``/clock`` 140 Hz (a clock per frame and per tick), ``/cmd/wrench``,
``/quadnn/reference``, ``/quadnn/disturbance_estimate``, ``/quadnn/tick``, ``/sim/ground_truth``
and ``/sim/disturbance`` at 45 Hz, ``/quadnn/status`` at 2 Hz (about 560 messages/s at k = 1).
Every message is a real one of its type (sizes as in flight). After SIGINT the bag is read back
(:mod:`msg_bridge.bag`) and its message count per topic compared with what was published: a
drop is a message published (reliable topics) or sent (best-effort) that is not in the file.
Each topic is published with its QoS from :mod:`msg_bridge.interfaces` (keep-last 1000).
Bytes per minute are the file size over the recorded span at k = 1.

Also measured: how far the file on disk is behind, polled every 0.25 s during the run (the newest
``log_time`` in a complete chunk against the last publish; the recorder stamps on the system
clock here). ``--recorder`` runs another version (``git show REV:quadnn_ros/nodes/recorder.py``).

Run: ``.venv/bin/python bench/bench_recorder.py [--seconds 10] [--factors 1 5 20 50]``.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import shlex
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from msg_bridge import interfaces as ifc

RATES = {ifc.POSE: 100.0, ifc.CLOCK: 140.0, ifc.WRENCH: 45.0, ifc.REFERENCE: 45.0,
         ifc.DISTURBANCE_ESTIMATE: 45.0, ifc.TICK: 45.0, ifc.GROUND_TRUTH: 45.0,
         ifc.DISTURBANCE: 45.0, ifc.STATUS: 2.0}


def messages() -> dict[ifc.Topic, object]:
    import numpy as np
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import TimeReference

    from msg_bridge.messages import odometry_to_msg, pose_to_msg, vector_to_msg, wrench_to_msg
    from quadnn_core.types import Command, VehicleState

    x = VehicleState(np.array([0.1, 0.2, -1.0]), np.zeros(3), np.eye(3), np.zeros(3))
    status = DiagnosticArray(status=[DiagnosticStatus(
        name=ifc.CONTROLLER_NODE, message="flying",
        values=[KeyValue(key=f"key.{i:02d}", value="0.123456") for i in range(45)])])
    return {
        ifc.POSE: pose_to_msg(1.0, x.p, x.R),
        ifc.CLOCK: Clock(),
        ifc.WRENCH: wrench_to_msg(1.0, Command(2.4, np.array([0.01, -0.02, 0.0]))),
        ifc.REFERENCE: pose_to_msg(1.0, x.p, x.R),
        ifc.DISTURBANCE_ESTIMATE: vector_to_msg(1.0, np.array([0.1, 0.2, 0.3])),
        ifc.TICK: TimeReference(source=ifc.CONTROLLER_NODE),
        ifc.GROUND_TRUTH: odometry_to_msg(1.0, x),
        ifc.DISTURBANCE: vector_to_msg(1.0, np.array([0.1, 0.2, 0.3])),
        ifc.STATUS: status,
    }


PROBE_PERIOD = 0.25  # s, wall


def disk_lag(bag: Path, last_published: float) -> float:
    """Wall s between the last publish (system clock) and the newest message in a complete
    chunk on disk (chunk headers only, nothing decompressed; the recorder stamps ``log_time`` on
    the system clock here). A stalled publisher does not count as a recorder behind."""
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    newest = None
    try:
        with bag.open("rb") as f:
            for rec in StreamReader(f, emit_chunks=True).records:
                if isinstance(rec, Chunk):
                    newest = max(newest or 0, rec.message_end_time)
    except Exception:  # the open chunk's tail: mcap's errors, a short read
        pass
    return math.nan if newest is None else max(0.0, last_published - newest * 1e-9)


def run(k: float, seconds: float, out: Path, recorder: list[str]) -> dict[str, Any]:
    import rclpy

    from msg_bridge.bag import open_bag
    from quadnn_ros.qos import profile

    domain = random.randint(201, 232)  # above the tests' 100-200: a suite may run beside
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    rec = subprocess.Popen([*recorder, "--ros-args", "-p", f"output:={out}",
                            "-p", "parameters_of:=['']"],
                           env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("recorder_bench", context=ctx)
    msgs = messages()
    pubs = {t: node.create_publisher(type(m), t.name, profile(t, depth=1000))
            for t, m in msgs.items()}
    deadline = time.monotonic() + 20.0
    while not all(p.get_subscription_count() for p in pubs.values()):
        if time.monotonic() > deadline:
            raise SystemExit("the recorder did not subscribe to every topic within 20 s")
        time.sleep(0.02)
    time.sleep(0.5)
    sent = dict.fromkeys(msgs, 0)
    period = {t: 1.0 / (r * k) for t, r in RATES.items()}
    due = {t: time.monotonic() for t in msgs}
    t0 = time.monotonic()
    t_end = t0 + seconds
    lags: list[float] = []
    last_published = time.time()
    next_probe = t0 + 1.0
    while (now := time.monotonic()) < t_end:
        for t in msgs:
            while due[t] <= now:
                pubs[t].publish(msgs[t])
                last_published = time.time()
                sent[t] += 1
                due[t] += period[t]
        if now >= next_probe:
            lags.append(disk_lag(out, last_published))
            next_probe = now + PROBE_PERIOD
        time.sleep(max(0.0, min(min(due.values()), next_probe) - time.monotonic()))
    wall = time.monotonic() - t0
    time.sleep(1.0)
    rec.send_signal(signal.SIGINT)
    rec.wait(timeout=30)
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    # the recorder records the names as resolved in its namespace (the root here)
    counts = open_bag(out).counts()
    got = {t.name: counts.get(t.name if t.name.startswith("/") else f"/{t.name}", 0)
           for t in msgs}
    total_sent = sum(sent.values())
    total_got = sum(got.values())
    lost = {t.name: n - got[t.name] for t, n in sent.items() if n != got[t.name]}
    return {"k": k, "lost": lost, "sent_per_s": total_sent / wall, "recorded": total_got,
            "sent": total_sent,
            "dropped": total_sent - total_got, "bytes": out.stat().st_size, "wall": wall,
            "lag_max": max(lags, default=math.nan),
            "lag_median": statistics.median(lags) if lags else math.nan}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--factors", type=float, nargs="+", default=[1.0, 5.0, 20.0, 50.0])
    ap.add_argument("--recorder", default=str(Path(sys.executable).parent / "recorder"),
                    help="the recorder command (e.g. '.venv/bin/python OLD/recorder.py' to "
                         "measure another version)")
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f}, {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        for k in args.factors:
            r = run(k, args.seconds, Path(tmp) / f"k{k:g}.mcap", shlex.split(args.recorder))
            mb_min = r["bytes"] / r["wall"] * 60 / 1e6
            print(f"x{k:g}: {r['sent_per_s']:.0f} msg/s published for {r['wall']:.1f} s, "
                  f"{r['recorded']}/{r['sent']} recorded ({r['dropped']} dropped), "
                  f"{mb_min:.2f} MB per minute; on disk behind by median "
                  f"{r['lag_median']:.2f} s, at most {r['lag_max']:.2f} s"
                  + (f"; lost per topic {r['lost']}" if r["lost"] else ""))


if __name__ == "__main__":
    main()
