"""The sim and recorder nodes as separate processes, against a scripted controller.

Every process runs on a random ``ROS_DOMAIN_ID`` in 100-200 with localhost discovery. The sim
itself waits for its peers on matched endpoint counts (no fixed sleeps); the tests wait on
process exits and file contents with deadlines, and kill everything they started in
``finally``. The scripted controller is this file run as a script (``python
test/test_sim_node.py responder OUT.json [hover|pd]``): a 45 Hz timer on the sim clock answering
each tick with a wrench stamped with the node clock, as the real controller does.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from ros_helpers_controller import random_domain

from msg_bridge import interfaces as ifc

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
SIM_PARAMS = REPO / "params" / "sim.yaml"
HOVER_THRUST = 0.247 * 9.81  # N, the shipped airframe's weight
RATE = 45.0

pytest.importorskip("rclpy")



def bag_name(topic: ifc.Topic) -> str:
    """A quadnn topic as a root-namespace node records it."""
    return ifc.resolve(topic.name)

def ros_env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    return env


def node_cmd(name: str, *ros_args: str) -> list[str]:
    return [str(BIN / name), "--ros-args", *ros_args]


class Procs:
    """Processes of one test: started with logs, always stopped (SIGINT, then SIGKILL)."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.domain = random_domain()
        self.procs: dict[str, subprocess.Popen[bytes]] = {}

    def start(self, name: str, cmd: list[str]) -> subprocess.Popen[bytes]:
        log = (self.tmp / f"{name}.log").open("wb")
        p = subprocess.Popen(cmd, env=ros_env(self.domain), stdout=log,
                             stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        log.close()
        self.procs[name] = p
        return p

    def log(self, name: str) -> str:
        return (self.tmp / f"{name}.log").read_text(errors="replace")

    def wait(self, name: str, timeout: float) -> int:
        try:
            return self.procs[name].wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"{name} still running after {timeout} s:\n"
                                 f"{self.log(name)[-2000:]}") from None

    def interrupt(self, name: str, timeout: float = 10.0) -> int:
        self.procs[name].send_signal(signal.SIGINT)
        return self.wait(name, timeout)

    def stop_all(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in self.procs.values():
            try:
                p.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@contextmanager
def processes(tmp: Path) -> Iterator[Procs]:
    procs = Procs(tmp)
    try:
        yield procs
    finally:
        procs.stop_all()


def start_sim(procs: Procs, duration: float, *extra: str, recorder: bool = False) -> Path:
    summary = procs.tmp / "sim_summary.json"
    args = ["--params-file", str(SIM_PARAMS), "-p", f"sim.duration:={duration}",
            "-p", f"summary_path:={summary}"]
    if recorder:
        args += ["-p", "startup.pose_subscribers:=2", "-p", "startup.clock_subscribers:=2",
                 "-p", "startup.truth_subscribers:=1"]
    for e in extra:
        args += ["-p", e]
    procs.start("sim", node_cmd("sim", *args))
    return summary


def start_responder(procs: Procs, law: str = "hover", namespace: str = "") -> Path:
    name = f"responder{namespace.replace('/', '_')}"
    out = procs.tmp / f"{name}.json"
    procs.start(name, [sys.executable, __file__, "responder", str(out), law, namespace])
    return out


def start_recorder(procs: Procs, bag: Path, *extra: str) -> None:
    args = ["-p", f"output:={bag}"]
    for e in extra:
        args += ["-p", e]
    procs.start("recorder", node_cmd("recorder", *args))


# -- the scripted controller ---------------------------------------------------------------

def responder_main(out: str, law: str = "hover", namespace: str = "") -> int:
    """A 45 Hz timer on the sim clock answering each tick; writes what it saw at SIGINT.

    ``hover``: the hover thrust. ``pd``: thrust from the height of the latest pose (a
    deterministic function of the frames, so any frame missed at a tick changes the flight).
    ``far``: hover, and a reference 20 m away on the controller's reference topic.
    ``namespace``: the node's (its relative topics follow it).
    Each tick first drains the queued poses: rclpy's executor takes one sample per
    subscription per wait and runs ready timers first, so without the drain a tick can run
    before the frames that preceded its /clock.
    """
    import rclpy
    from geometry_msgs.msg import PoseStamped, WrenchStamped
    from rclpy.executors import ExternalShutdownException
    from rclpy.parameter import Parameter

    from quadnn_ros.qos import profile

    signal.signal(signal.SIGINT, signal.default_int_handler)
    rclpy.init()
    node = rclpy.create_node("scripted_controller", namespace=namespace or None,
                             parameter_overrides=[Parameter("use_sim_time", value=True)])
    ref_pub = node.create_publisher(PoseStamped, ifc.REFERENCE.name, profile(ifc.REFERENCE))
    poses: list[float] = []
    cmds: list[tuple[float, float]] = []
    last: list[Any] = [None]

    def sec(stamp: Any) -> float:
        return stamp.sec + 1e-9 * stamp.nanosec

    def on_pose(m: Any) -> None:
        poses.append(sec(m.header.stamp))
        last[0] = m

    # best effort like the sim's publisher, but deep: a loaded machine that runs this process
    # late finds every frame queued, not the last five
    sub = node.create_subscription(PoseStamped, ifc.POSE.name, on_pose,
                                   profile(ifc.POSE, depth=1000))
    pub = node.create_publisher(WrenchStamped, ifc.WRENCH.name, profile(ifc.WRENCH))

    def tick() -> None:
        with sub.handle:
            while (taken := sub.handle.take_message(PoseStamped, False)) is not None:
                on_pose(taken[0])
        msg = WrenchStamped()
        msg.header.stamp = node.get_clock().now().to_msg()
        thrust = HOVER_THRUST
        if law == "pd" and last[0] is not None:  # ENU height, set point 1.0 m
            thrust *= 1.0 + 0.3 * (1.0 - last[0].pose.position.z)
        msg.wrench.force.z = thrust
        cmds.append((sec(msg.header.stamp), thrust))
        pub.publish(msg)
        if law == "far":
            ref = PoseStamped()
            ref.header.stamp = msg.header.stamp
            ref.pose.position.x, ref.pose.orientation.w = 20.0, 1.0
            ref_pub.publish(ref)

    node.create_timer(1.0 / RATE, tick)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        Path(out).write_text(json.dumps({"poses": poses, "commands": cmds}))
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


# -- sim node ----------------------------------------------------------------------------

def test_lockstep_sim_streams_100hz_poses_takes_45hz_commands_and_exits_by_itself(
        tmp_path: Path) -> None:
    duration = 6.0
    with processes(tmp_path) as procs:
        got = start_responder(procs)
        summary = start_sim(procs, duration)
        assert procs.wait("sim", 60.0) == 0, procs.log("sim")
        assert procs.interrupt("responder") == 0, procs.log("responder")
    seen = json.loads(got.read_text())
    poses, cmds = sorted(seen["poses"]), sorted(t for t, _ in seen["commands"])
    # every frame at k / 100 s of sim time, none lost, none late
    assert len(poses) == round(100 * duration) + 1
    assert all(abs(t - k / 100.0) < 1e-9 for k, t in enumerate(poses))
    # the scripted controller's timer ticks at 45 Hz of sim time
    rate = (len(cmds) - 1) / (cmds[-1] - cmds[0])
    assert rate == pytest.approx(RATE, abs=0.5)
    s = json.loads(summary.read_text())
    assert s["status"] == "completed"
    assert s["sim_time_s"] == duration
    assert s["ticks"] == round(RATE * duration)
    # every tick after the first was answered (t_1 .. t_{N-1}); none by the start-up fallback
    assert s["commands_used"] == s["ticks"] - 1
    assert s["unanswered_startup_ticks"] == 0


def test_lockstep_loop_is_deterministic_for_a_deterministic_controller(tmp_path: Path) -> None:
    # No frame margin: exactness must not depend on timing when the controller drains its
    # pose queue at each tick.
    runs = []
    for i in range(2):
        (tmp_path / str(i)).mkdir()
        with processes(tmp_path / str(i)) as procs:
            got = start_responder(procs, "pd")
            start_sim(procs, 4.0, "seed:=7", "frame_margin:=0.0")
            assert procs.wait("sim", 60.0) == 0, procs.log("sim")
            procs.interrupt("responder")
        runs.append(json.loads(got.read_text())["commands"])
    assert len(runs[0]) == round(RATE * 4.0)
    assert runs[0] == runs[1]  # every command, bit for bit: same frames at every tick
    assert len({T for _, T in runs[0]}) > 100  # and the law did depend on them


def test_realtime_sim_follows_the_wall_clock(tmp_path: Path) -> None:
    """Paced by the wall clock: never ahead of it (a lockstep sim runs 2-5x faster here); how
    close to 1.0 it stays on a loaded machine is the machine's business (printed; measured by
    bench/bench_realtime_latency.py), and so is how many of the scripted controller's commands
    reached it (a 45 Hz timer on a clock it may see late)."""
    duration = 2.0
    with processes(tmp_path) as procs:
        got = start_responder(procs)
        summary = start_sim(procs, duration, "mode:=realtime")
        assert procs.wait("sim", 60.0) == 0, procs.log("sim")
        procs.interrupt("responder")
    s = json.loads(summary.read_text())
    seen = json.loads(got.read_text())
    frames = round(100 * duration) + 1
    print(f"\nrealtime sim: x{s['real_time_factor']:.3f} real time; {len(seen['poses'])} of "
          f"{frames} frames and {s['commands_received']} of the {len(seen['commands'])} "
          f"commands sent reached the other side")
    assert s["status"] == "completed" and s["sim_time_s"] == duration
    # the clock leads the wall by at most one realtime_chunk (2 ms): wall >= 2 s - 2 ms
    assert s["real_time_factor"] <= duration / (duration - 0.002) + 1e-3
    # every frame of the 10 ms grid is published whatever the pace, once
    poses = seen["poses"]
    assert len(poses) == len(set(poses)) >= 0.95 * frames
    assert all(abs(t * 100.0 - round(t * 100.0)) < 1e-6 and t <= duration + 1e-9 for t in poses)
    # and the commands it received are the scripted controller's, held as they came
    assert 0 < s["commands_received"] <= len(seen["commands"])


def test_a_stalled_realtime_sim_warns_once_per_episode_and_serves_commands_while_late(
        tmp_path: Path) -> None:
    """The sim is held up 1 s of wall time at t = 1 s (stall.*): it is then at least that far
    behind, says so once per episode, and keeps taking the controller's commands."""
    with processes(tmp_path) as procs:
        got = start_responder(procs)
        summary = start_sim(procs, 4.0, "mode:=realtime", "stall.at:=1.0",
                            "stall.duration:=1.0")
        assert procs.wait("sim", 60.0) == 0, procs.log("sim")
        procs.interrupt("responder")
    s = json.loads(summary.read_text())
    log = procs.log("sim")
    warnings = log.count("behind real time by")
    print(f"\nstalled realtime sim: lag at most {s['lag_max_s']:.3f} s, "
          f"{s['behind_episodes']} episode(s), {s['commands_received_behind']} of "
          f"{s['commands_received']} commands taken while behind, x{s['real_time_factor']:.3f}")
    # the sim time is a sum of event steps whose sizes depend on when the wall clock woke it:
    # 4 s to rounding (3.9999999999999996 seen), not bit-exact
    assert s["status"] == "completed" and s["sim_time_s"] == pytest.approx(4.0, abs=1e-9)
    assert s["lag_max_s"] >= 1.0  # the stall itself: it slept that long
    assert s["behind_episodes"] >= 1 and warnings == s["behind_episodes"]
    assert s["commands_received_behind"] > 0  # served while late, not only when ahead
    assert 0 < s["commands_received"] <= len(json.loads(got.read_text())["commands"])


def test_the_sim_stops_a_vehicle_beyond_divergence_error_from_its_reference(
        tmp_path: Path) -> None:
    # Given a controller whose reference is 20 m from the vehicle, then the sim stops at the
    # first tick after the reference arrives (sim.divergence_error = 10 m), exit code 3
    with processes(tmp_path) as procs:
        start_responder(procs, "far")
        summary = start_sim(procs, 5.0)
        assert procs.wait("sim", 60.0) == 3, procs.log("sim")
    s = json.loads(summary.read_text())
    assert s["status"] == "diverged" and s["sim_time_s"] < 1.0
    assert "diverged: position error" in procs.log("sim")
    assert "> sim.divergence_error = 10 m" in procs.log("sim")


BAD_SIM_PARAMETERS = [
    ("sim.sensing:=ideal", "sim.sensing"),
    ("sim.control_rate:=0.0", "sim.control_rate"),
    ("mode:=fast", "mode"),
    ("airframe.mass:=1", "airframe.mass"),  # an int for a double
    ("sim.duration:=-1.0", "sim.duration"),
    ("airframe.masss:=0.3", "airframe.masss"),  # unknown
]


@pytest.mark.parametrize(("override", "named"), BAD_SIM_PARAMETERS)
def test_sim_refuses_bad_parameters_with_one_line_naming_them(
        override: str, named: str, capfd: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The console script's ``main()`` in this process (the installed script: below)."""
    from quadnn_ros.nodes.sim import main

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")
    capfd.readouterr()
    code = main(["sim", "--ros-args", "--params-file", str(SIM_PARAMS), "-p", override])
    err = capfd.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert named in lines[0]


def test_the_installed_sim_script_refuses_a_bad_parameter_in_one_line() -> None:
    override, named = BAD_SIM_PARAMETERS[3]  # rclpy's own type check
    cmd = node_cmd("sim", "--params-file", str(SIM_PARAMS), "-p", override)
    r = subprocess.run(cmd, env=ros_env(random_domain()), capture_output=True, text=True,
                       timeout=30)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert named in lines[0]


def test_sim_fails_loudly_when_nobody_matches(tmp_path: Path) -> None:
    with processes(tmp_path) as procs:
        start_sim(procs, 1.0, "startup.timeout:=0.5")
        assert procs.wait("sim", 30.0) == 1
    assert "peers not matched" in procs.log("sim")


def test_sim_fails_loudly_when_the_controller_never_answers(tmp_path: Path) -> None:
    # A publisher on /cmd/wrench that never publishes: matched, but silent.
    with processes(tmp_path) as procs:
        procs.start("silent", [sys.executable, __file__, "silent"])
        start_sim(procs, 2.0, "startup.pose_subscribers:=0", "startup.clock_subscribers:=0",
                  "startup.first_command_timeout:=0.2", "startup.max_unanswered_ticks:=3")
        assert procs.wait("sim", 30.0) == 1
    assert f"no command on {bag_name(ifc.WRENCH)} for the first 4 ticks" in procs.log("sim")


def silent_main() -> int:
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from rclpy.executors import ExternalShutdownException

    signal.signal(signal.SIGINT, signal.default_int_handler)
    rclpy.init()
    node = rclpy.create_node("silent_controller")
    node.create_publisher(WrenchStamped, ifc.WRENCH.name, 1)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()
    return 0


# -- recorder ----------------------------------------------------------------------------

def record_a_flight(tmp: Path, duration: float,
                    compression: str = "zstd") -> tuple[Path, dict[str, Any]]:
    bag = tmp / "flight.mcap"
    with processes(tmp) as procs:
        # Gate on the command topic, as the closed-loop runner does: the recorder subscribes to
        # the sim's topics (which the sim waits for) only once the commands are matched too.
        start_recorder(procs, bag, f"wait_for_publishers:=['{ifc.WRENCH.name}']",
                       f"compression:={compression}")
        got = start_responder(procs)
        start_sim(procs, duration, recorder=True)
        assert procs.wait("sim", 60.0) == 0, procs.log("sim")
        assert procs.interrupt("responder") == 0
        assert procs.interrupt("recorder") == 0, procs.log("recorder")
    return bag, json.loads(got.read_text())


def expected_counts(duration: float, commands: int, republished: int) -> dict[str, int]:
    frames = round(100 * duration) + 1
    ticks = round(RATE * duration)
    # lockstep: a clock at every tick and at the end, and any resent while waiting for a
    # late command (none at the frames between ticks)
    instants = {round(k / RATE, 9) for k in range(ticks)} | {duration}
    return {bag_name(ifc.POSE): frames, bag_name(ifc.GROUND_TRUTH): ticks,
            bag_name(ifc.DISTURBANCE): ticks, bag_name(ifc.WRENCH): commands,
            ifc.CLOCK.name: len(instants) + republished}


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_recorded_bag_is_read_back_by_rosbags_and_mcap_ros2(tmp_path: Path,
                                                            compression: str) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.reader import read_ros2_messages
    from rclpy.serialization import deserialize_message
    from rosbags.highlevel import AnyReader

    from quadnn_ros.nodes.recorder import message_class

    duration = 3.0
    bag, seen = record_a_flight(tmp_path, duration, compression)
    summary = json.loads((tmp_path / "sim_summary.json").read_text())
    want = expected_counts(duration, len(seen["commands"]), summary["clock_republishes"])

    with bag.open("rb") as f:
        reader = make_reader(f)
        header, summary = reader.get_header(), reader.get_summary()
        assert header.profile == "ros2"
        assert summary is not None and summary.statistics is not None
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        assert all("offered_qos_profiles" in c.metadata for c in summary.channels.values())
        assert all(ci.compression == compression for ci in summary.chunk_indexes)
        raw = Counter()
        for schema, channel, msg in reader.iter_messages():
            m = deserialize_message(msg.data, message_class(schema.name))
            if hasattr(m, "header"):
                stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
                assert msg.publish_time == stamp
            raw[channel.topic] += 1
    # the sim's status goes out at 2 Hz of wall time: some, not a count the run fixes
    want[bag_name(ifc.SIM_STATUS)] = raw[bag_name(ifc.SIM_STATUS)]
    assert want[bag_name(ifc.SIM_STATUS)] >= 1
    assert dict(raw) == want

    with AnyReader([bag]) as r:
        counts = Counter()
        for conn, _t, data in r.messages():
            r.deserialize(data, conn.msgtype)
            counts[conn.topic] += 1
    assert dict(counts) == want

    decoded = Counter(m.channel.topic for m in read_ros2_messages(str(bag)))
    assert dict(decoded) == want


def test_all_topics_records_a_topic_that_shows_up_later(tmp_path: Path) -> None:
    import rclpy
    from std_msgs.msg import String

    from msg_bridge.bag import open_bag

    bag = tmp_path / "all.mcap"
    with processes(tmp_path) as procs:
        start_recorder(procs, bag, "all_topics:=true", "parameters_of:=['']")
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=procs.domain)
        node = rclpy.create_node("chatter", context=ctx)
        try:
            pub = node.create_publisher(String, "/chatter", 10)
            deadline = time.monotonic() + 30.0
            while pub.get_subscription_count() == 0:  # the recorder found it in the graph
                assert time.monotonic() < deadline, procs.log("recorder")
                time.sleep(0.05)
            for i in range(20):
                pub.publish(String(data=f"hello {i}"))
                time.sleep(0.02)
            time.sleep(0.3)
        finally:
            node.destroy_node()
            rclpy.try_shutdown(context=ctx)
        assert procs.interrupt("recorder") == 0, procs.log("recorder")
    b = open_bag(bag)
    assert b.counts()["/chatter"] == 20
    assert b.topics()["/chatter"] == "std_msgs/msg/String"
    assert [b.decode(m).data for m in b.messages(["/chatter"])][:2] == ["hello 0", "hello 1"]


@pytest.mark.parametrize(
    ("override", "named"),
    [
        ("compression:=gzip", "compression"),
        ("flush_period:=1", "flush_period"),  # an int for a double
        ("queue_depth:=0", "queue_depth"),
        ("topic:=['/x']", "topic"),  # unknown (rclpy would ignore it)
    ],
)
def test_recorder_refuses_bad_parameters_with_one_line_naming_them(
        tmp_path: Path, override: str, named: str) -> None:
    bag = tmp_path / "never.mcap"
    cmd = node_cmd("recorder", "-p", f"output:={bag}", "-p", override)
    env = ros_env(random_domain())
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=30)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert f"'{named}'" in lines[0] and ifc.RECORDER_NODE in lines[0]
    assert not bag.exists()


@pytest.mark.parametrize(
    ("text", "ns"),
    [
        ("{}\n", "/"),  # an empty file
        (f"{ifc.SIM_NODE}:\n  ros__parameters:\n    output: x.mcap\n", "/"),  # another node's
        (f"/uav2/{ifc.RECORDER_NODE}:\n  ros__parameters:\n    compression: lz4\n",
         "/uav1"),  # this node under another namespace
    ],
)
def test_recorder_refuses_a_params_file_that_sets_nothing_for_it(
        tmp_path: Path, text: str, ns: str) -> None:
    bag = tmp_path / "never.mcap"
    params = tmp_path / "p.yaml"
    params.write_text(text)
    cmd = node_cmd("recorder", "-r", f"__ns:={ns}", "--params-file", str(params),
                   "-p", f"output:={bag}")
    r = subprocess.run(cmd, env=ros_env(random_domain()), capture_output=True, text=True,
                       timeout=30)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    fqn = ifc.fully_qualified(ifc.RECORDER_NODE, ns)
    assert str(params) in lines[0] and f"sets no parameter of node {fqn}" in lines[0]
    assert ifc.params_key(ifc.RECORDER_NODE) in lines[0]
    assert not bag.exists()


def test_schema_text_is_rosbag2s_msg_concatenation() -> None:
    from msg_bridge.encoding import full_definition, msg_text

    text = full_definition("geometry_msgs/msg/PoseStamped")
    parts = text.split("\n" + "=" * 80 + "\n")
    assert parts[0] == msg_text("geometry_msgs/msg/PoseStamped")
    names = [p.split("\n", 1)[0] for p in parts[1:]]
    # depth-first, dependencies of each definition in sorted order, each once
    assert names == ["MSG: geometry_msgs/Pose", "MSG: geometry_msgs/Point",
                     "MSG: geometry_msgs/Quaternion", "MSG: std_msgs/Header",
                     "MSG: builtin_interfaces/Time"]
    for p in parts[1:]:
        name, body = p.split("\n", 1)
        assert body == msg_text(name.removeprefix("MSG: "))


def test_sigkilled_recorder_leaves_its_complete_chunks_readable(tmp_path: Path) -> None:
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    from mcap.records import Message
    from mcap.stream_reader import StreamReader
    from rclpy.serialization import deserialize_message
    from rosbags.highlevel import AnyReader

    bag = tmp_path / "killed.mcap"
    with processes(tmp_path) as procs:
        start_recorder(procs, bag, "flush_period:=0.2")
        start_responder(procs)
        start_sim(procs, 20.0, "mode:=realtime", recorder=True)
        # wait (bounded) until a few chunks have reached the disk, then kill -9 mid-flight
        deadline = time.monotonic() + 60.0
        while not (bag.exists() and bag.stat().st_size > 20_000):
            assert time.monotonic() < deadline, procs.log("recorder")
            assert procs.procs["sim"].poll() is None, procs.log("sim")
            time.sleep(0.05)
        procs.procs["recorder"].kill()
        procs.procs["recorder"].wait()
        assert procs.procs["sim"].poll() is None  # killed mid-flight

    # no footer, no summary: the indexed readers refuse it
    with pytest.raises(Exception):  # noqa: B017  (each reader raises its own type)
        with bag.open("rb") as f:
            list(make_reader(f).iter_messages())
    with pytest.raises(Exception):  # noqa: B017
        with AnyReader([bag]) as r:
            list(r.messages())

    # tolerant: read records in order, CRC-checked, until the truncated tail
    from quadnn_ros.nodes.recorder import message_class

    schemas, channels, messages, error = {}, {}, Counter(), ""
    with bag.open("rb") as f:
        try:
            for rec in StreamReader(f, validate_crcs=True).records:
                if type(rec).__name__ == "Schema":
                    schemas[rec.id] = rec.name
                elif type(rec).__name__ == "Channel":
                    channels[rec.id] = (rec.topic, schemas[rec.schema_id])
                elif isinstance(rec, Message):
                    topic, type_name = channels[rec.channel_id]
                    deserialize_message(rec.data, message_class(type_name))
                    messages[topic] += 1
        except (McapError, EOFError, ValueError) as exc:
            error = type(exc).__name__
    size = bag.stat().st_size
    print(f"\nSIGKILLed recorder: {size} bytes on disk, {sum(messages.values())} messages "
          f"readable ({dict(messages)}); reading stopped at the tail with {error or 'no error'}")
    assert messages[bag_name(ifc.POSE)] > 0 and messages[bag_name(ifc.GROUND_TRUTH)] > 0
    assert messages[ifc.CLOCK.name] > 0

    # every complete chunk on disk is readable: count the messages chunk by chunk up to the
    # first incomplete record, and compare with what the bag tools keep and recover
    from mcap.stream_reader import breakup_chunk

    in_chunks = 0
    with bag.open("rb") as f:
        try:
            for rec in StreamReader(f, emit_chunks=True, validate_crcs=True).records:
                if type(rec).__name__ == "Chunk":
                    in_chunks += sum(isinstance(r, Message) for r in breakup_chunk(rec, True))
        except (McapError, EOFError, ValueError):
            pass
    from msg_bridge.bag import BagError, open_bag, recover

    with pytest.raises(BagError, match="truncated"):
        open_bag(bag)
    kept = open_bag(bag, tolerant=True)
    assert len(kept) == in_chunks == sum(messages.values())
    fixed = tmp_path / "recovered.mcap"
    assert recover(bag, fixed).messages == in_chunks
    with AnyReader([fixed]) as r:
        assert sum(1 for _ in r.messages()) == in_chunks


if __name__ == "__main__":
    if sys.argv[1:2] == ["responder"]:
        sys.exit(responder_main(sys.argv[2], *sys.argv[3:5]))
    if sys.argv[1:2] == ["silent"]:
        sys.exit(silent_main())
    sys.exit(f"usage: {sys.argv[0]} responder OUT.json | silent")
