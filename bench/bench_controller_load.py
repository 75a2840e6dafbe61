"""Load benchmark of the controller node: a 1 kHz pose flood plus 10,000-pose bursts.

Starts ``.venv/bin/controller`` on the shipped ``params/controller.yaml`` in its own process
(random ``ROS_DOMAIN_ID`` in 100-200, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``), a flooder in
a second process (``PoseStamped`` at ``--rate`` Hz on the wall clock, stamped with it, and every
``--burst-every`` s a burst of ``--burst`` poses published back to back), and measures from this
process:

- the command rate: ``/cmd/wrench`` messages per second of their stamps (the node's clock) and
  of their arrival, overall and per ``--window`` s, and the largest gap between stamps;
- the node's resident memory, ``VmRSS`` of ``/proc/PID/status`` once a second;
- the node's own status at the end (mocap rate, loop period, compute time).

Run: ``.venv/bin/python bench/bench_controller_load.py [--duration 60] [--json FILE]``.
Pass/fail: command rate 45 +- 1 Hz in every window, RSS growth over the flood below ``--rss-tol``
(MB). Exit code 0 if both hold, 1 if not, 2 if the node never commanded.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import random
import shlex
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
CONTROLLER_EXE = Path(sys.executable).parent / "controller"
RATE = 45.0


def ros_env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    return env


def cpu_s(pid: int) -> float:
    """User + system CPU time of ``pid`` so far, s (``/proc/PID/stat``)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


# -- the flooder (child process) --------------------------------------------------------------
def flood_main(args: argparse.Namespace) -> int:
    """Publish level hover poses at ``args.rate`` Hz for ``args.duration`` s plus bursts."""
    import rclpy
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import PoseStamped

    from msg_bridge.interfaces import POSE
    from quadnn_ros.qos import profile

    rclpy.init()
    node = rclpy.create_node("load_flooder")
    pub = node.create_publisher(PoseStamped, POSE.name, profile(POSE))
    clock = node.get_clock()
    msg = PoseStamped()
    msg.header.frame_id = "world"
    msg.pose.position.z = 1.0
    msg.pose.orientation.w = 1.0

    gap = {"last": None, "max": 0}  # the largest interval between two sends, ns

    def send() -> None:
        t = clock.now().nanoseconds
        msg.header.stamp = Time(sec=t // 1_000_000_000, nanosec=t % 1_000_000_000)
        pub.publish(msg)
        if gap["last"] is not None:
            gap["max"] = max(gap["max"], t - gap["last"])
        gap["last"] = t

    deadline = time.monotonic() + 10.0
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.01)
    sent, bursts, burst_s, burst_at = 0, 0, [], []
    print("flooding", flush=True)  # the parent times its window from this line
    period = 1.0 / args.rate
    t0 = time.perf_counter()
    next_burst = args.burst_first
    k = 0
    try:
        while (now := time.perf_counter() - t0) < args.duration:
            if args.burst and now >= next_burst:
                b0 = time.perf_counter()
                for _ in range(args.burst):
                    send()
                burst_s.append(time.perf_counter() - b0)
                burst_at.append(round(b0 - t0, 3))
                sent += args.burst
                bursts += 1
                next_burst += args.burst_every
                k = int((time.perf_counter() - t0) / period)  # resume the stream's grid
            send()
            sent += 1
            k += 1
            delay = t0 + k * period - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
    except KeyboardInterrupt:  # the parent stops the warm-up stream this way
        pass
    finally:
        elapsed = time.perf_counter() - t0
        print(json.dumps({"sent": sent, "bursts": bursts, "elapsed_s": elapsed,
                          "stream_rate_hz": (sent - bursts * args.burst) / elapsed,
                          "burst_publish_s": burst_s, "burst_at_s": burst_at,
                          # a sender held up longer than failsafe.stale_timeout (0.1 s) is a
                          # real mocap outage for the node: its HOLD is then correct
                          "largest_send_gap_ms": gap["max"] * 1e-6}), flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


# -- the monitor (this process) ---------------------------------------------------------------
class Monitor:
    """Records wrench stamps and arrival times and the latest status, from its own thread."""

    def __init__(self) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from rclpy.executors import SingleThreadedExecutor

        from msg_bridge.interfaces import STATUS, WRENCH
        from quadnn_ros.qos import profile

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("load_monitor", context=self.context)
        self.lock = threading.Lock()
        self.wrench: list[tuple[float, float, float]] = []  # (arrival, stamp, T)
        self.status: dict[str, str] = {}
        self.node.create_subscription(WrenchStamped, WRENCH.name, self._on_wrench,
                                      profile(WRENCH, depth=50))
        self.node.create_subscription(DiagnosticArray, STATUS.name, self._on_status,
                                      profile(STATUS, depth=50))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:  # shut down under us
            pass

    def _on_wrench(self, msg: Any) -> None:
        st = msg.header.stamp
        with self.lock:
            self.wrench.append((time.monotonic(), st.sec + 1e-9 * st.nanosec, msg.wrench.force.z))

    def _on_status(self, msg: Any) -> None:
        with self.lock:
            self.status = {kv.key: kv.value for kv in msg.status[0].values}

    def commands(self) -> list[tuple[float, float, float]]:
        with self.lock:
            return list(self.wrench)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


def rates(cmds: list[tuple[float, float, float]], t0: float, t1: float,
          window: float) -> dict[str, Any]:
    """Command rates over [t0, t1) of arrival (wall) time, overall and per window."""
    sel = [c for c in cmds if t0 <= c[0] < t1]
    stamps = [c[1] for c in sel]
    arrivals = [c[0] for c in sel]
    out: dict[str, Any] = {
        "commands": len(sel),
        "rate_stamps_hz": (len(stamps) - 1) / (stamps[-1] - stamps[0]),
        "rate_arrivals_hz": (len(arrivals) - 1) / (arrivals[-1] - arrivals[0]),
        "max_stamp_gap_ms": 1e3 * max(b - a for a, b in itertools.pairwise(stamps)),
        "max_arrival_gap_ms": 1e3 * max(b - a for a, b in itertools.pairwise(arrivals)),
    }
    per = []
    w = t0
    while w + window <= t1 + 1e-9:
        st = [c[1] for c in sel if w <= c[0] < w + window]
        per.append((len(st) - 1) / (st[-1] - st[0]) if len(st) > 1 else 0.0)
        w += window
    out["window_rates_hz"] = per
    # where the loop was late: gaps over 1.5 periods, at their arrival time from t0
    out["late_ticks"] = [(round(a1 - t0, 3), round(1e3 * (s1 - s0), 1))
                         for (a0, s0, _), (a1, s1, _) in itertools.pairwise(sel)
                         if s1 - s0 > 1.5 / RATE]
    return out


def run(args: argparse.Namespace) -> int:
    domain = random.SystemRandom().randint(100, 200)
    env = ros_env(domain)
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    log = tempfile.NamedTemporaryFile("w", prefix="controller_load_", suffix=".log",
                                      delete=False)
    cmd = shlex.split(args.node_cmd) if args.node_cmd else [str(CONTROLLER_EXE)]
    node = subprocess.Popen([*cmd, "--ros-args", "--params-file", str(args.params)],
                            env=env, stdout=log, stderr=subprocess.STDOUT)
    mon = Monitor()
    flooder: subprocess.Popen[str] | None = None
    rss: list[tuple[float, int]] = []
    try:
        # warm up: a 100 Hz stream until the node commands, then 3 s of it (imports, caches)
        warm = subprocess.Popen(
            [sys.executable, __file__, "--flood-child", "--rate", "100", "--burst", "0",
             "--duration", "8"], env=env, stdout=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 20.0
        while not mon.commands():
            if time.monotonic() > deadline or node.poll() is not None:
                print("the node never commanded (see " + log.name + ")", file=sys.stderr)
                warm.kill()
                return 2
            time.sleep(0.05)
        time.sleep(3.0)
        flooder = subprocess.Popen(
            [sys.executable, __file__, "--flood-child", "--rate", str(args.rate), "--burst",
             str(args.burst), "--burst-every", str(args.burst_every), "--burst-first",
             str(args.burst_first), "--duration", str(args.duration)],
            env=env, stdout=subprocess.PIPE, text=True)
        if flooder.stdout is not None:
            flooder.stdout.readline()  # "flooding": discovery done, the stream has started
        warm.send_signal(signal.SIGINT)  # only now: a pause would set off the failsafe
        warm.wait()
        t_start = time.monotonic()
        cpu_start = cpu_s(node.pid)
        rss_start = rss_kb(node.pid)
        status: dict[str, str] = {}
        while flooder.poll() is None:
            kb = rss_kb(node.pid)
            if kb is not None:
                rss.append((time.monotonic() - t_start, kb))
            status = dict(mon.status) or status  # the last one seen during the flood
            time.sleep(1.0)
        t_end = time.monotonic()
        cpu_end = cpu_s(node.pid)
        lines = (flooder.stdout.read() if flooder.stdout else "").splitlines()
        flood = json.loads(lines[-1]) if lines else {}
        if node.poll() is not None:
            print(f"the node exited with {node.returncode} (see {log.name})", file=sys.stderr)
            return 1
    finally:
        if flooder is not None and flooder.poll() is None:
            flooder.kill()
        mon.close()
        if node.poll() is None:
            node.send_signal(signal.SIGINT)
            try:
                node.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                node.kill()
        log.close()
    r = rates(mon.commands(), t_start + 1.0, t_end - 0.5, args.window)
    kbs = [kb for _, kb in rss]
    half = len(kbs) // 2
    slope = statistics.linear_regression([t for t, _ in rss], kbs).slope * 60.0 / 1024.0
    result = {
        "flood": flood,
        **r,
        "rss_start_mb": (rss_start or kbs[0]) / 1024.0,
        "rss_end_mb": kbs[-1] / 1024.0,
        "rss_max_mb": max(kbs) / 1024.0,
        "rss_first_half_max_mb": max(kbs[:half]) / 1024.0,
        "rss_second_half_max_mb": max(kbs[half:]) / 1024.0,
        "rss_slope_mb_per_min": slope,
        "node_cpu_percent": 100.0 * (cpu_end - cpu_start) / (t_end - t_start),
        "node_status": {k: status.get(k) for k in (
            "mocap_rate_hz", "poses_accepted", "rejected.duplicate", "loop_period_mean_s",
            "loop_period_max_s", "compute_time_mean_s", "compute_time_max_s",
            "failsafe.mode", "failsafe.transitions", "failsafe.recent",
            "commands_published")},
        "rss_samples": rss,
    }
    ok_rate = all(abs(x - RATE) <= 1.0 for x in r["window_rates_hz"]) and abs(
        r["rate_stamps_hz"] - RATE) <= 1.0
    growth = result["rss_end_mb"] - result["rss_start_mb"]
    ok_rss = growth <= args.rss_tol
    publish_s = ", ".join(f"{b:.2f}" for b in flood.get("burst_publish_s", []))
    print(f"flood: {flood.get('stream_rate_hz', 0):.0f} Hz stream, {flood.get('bursts', 0)} "
          f"bursts of {args.burst} ({publish_s} s to publish), {flood.get('sent', 0)} poses in "
          f"{flood.get('elapsed_s', 0):.1f} s; the flooder's longest pause between two poses "
          f"{flood.get('largest_send_gap_ms', float('nan')):.1f} ms")
    print(f"commands: {r['rate_stamps_hz']:.3f} Hz (stamps), {r['rate_arrivals_hz']:.3f} Hz "
          f"(arrivals); per {args.window:g} s window: "
          f"{', '.join(f'{x:.2f}' for x in r['window_rates_hz'])}; largest stamp gap "
          f"{r['max_stamp_gap_ms']:.1f} ms, arrival gap {r['max_arrival_gap_ms']:.1f} ms")
    print(f"node RSS: start {result['rss_start_mb']:.1f} MB, end {result['rss_end_mb']:.1f} MB, "
          f"max {result['rss_max_mb']:.1f} MB (first half {result['rss_first_half_max_mb']:.1f}, "
          f"second half {result['rss_second_half_max_mb']:.1f}), slope "
          f"{slope:+.3f} MB/min")
    print(f"late ticks (s from the flood start, gap ms): {r['late_ticks'] or 'none'}; bursts "
          f"at {flood.get('burst_at_s')} s")
    print(f"node CPU: {result['node_cpu_percent']:.0f} % of one core over the flood; machine "
          f"load average {os.getloadavg()[0]:.2f} (2 cores here; other jobs count)")
    print(f"node status: {result['node_status']}")
    print(f"rate 45 +- 1 Hz in every window: {'yes' if ok_rate else 'NO'}; RSS growth "
          f"{growth:+.1f} MB <= {args.rss_tol} MB: {'yes' if ok_rss else 'NO'}")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
    return 0 if ok_rate and ok_rss else 1


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="flood length, s (wall)")
    ap.add_argument("--rate", type=float, default=1000.0, help="pose stream rate, Hz")
    ap.add_argument("--burst", type=int, default=10_000, help="poses per burst (0: none)")
    ap.add_argument("--burst-every", type=float, default=10.0, help="s between bursts")
    ap.add_argument("--burst-first", type=float, default=5.0, help="s to the first burst")
    ap.add_argument("--window", type=float, default=5.0, help="rate window, s")
    ap.add_argument("--rss-tol", type=float, default=2.0, help="allowed RSS growth, MB")
    ap.add_argument("--params", type=Path, default=REPO / "params" / "controller.yaml")
    ap.add_argument("--json", type=Path, help="write the numbers here")
    ap.add_argument("--node-cmd", help="run this instead of the controller script (for "
                    "experiments, e.g. another executor); gets --ros-args ... appended")
    ap.add_argument("--flood-child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    return flood_main(args) if args.flood_child else run(args)


if __name__ == "__main__":
    sys.exit(main())
