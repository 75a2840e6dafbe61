"""The recorder node: ``--help``, and a SIGKILL mid-flight loses at most ``flush_period``.

The kill test: the lockstep closed loop (controller, sim and recorder, the console scripts with the
params files of :mod:`quadnn_ros.closed_loop`) flies ``clelia_mass``; this test is one more
``/clock`` subscriber, so it knows which sim time had been published at every wall instant. Past 10
s of sim time it SIGKILLs the recorder, then reads what is on disk with the ``mcap`` library's
stream reader (record by record, CRC-checked, up to the truncated tail). The recorder runs with
``use_sim_time: false`` here (its params file changed), so every message's ``log_time`` is the wall
time it was taken: the test can tell a recorder that did not run (no takes) from one that ran and
did not write.
"""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from ros_helpers_controller import random_domain

from msg_bridge import interfaces as ifc

pytestmark = pytest.mark.ros

pytest.importorskip("rclpy")

FLUSH_PERIOD = 1.0  # s, the recorder's default
KILL_AT = 10.0  # s of sim time
TICK = 1.0 / 45.0  # s: ground truth comes once per control tick


def read_until_damage(bag: Path) -> list[tuple[str, int, int]]:
    """(topic, log_time, publish_time) of every message before the truncated tail."""
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    topics: dict[int, str] = {}
    out: list[tuple[str, int, int]] = []
    with bag.open("rb") as f:
        try:
            for rec in StreamReader(f, validate_crcs=True).records:
                if isinstance(rec, Channel):
                    topics[rec.id] = rec.topic
                elif isinstance(rec, Message):
                    out.append((topics[rec.channel_id], rec.log_time, rec.publish_time))
        except Exception:  # the tail: mcap's errors, a short read, a bad CRC
            pass
    return out


def test_recorder_help_prints_usage_and_starts_nothing(tmp_path: Path) -> None:
    from quadnn_core.config import specs
    from quadnn_ros.nodes.recorder import RecorderConfig

    exe = Path(sys.executable).parent / "recorder"
    r = subprocess.run([str(exe), "--help"], cwd=tmp_path, capture_output=True, text=True,
                       timeout=30, env=ros_env_for_help())
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("usage: recorder")
    for sp in specs(RecorderConfig):
        assert f"  {sp.key} (" in r.stdout
    assert "one of zstd | lz4 | none" in r.stdout
    assert list(tmp_path.iterdir()) == []  # no ./flight.mcap, no node
    bad = subprocess.run([str(exe), "flight.mcap"], cwd=tmp_path, capture_output=True,
                         text=True, timeout=30, env=ros_env_for_help())
    assert bad.returncode == 2 and "'flight.mcap'" in bad.stderr and "--ros-args" in bad.stderr
    assert list(tmp_path.iterdir()) == []


def ros_env_for_help() -> dict[str, str]:
    from quadnn_ros.closed_loop import ros_env

    return ros_env(random_domain())


@pytest.mark.slow
def test_sigkilled_recorder_holds_the_flight_up_to_a_flush_period_before_the_kill(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    from quadnn_ros.closed_loop import Children, LoopFiles, ros_env, write_params_files
    from quadnn_tools.params_files import load_scenario, resolve_run

    run = resolve_run(load_scenario("clelia_mass"), sim_overrides={"duration": 60.0})
    files = LoopFiles(tmp_path)
    write_params_files(run, files, controller="nn", seed=0)
    rec = yaml.safe_load(files.recorder_yaml.read_text())
    rec[ifc.params_key(ifc.RECORDER_NODE)]["ros__parameters"].update(use_sim_time=False,
                                                     flush_period=FLUSH_PERIOD)
    files.recorder_yaml.write_text(yaml.safe_dump(rec))
    domain = random_domain()
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")  # this test's node too
    seen: list[tuple[int, int]] = []  # (wall ns when this test took it, sim ns)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("kill_probe", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    node.create_subscription(
        Clock, ifc.CLOCK.name,
        lambda m: seen.append((time.time_ns(), m.clock.sec * 10**9 + m.clock.nanosec)),
        QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
    kids = Children(ros_env(domain), files.logs)
    try:
        for name, f in (("controller", files.controller_yaml),
                        ("recorder", files.recorder_yaml), ("sim", files.sim_yaml)):
            kids.start(name, f)
        deadline = time.monotonic() + 180.0
        while not seen or seen[-1][1] < KILL_AT * 1e9:
            assert time.monotonic() < deadline, kids.log_tail("sim")
            for name, p in kids.procs.items():
                assert p.poll() is None, kids.log_tail(name)
            executor.spin_once(timeout_sec=0.05)
        kill_ns = time.time_ns()
        os.kill(kids.procs["recorder"].pid, signal.SIGKILL)
        kids.procs["recorder"].wait(timeout=10)
        sim_at_kill = seen[-1][1]
    finally:
        kids.stop_all()
        executor.shutdown(timeout_sec=0.0)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)

    msgs = read_until_damage(files.bag)
    truth = [pub for topic, _log, pub in msgs if topic == ifc.resolve(ifc.GROUND_TRUTH.name)]
    assert truth, f"no ground truth on disk ({len(msgs)} messages)"
    newest_truth = max(truth)
    taken = sorted(log for _t, log, _p in msgs)
    newest_taken = taken[-1]
    # justified slack: the longest the recorder took nothing (it was not running, or nothing
    # came) over the last seconds before its newest message on disk
    recent = [t for t in taken if t >= newest_taken - 3e9]
    gap = max((b - a for a, b in itertools.pairwise(recent)), default=0)
    # the wall instant a flush period (plus that gap) before the kill, and the sim time this
    # test had seen published by then
    cutoff = kill_ns - round(FLUSH_PERIOD * 1e9) - gap
    published_by_cutoff = max((s for w, s in seen if w <= cutoff), default=0)
    lost_s = (sim_at_kill - newest_truth) * 1e-9
    last = [(w, s) for w, s in seen if w >= seen[-1][0] - 2e9]  # the sim's pace before it
    rate = (last[-1][1] - last[0][1]) / max(1, last[-1][0] - last[0][0])
    print(f"\nkilled at sim {sim_at_kill * 1e-9:.2f} s (x{rate:.2f} real time): ground truth on "
          f"disk up to {newest_truth * 1e-9:.2f} s ({lost_s:.2f} s of flight lost); newest "
          f"message taken {(kill_ns - newest_taken) * 1e-9:.3f} s wall before the kill; "
          f"longest pause between takes {gap * 1e-9:.3f} s; {len(msgs)} messages readable")
    # what the recorder took, it wrote within a flush period ...
    assert kill_ns - newest_taken <= FLUSH_PERIOD * 1e9 + gap
    # ... and it took what was published as it came: the flight is on disk up to the sim time
    # published a flush period (plus the pause) before the kill, to the tick
    assert newest_truth >= published_by_cutoff - TICK * 1e9, (
        f"{published_by_cutoff * 1e-9:.2f} s was published by then; on disk only up to "
        f"{newest_truth * 1e-9:.2f} s")
