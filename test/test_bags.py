"""Bags: the golden flights replay within tolerance, every reader reads them, bad bags say what
is wrong.

The golden bags of ``test/data/`` are real closed-loop flights (``make golden``,
:mod:`quadnn_ros.golden`): controller, sim and recorder over DDS, ``clelia_mass`` for 10 s, one
per controller. ``quadnn replay --check`` recomputes every recorded command from the recorded
poses and parameters with the node's own code (:class:`quadnn_core.control.loop.ControlLoop`).
They were recorded on another machine: the recomputation agrees to the last bits only (libm and
numpy's SIMD paths differ between CPUs, 4.4e-16 N here), so they are checked within the stated
tolerance (:data:`quadnn_tools.replay.ATOL`, ``RTOL``). Bit-identity is asserted only where one
test records a bag and replays it on the same machine (the live gain change and the real-time
flights below).
"""

from __future__ import annotations

import itertools
import json
import os
import re
import subprocess
import sys
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from msg_bridge import interfaces as ifc
from quadnn_core.controllers.registry import CONTROLLERS

pytest.importorskip("rclpy")

DATA = Path(__file__).resolve().parent / "data"
GOLDEN = {c: DATA / f"golden_{c}.mcap" for c in CONTROLLERS}



def bag_name(topic: ifc.Topic) -> str:
    """A quadnn topic as a root-namespace node records it."""
    return ifc.resolve(topic.name)

def quadnn(*args: str) -> int:
    from quadnn_tools.cli import main

    return main([str(a) for a in args])


def error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_golden_bag_is_small_and_passes_the_replay_check(
        controller: str, capsys: pytest.CaptureFixture[str]) -> None:
    from quadnn_tools.replay import ATOL, RTOL

    bag = GOLDEN[controller]
    assert bag.stat().st_size < 2_000_000
    assert quadnn("replay", bag, "--check") == 0
    out = capsys.readouterr().out
    # within the stated tolerance (another machine's last bits), and the report says by how much
    assert "PASS" in out and f"tolerance {ATOL:g} + {RTOL:g} |recorded|" in out, out
    worst = re.search(r"largest difference (\S+)", out)
    assert worst is not None and float(worst.group(1)) <= ATOL, out
    assert "450 commands" in out  # 10 s at 45 Hz, every one compared
    print(f"\n{controller}: largest difference {worst.group(1)}")


@pytest.mark.parametrize(("controller", "gain"), [
    ("nn", "gains.k_lambda=2.0"), ("ia", "ia.k_I=11.0"), ("gnn", "gnn.gains.k_R=0.6")])
def test_changing_one_gain_fails_the_check_naming_the_first_message(
        controller: str, gain: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert quadnn("replay", GOLDEN[controller], "--check", "--set", gain) == 1
    out = capsys.readouterr().out
    assert "FAIL" in out and f"first: {bag_name(ifc.WRENCH)} message #" in out, out
    assert "recomputed" in out and "recorded" in out
    assert gain.split("=")[0] in out  # the report says which parameters it used


def test_a_tighter_tolerance_is_honoured_and_the_default_is_stated(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from quadnn_tools.replay import ATOL, RTOL, check_bag

    # the default is stated and the golden bag passes it
    assert quadnn("replay", GOLDEN["nn"], "--check") == 0
    assert f"tolerance {ATOL:g} + {RTOL:g} |recorded|" in capsys.readouterr().out
    # given a copy of the bag with one recorded command moved by 1e-7 N m (far above any
    # machine's last bits, far below a control effect)
    nudged = tmp_path / "nudged.mcap"
    _rewrite(GOLDEN["nn"], nudged, edit=_nudge(bag_name(ifc.WRENCH), 200, "torque.x", 1e-7))
    # then the default tolerance fails naming that message and field, a tolerance above the
    # nudge passes it, one just below it fails again: the tolerance given is the one used
    report = check_bag(nudged)
    assert not report.ok and report.mismatched == 1, report.text()
    assert report.first is not None and (report.first.index, report.first.field) == (
        200, "torque.x"), report.text()
    assert check_bag(nudged, atol=2e-7, rtol=0.0).ok
    assert not check_bag(nudged, atol=0.5e-7, rtol=0.0).ok
    assert quadnn("replay", nudged, "--check", "--atol", "2e-7", "--rtol", "0") == 0
    assert "tolerance 2e-07 + 0 |recorded|" in capsys.readouterr().out
    # and on the untouched bag a tolerance below the measured difference fails naming a field
    # that differs by more than it (on the machine that recorded it the difference is 0: exact)
    golden = check_bag(GOLDEN["nn"])
    worst = max(golden.max_abs_diff.values())
    print(f"\ngolden nn: largest difference {worst:.3g} ({golden.max_abs_diff})")
    if worst > 0.0:
        tight = check_bag(GOLDEN["nn"], atol=worst / 2, rtol=0.0)
        assert not tight.ok and tight.first is not None
        assert golden.max_abs_diff[tight.first.field] > worst / 2, tight.text()
    else:
        assert check_bag(GOLDEN["nn"], atol=0.0, rtol=0.0).ok


def test_every_reader_reads_the_golden_bags_message_for_message() -> None:
    from mcap_ros2.reader import read_ros2_messages
    from rclpy.serialization import deserialize_message
    from rosbags.highlevel import AnyReader

    from msg_bridge.bag import message_class, open_bag

    for bag_path in GOLDEN.values():
        bag = open_bag(bag_path)
        ours = Counter(m.topic for m in bag.messages())
        for m in bag.messages():
            deserialize_message(m.data, message_class(m.type_name))
        with AnyReader([bag_path]) as r:
            theirs = Counter()
            for conn, _t, data in r.messages():
                r.deserialize(data, conn.msgtype)
                theirs[conn.topic] += 1
        assert theirs == ours
        assert Counter(m.channel.topic for m in read_ros2_messages(str(bag_path))) == ours
        assert {bag_name(t) for t in (ifc.POSE, ifc.WRENCH, ifc.TICK, ifc.GROUND_TRUTH)} <= \
            set(ours)


def test_golden_bags_store_the_controller_parameters_and_the_run() -> None:
    from msg_bridge.bag import open_bag
    from quadnn_tools.flight_bag import run_description
    from quadnn_tools.replay import recorded_parameters

    for controller, path in GOLDEN.items():
        bag = open_bag(path)
        values, _ = recorded_parameters(bag)
        assert values["controller"] == controller
        assert values["use_sim_time"] is True
        assert run_description(bag)["scenario"] == "clelia_mass"


def test_quadnn_plot_writes_fig5_from_a_golden_bag(tmp_path: Path) -> None:
    out = tmp_path / "fig5.png"
    assert quadnn("plot", GOLDEN["nn"], "--out", out) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 50_000


def test_quadnn_metrics_of_a_bag_has_the_keys_of_quadnn_sim(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from quadnn_core.metrics import metrics_of
    from quadnn_tools.cli import run_scenario

    assert quadnn("metrics", GOLDEN["nn"], "--ss-start", "5", "--json", tmp_path / "m.json") == 0
    m = json.loads((tmp_path / "m.json").read_text())
    log, _ = run_scenario("clelia_mass", "nn", 0, duration=10.0)
    core = metrics_of(log, {"ss_start": 5.0})
    assert set(core) <= set(m)
    assert m["status"] == "completed" and m["controller"] == "nn"
    # the ROS flight and the core-only flight of the same scenario agree (issue 4's 10 %)
    assert abs(m["ss_mean_err_m"] - core["ss_mean_err_m"]) <= max(
        0.10 * core["ss_mean_err_m"], 0.005)


# -- bad bags ----------------------------------------------------------------------------------

def _write_bag(path: Path, topics: dict[str, str], n: int = 3,
               payload: bytes = b"\x00\x01\x00\x00") -> None:
    from mcap.writer import Writer

    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        for topic, type_name in topics.items():
            sid = w.register_schema(type_name, "ros2msg", b"")
            cid = w.register_channel(topic, "cdr", sid)
            for i in range(n):
                w.add_message(cid, i, payload, i, i)
        w.finish()


@pytest.mark.parametrize("command", [("replay", "--check"), ("metrics",), ("plot",)])
def test_a_truncated_bag_is_refused_in_one_line_naming_the_file(
        command: tuple[str, ...], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = GOLDEN["nn"].read_bytes()
    bag = tmp_path / "cut.mcap"
    bag.write_bytes(data[: len(data) // 2])
    extra = ("--out", str(tmp_path / "f.png")) if command == ("plot",) else ()
    assert quadnn(command[0], bag, *command[1:], *extra) == 2
    line = error_line(capsys)
    assert str(bag) in line and "truncated" in line and "quadnn bag recover" in line


def test_a_corrupt_bag_is_refused_naming_where(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    from mcap.reader import make_reader

    with GOLDEN["nn"].open("rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes  # type: ignore[union-attr]
    mid = chunks[len(chunks) // 2]
    data = bytearray(GOLDEN["nn"].read_bytes())
    at = mid.chunk_start_offset + mid.chunk_length // 2
    data[at:at + 64] = bytes(64)  # zeros inside a compressed chunk: it no longer checks out
    bag = tmp_path / "corrupt.mcap"
    bag.write_bytes(bytes(data))
    assert quadnn("replay", bag, "--check") == 2
    line = error_line(capsys)
    assert str(bag) in line and ("corrupt" in line or "truncated" in line), line


@pytest.mark.parametrize(("content", "expected"), [
    (None, "no such file"), (b"", "empty file"), (b"not a bag at all", "not a bag")])
def test_a_missing_or_foreign_file_is_refused(content: bytes | None, expected: str,
                                              tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / "x.mcap"
    if content is not None:
        bag.write_bytes(content)
    assert quadnn("metrics", bag) == 2
    assert expected in error_line(capsys)


def _rewrite(src_path: Path, dst: Path, *, drop: tuple[str, ...] = (),
             edit: Callable[[Any, Any], bytes | None] | None = None,
             skip: Callable[[Any], bool] = lambda m: False) -> None:
    """``src_path`` rewritten without the topics ``drop`` and the messages ``skip(m)`` is true
    for (metadata kept); ``edit(bag, m)`` may return new bytes for a message (None:
    unchanged)."""
    from mcap.writer import Writer

    from msg_bridge.bag import open_bag

    src = open_bag(src_path)
    with dst.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        for name, meta in src.metadata.items():
            w.add_metadata(name, meta)
        ids: dict[str, int] = {}
        for m in src.messages():
            if m.topic in drop or skip(m):
                continue
            if m.topic not in ids:
                ch = next(c for c in src.channels.values() if c.topic == m.topic)
                sch = src.schemas[ch.schema_id]
                ids[m.topic] = w.register_channel(
                    m.topic, "cdr", w.register_schema(sch.name, sch.encoding, sch.data))
            data = (edit(src, m) if edit is not None else None) or m.data
            w.add_message(ids[m.topic], m.log_time, data, m.publish_time, m.sequence)
        w.finish()


def _copy_without(src_path: Path, dst: Path, *drop: str) -> None:
    _rewrite(src_path, dst, drop=drop)


def _nudge(topic: str, index: int, name: str, delta: float) -> Callable[[Any, Any], bytes | None]:
    """An ``edit`` for :func:`_rewrite`: message ``index`` of ``topic`` with its wrench field
    ``name`` (``"torque.x"``) moved by ``delta``."""
    from rclpy.serialization import serialize_message

    def edit(bag: Any, m: Any) -> bytes | None:
        if m.topic != topic or m.index != index:
            return None
        msg = bag.decode(m)
        part, axis = name.split(".")
        vec = getattr(msg.wrench, part)
        setattr(vec, axis, getattr(vec, axis) + delta)
        return bytes(serialize_message(msg))

    return edit


def test_a_bag_without_the_pose_topic_names_the_topic(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / "nopose.mcap"
    _copy_without(GOLDEN["nn"], bag, bag_name(ifc.POSE))
    assert quadnn("replay", bag, "--check") == 2
    line = error_line(capsys)
    assert str(bag) in line and f"topic {bag_name(ifc.POSE)}" in line and "no messages" in line


def test_a_flight_without_ground_truth_is_measured_from_the_mocap(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A real flight has no /sim/ground_truth: the state comes from the poses through the
    node's estimator, and the metrics agree with the truth to the mocap's noise."""
    bag = tmp_path / "real.mcap"
    _copy_without(GOLDEN["nn"], bag, bag_name(ifc.GROUND_TRUTH), bag_name(ifc.DISTURBANCE))
    assert quadnn("metrics", bag, "--ss-start", "5") == 0
    mocap = json.loads(capsys.readouterr().out)
    assert quadnn("metrics", GOLDEN["nn"], "--ss-start", "5") == 0
    truth = json.loads(capsys.readouterr().out)
    assert mocap["bag"]["state_source"] == "mocap (estimator)"
    assert truth["bag"]["state_source"] == "ground truth"
    assert mocap["ss_mean_err_m"] == pytest.approx(truth["ss_mean_err_m"], abs=0.002)
    assert mocap["d_hat_corr_xyz"] == [None, None, None]  # no true disturbance to compare with
    assert quadnn("plot", bag, "--out", tmp_path / "real.png") == 0


def test_a_type_that_cannot_be_decoded_names_topic_and_type(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / "foreign.mcap"
    _write_bag(bag, {bag_name(ifc.WRENCH): "foo_msgs/msg/Bar"})
    assert quadnn("metrics", bag) == 2
    line = error_line(capsys)
    assert f"topic {bag_name(ifc.WRENCH)}" in line and "foo_msgs/msg/Bar" in line


def test_bytes_that_do_not_decode_name_the_message(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / "garbage.mcap"
    _write_bag(bag, {bag_name(ifc.WRENCH): "geometry_msgs/msg/WrenchStamped"}, payload=b"\x00\x01")
    assert quadnn("metrics", bag) == 2
    line = error_line(capsys)
    assert f"topic {bag_name(ifc.WRENCH)}" in line and "message #0" in line and \
        "does not decode" in line


def test_recover_rewrites_a_truncated_bag_that_every_reader_opens(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from rosbags.highlevel import AnyReader

    from msg_bridge.bag import open_bag

    data = GOLDEN["nn"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.7)])
    intact = len(open_bag(cut, tolerant=True))
    assert 0 < intact < len(open_bag(GOLDEN["nn"]))
    fixed = tmp_path / "fixed.mcap"
    assert quadnn("bag", "recover", cut, fixed) == 0
    assert f"wrote {intact} messages" in capsys.readouterr().out
    with AnyReader([fixed]) as r:
        assert sum(1 for _ in r.messages()) == intact
    assert open_bag(fixed).complete
    assert quadnn("bag", "info", cut) == 0
    assert "DAMAGED" in capsys.readouterr().out


# -- playback --------------------------------------------------------------------------------

@pytest.mark.ros
def test_playing_a_bag_with_its_clock_drives_the_controller_node(tmp_path: Path) -> None:
    """``quadnn replay BAG --topics /mocap/pose --clock`` into a controller started with the
    bag's own parameters (``use_sim_time``): it flies the recorded poses and commands."""
    from ros_helpers_controller import (
        CONTROLLER_EXE,
        controller_process,
        random_domain,
        rig,
        wait_until,
    )

    if not CONTROLLER_EXE.exists():
        pytest.skip("controller script not installed")
    params = tmp_path / "from_bag.yaml"
    assert quadnn("bag", "params", GOLDEN["nn"], params) == 0  # the flight's own parameters
    domain = random_domain()
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    with rig(domain) as r, controller_process(params, domain) as proc:
        # the rig hears the node's commands before the bag starts (discovery takes up to 3 s)
        wait_until(lambda: r.node.count_publishers(ifc.WRENCH.name) > 0, 20.0, "the node", proc)
        play = subprocess.run(
            [sys.executable, "-m", "quadnn_ros.cli", "replay", str(GOLDEN["nn"]), "--topics",
             ifc.POSE.name, "--clock", "--rate", "2", "--wait", "15"],
            env=env, capture_output=True, text=True, timeout=120)
        assert play.returncode == 0, play.stderr
        assert "published 1001 messages" in play.stdout  # 10 s of 100 Hz poses
        got = [m for _, m in r.wrench.since(0)]
    # commands on the bag's clock from a 45 Hz timer of it: never more often (one command per
    # due time), but a tick runs at the first /clock the node sees at or after its due time,
    # and with the clock at twice real time and a clock subscription that keeps the newest
    # message only, a node the machine runs late sees a later clock and skips ticks, as any
    # ROS timer does: how many it skipped is printed, not bounded
    stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in got]
    assert stamps[0] <= 1.0 and stamps[-1] <= 10.0 + 1e-6, (stamps[0], stamps[-1])
    assert all(b > a for a, b in itertools.pairwise(stamps))
    due = (stamps[-1] - stamps[0]) * 45.0 + 1.0  # due times within the span, at most
    assert len(got) <= due + 1e-6
    print(f"\nplayback at 2x: {len(got)} commands for about {due:.0f} due ticks "
          f"({(len(stamps) - 1) / (stamps[-1] - stamps[0]):.2f} Hz of the bag clock)")
    # it flew the bag: commands from its first seconds to its last (a loaded machine runs the
    # node on fewer of the 2x clock's ticks: the count is printed above, not bounded below)
    assert len(got) >= 2 and stamps[-1] - stamps[0] >= 5.0, stamps
    assert all(0.0 <= m.wrench.force.z <= 5.452 for m in got)


def test_quadnn_sim_mcap_writes_a_bag_the_bag_tools_and_other_readers_read(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from rosbags.highlevel import AnyReader

    bag, js = tmp_path / "sim.mcap", tmp_path / "sim.json"
    assert quadnn("sim", "--scenario", "hover", "--duration", "8", "--mcap", bag,
                  "--json", js) == 0
    with AnyReader([bag]) as r:
        topics = Counter(c.topic for c, _t, _d in r.messages())
    assert set(topics) == {bag_name(t) for t in (ifc.GROUND_TRUTH, ifc.WRENCH, ifc.REFERENCE,
                                                 ifc.DISTURBANCE_ESTIMATE, ifc.DISTURBANCE)}
    assert topics[bag_name(ifc.WRENCH)] == 800  # 100 Hz rows of the 1 kHz log
    capsys.readouterr()
    assert quadnn("metrics", bag, "--ss-start", "4") == 0
    from_bag = json.loads(capsys.readouterr().out)
    from quadnn_core.metrics import metrics_of
    from quadnn_tools.cli import run_scenario

    log, _ = run_scenario("hover", "nn", 0, duration=8.0)
    direct = metrics_of(log, {"ss_start": 4.0})
    # the same flight seen at 100 Hz instead of 1 kHz
    assert from_bag["ss_mean_err_m"] == pytest.approx(direct["ss_mean_err_m"], rel=0.02)
    assert from_bag["scenario"] == "hover" and from_bag["controller"] == "nn"
    assert quadnn("replay", bag, "--check") == 2  # no poses, no parameters: said clearly
    assert f"no parameters of {ifc.fully_qualified(ifc.CONTROLLER_NODE)}" in error_line(capsys)


@pytest.mark.ros
@pytest.mark.slow
def test_a_live_gain_change_mid_flight_is_recorded_and_replayed_exactly(tmp_path: Path) -> None:
    """A gain set over the parameter services while the closed loop flies: the bag records it
    on /parameter_events, the node counts it on /quadnn/tick, and --check applies it exactly
    where the node did (without it the recomputation departs at that tick)."""
    import threading

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from ros_helpers_controller import random_domain, wait_until
    from rosgraph_msgs.msg import Clock

    from quadnn_ros.closed_loop import run_closed_loop
    from quadnn_tools.replay import check_bag

    domain = random_domain()
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("live_tuner", context=ctx)
    clock = {"t": 0.0}
    node.create_subscription(Clock, ifc.CLOCK.name, lambda m: clock.update(
        t=m.clock.sec + 1e-9 * m.clock.nanosec), 10)
    client = AsyncParameterClient(node, ifc.fully_qualified(ifc.CONTROLLER_NODE))
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    threading.Thread(target=ex.spin, daemon=True).start()
    answer: dict[str, object] = {}

    def tune() -> None:  # in the background: the runner needs the main thread (signals)
        try:  # as soon as discovery lets us, 1 s or more into the flight
            wait_until(lambda: clock["t"] >= 1.0 and client.services_are_ready(), 60.0,
                       "the flight and the node's parameter services")
            answer["t"] = clock["t"]
            fut = client.set_parameters([Parameter("gains.k_lambda", value=0.3)])
            wait_until(fut.done, 10.0, "the parameter change")
            answer["ok"] = fut.result().results[0].successful
        except AssertionError as exc:
            answer["error"] = str(exc)

    tuner = threading.Thread(target=tune, daemon=True)
    tuner.start()
    try:
        # 14 s of flight (about 6 s wall): room for discovery, which takes up to 3 s here
        run_closed_loop("clelia_mass", tmp_path, duration=14.0, domain=domain)
        tuner.join(timeout=10.0)
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert answer.get("ok") is True and float(answer["t"]) < 12.0, answer
    report = check_bag(tmp_path / "flight.mcap")
    assert report.ok, report.text()
    # recorded and replayed on this machine: bit-identical, not merely within tolerance
    assert max(report.max_abs_diff.values()) == 0.0, report.max_abs_diff
    assert any("applying 1 recorded parameter change" in n for n in report.notes)
    # ... while the same start parameters without the recorded change (a params file: the
    # events are not applied) match up to the change and depart after it
    from msg_bridge.bag import open_bag
    from quadnn_tools.replay import params_yaml

    params = tmp_path / "start.yaml"
    params.write_text(params_yaml(open_bag(tmp_path / "flight.mcap")))
    stale = check_bag(tmp_path / "flight.mcap", params_file=params)
    t_set = float(answer["t"])
    assert not stale.ok and stale.first is not None and stale.first.stamp >= t_set, stale.text()
    assert report.input_gap is None  # the node's tick counts the poses the bag holds
    # ... and a copy of the bag that lost one pose names the first tick whose poses the node
    # had and the bag does not
    poses = list(open_bag(tmp_path / "flight.mcap").messages([bag_name(ifc.POSE)]))
    lost = poses[len(poses) // 2]
    _rewrite(tmp_path / "flight.mcap", tmp_path / "lost.mcap",
             skip=lambda m: m.topic == lost.topic and m.index == lost.index)
    gap = check_bag(tmp_path / "lost.mcap")
    ticks = [m.publish_time for m in open_bag(tmp_path / "lost.mcap").messages(
        [bag_name(ifc.TICK)])]
    first_after = min(t for t in ticks if t >= lost.publish_time) * 1e-9
    assert gap.input_gap == pytest.approx(first_after, abs=1e-9), gap.text()
    assert any("the recorder lost some" in n for n in gap.notes), gap.notes
    assert gap.ok or (gap.first is not None and gap.first.stamp >= gap.input_gap), gap.text()



@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize("trigger", ["timer", "pose"])
def test_a_real_time_flight_replays_exactly(tmp_path: Path, trigger: str) -> None:
    """The sim in real time (wall-paced, frames when they are due), the controller on either
    schedule: the bag's /quadnn/tick says which poses each command had, so --check is exact
    (bit-identical on the machine that flew it) here too, not only for lockstep bags."""
    import signal

    from quadnn_ros.closed_loop import LoopFiles, node_command, ros_env, write_params_files
    from quadnn_tools.params_files import load_scenario, resolve_run
    from quadnn_tools.replay import check_bag

    # 3 s: 135 commands, each recomputed exactly, are as much proof as more of them
    run = resolve_run(load_scenario("clelia_mass"), sim_overrides={"duration": 3.0})
    files = LoopFiles(tmp_path)
    write_params_files(run, files, controller="nn", seed=0)
    from ros_helpers_controller import random_domain

    env = ros_env(random_domain())
    extra = {"controller": ["-p", f"trigger:={trigger}"], "sim": ["-p", "mode:=realtime"]}
    procs: dict[str, subprocess.Popen[bytes]] = {}
    try:
        for name, f in (("controller", files.controller_yaml),
                        ("recorder", files.recorder_yaml), ("sim", files.sim_yaml)):
            log = (tmp_path / f"{name}.log").open("wb")
            procs[name] = subprocess.Popen([*node_command(name, f), *extra.get(name, [])],
                                           env=env, stdout=log, stderr=subprocess.STDOUT)
        assert procs["sim"].wait(timeout=120) == 0, (tmp_path / "sim.log").read_text()
        for name in ("controller", "recorder"):
            procs[name].send_signal(signal.SIGINT)
        assert procs["recorder"].wait(timeout=30) == 0, (tmp_path / "recorder.log").read_text()
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    report = check_bag(files.bag)
    print("\n" + report.text())
    # every command the sim received and the recorder kept is recomputed (about 135 at 45 Hz
    # for 3 s; a loaded machine runs a real-time loop slower: at least a third of them)
    from msg_bridge.bag import open_bag

    recorded = open_bag(files.bag).counts()[report.topic]
    assert report.ok and report.compared == recorded >= 45, report.text()
    # recorded and replayed on this machine: bit-identical, not merely within tolerance
    assert max(report.max_abs_diff.values()) == 0.0, report.max_abs_diff


def test_two_ticks_sharing_a_node_clock_stamp_replay_each_with_its_own_poses(
        capsys: pytest.CaptureFixture[str]) -> None:
    # given a real-time bag (trigger: pose, recorded under load) in which the node ticked twice
    # at one node-clock reading 1.878 s, the first on the pose of 1.87 s, the second on 1.88 s
    from msg_bridge.bag import open_bag
    from quadnn_tools.replay import check_bag

    bag = DATA / "realtime_shared_stamp.mcap"
    b = open_bag(bag)
    stamps = [m.publish_time for m in b.messages([bag_name(ifc.WRENCH)])]
    assert len(stamps) - len(set(stamps)) == 1
    # then each command is recomputed with the poses of its own tick (paired in order, not by
    # stamp: by stamp the first of the two took the second's pose and differed by 0.013 N)
    report = check_bag(bag)
    print(report.text())
    assert report.ok and report.compared == len(stamps)
