"""Real-time mode: command latency and 45 Hz timer jitter of the controller node over DDS.

Starts ``.venv/bin/controller`` (wall clock, hover reference) as a separate process on an
isolated domain, feeds it 100 Hz poses of a vehicle hovering at the reference, and measures for
every command:

- tick -> arrival: wrench header stamp (the node clock at the tick, wall time here) to its
  arrival here: the law, the guards and the wrench transport;
- pose age at the tick: from the publish of the newest pose before the tick to the tick (the
  timer phase against the 100 Hz stream, 0-10 ms by construction, plus pose transport);
  pose-in -> wrench-out is the sum of the two (both DDS hops and this process's executor
  included); the node's status also reports the part inside the node (from taking the newest
  pose a command used to the return of its publish), printed below it;
- timer jitter: deviation of consecutive wrench stamps from 1/45 s.

Both schedules of the node (``trigger``) are measured, one after the other in one run:
``timer`` (compute at the 45 Hz timer tick with the newest pose: the pose waits for the tick)
and ``pose`` (when a tick is due, compute on the next pose: the command follows its pose by the
compute and transport time; the command period then jitters by up to one frame period).

Run: ``.venv/bin/python bench/bench_realtime_latency.py [--seconds 30] [--trigger timer|pose]``;
prints median / p99 and the load average.
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--trigger", choices=("timer", "pose", "both"), default="both")
    args = ap.parse_args()
    print(f"load average: {os.getloadavg()[0]:.2f} (1 min), {os.cpu_count()} cores")
    for trigger in (("timer", "pose") if args.trigger == "both" else (args.trigger,)):
        print(f"-- trigger: {trigger}")
        measure(trigger, args.seconds)


def measure(trigger: str, seconds: float) -> None:
    domain = str(random.randint(100, 200))
    os.environ["ROS_DOMAIN_ID"] = domain
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped, WrenchStamped
    from rclpy.executors import SingleThreadedExecutor

    from msg_bridge.interfaces import POSE, STATUS, WRENCH
    from msg_bridge.messages import pose_to_msg, time_of
    from quadnn_ros.qos import profile

    repo = Path(__file__).resolve().parents[1]
    exe = Path(sys.executable).parent / "controller"
    node_proc = subprocess.Popen(
        [str(exe), "--ros-args", "--params-file", str(repo / "params" / "controller.yaml"),
         "-p", "reference.type:=hover", "-p", "reference.position:=[0.0, 0.0, -1.0]",
         "-p", f"trigger:={trigger}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    rclpy.init()
    node = rclpy.create_node("latency_bench")
    pub = node.create_publisher(PoseStamped, POSE.name, profile(POSE))
    pose_pub_times: list[tuple[float, float]] = []  # (stamp, wall publish time)
    arrivals: list[tuple[float, float]] = []  # (wrench stamp, wall arrival)
    lock = threading.Lock()

    def on_wrench(msg: WrenchStamped) -> None:
        with lock:
            arrivals.append((time_of(msg.header.stamp), time.time()))

    node.create_subscription(WrenchStamped, WRENCH.name, on_wrench, profile(WRENCH, depth=10))
    in_node: list[tuple[float, float]] = []  # the node's own (median, p99) over each 1 s

    def on_status(msg: DiagnosticArray) -> None:
        kv = {v.key: v.value for v in msg.status[0].values} if msg.status else {}
        try:
            med, p99 = float(kv["pose_to_command_median_s"]), float(kv["pose_to_command_p99_s"])
        except (KeyError, ValueError):
            return
        if np.isfinite(med) and np.isfinite(p99):
            with lock:
                in_node.append((med, p99))

    node.create_subscription(DiagnosticArray, STATUS.name, on_status, profile(STATUS))
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    spin = threading.Thread(target=ex.spin, daemon=True)
    spin.start()
    try:
        deadline = time.monotonic() + 20.0
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        p, R = np.array([0.0, 0.0, -1.005]), np.eye(3)
        t_end = time.monotonic() + seconds + 2.0
        nxt = time.monotonic()
        while time.monotonic() < t_end:
            now = time.time()
            pub.publish(pose_to_msg(now, p, R))
            with lock:
                pose_pub_times.append((now, time.time()))
            nxt += 0.01
            time.sleep(max(0.0, nxt - time.monotonic()))
    finally:
        os.killpg(node_proc.pid, signal.SIGINT)
        node_proc.wait(timeout=10)
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    with lock:
        arr = [a for a in arrivals if a[0] > arrivals[0][0] + 2.0] if arrivals else []
        poses = np.array(pose_pub_times)
    if len(arr) < 10:
        print("too few commands received", len(arr))
        return
    stamps = np.array([a[0] for a in arr])
    recv = np.array([a[1] for a in arr])
    tick_to_arrival = (recv - stamps) * 1e3
    # newest pose published before the tick: the tick cannot have used a later one
    idx = np.searchsorted(poses[:, 1], stamps) - 1
    pose_age = (stamps - poses[idx, 1]) * 1e3
    pose_to_out = (recv - poses[idx, 1]) * 1e3
    jitter = (np.diff(stamps) - 1.0 / 45.0) * 1e3
    rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])

    def q(x: np.ndarray) -> str:
        return f"median {np.median(x):.3f} ms, p99 {np.percentile(x, 99):.3f} ms"

    print(f"commands: {len(stamps)} at {rate:.2f} Hz (stamps)")
    print(f"tick -> wrench arrival: {q(tick_to_arrival)}")
    print(f"pose age at the tick: {q(pose_age)}")
    print(f"pose-in -> wrench-out: {q(pose_to_out)}")
    with lock:
        own = np.array(in_node[4:]) * 1e3  # skip the start-up seconds
    if len(own):
        print(f"  of which inside the node (pose taken -> wrench publish returned, node "
              f"status): median of 1 s medians {np.median(own[:, 0]):.3f} ms, largest 1 s p99 "
              f"{own[:, 1].max():.3f} ms")
    print(f"commands computed > 3 ms after their newest pose: {np.mean(pose_age > 3.0):.1%}")
    jit = np.abs(jitter)
    print(f"45 Hz timer jitter |dt - 1/45|: {q(jit)}, max {jit.max():.3f} ms")


if __name__ == "__main__":
    main()
