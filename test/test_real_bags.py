"""A lab's bags: rosbag2 folders, bare ``.db3`` files, foreign and namespaced topics.

Every bag here is written by ``rosbags``' own rosbag2 writer (sqlite3 or MCAP storage) from the
golden ``nn`` flight (:data:`test_bags.GOLDEN`): the same messages with their receive times, so
what the tools compute from them must equal what they compute from the golden MCAP itself. The
mocap-only bag holds just the golden poses, moved to a mocap driver's topic.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from test_bags import GOLDEN, error_line, quadnn

from msg_bridge import interfaces as ifc

pytest.importorskip("rclpy")
rosbags = pytest.importorskip("rosbags")

MOCAP_DRIVER_TOPIC = "/vrpn_mocap/uav/pose"
SS = "5"  # s: the golden flights last 10 s


def bag_name(topic: ifc.Topic) -> str:
    """A quadnn topic as a root-namespace node records it."""
    return ifc.resolve(topic.name)


def write_rosbag2(src: Path, dst: Path, *, storage: str = "sqlite3",
                  rename: Callable[[str], str | None] = lambda t: t) -> Path:
    """``src`` (MCAP) rewritten by rosbags as a rosbag2 folder ``dst``; ``rename(topic)`` gives
    the new name, ``None`` drops the topic."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from msg_bridge.bag import open_bag

    store = get_typestore(Stores.ROS2_JAZZY)
    bag = open_bag(src)
    plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}[storage]
    with Writer(dst, version=9, storage_plugin=plugin) as w:
        conns: dict[str, Any] = {}
        for m in bag.messages():
            name = rename(m.topic)
            if name is None:
                continue
            if name not in conns:
                conns[name] = w.add_connection(name, m.type_name, typestore=store)
            w.write(conns[name], m.log_time, m.data)
    return dst


def metrics_json(capsys: pytest.CaptureFixture[str], *args: Any) -> tuple[dict[str, Any], str]:
    assert quadnn("metrics", *args) == 0
    out = capsys.readouterr()
    return json.loads(out.out), out.err


@pytest.fixture(scope="module")
def golden_metrics() -> dict[str, Any]:
    from quadnn_tools.flight_bag import bag_metrics

    return bag_metrics(GOLDEN["nn"], ss_start=float(SS))


TRACKING = ("ss_mean_err_m", "ss_std_err_m", "rmse_m", "max_err_m", "mean_err_m",
            "d_hat_corr_xyz", "max_theta_norm")


@pytest.mark.parametrize("kind", ["folder-sqlite3", "folder-mcap", "db3"])
def test_rosbag2_folders_and_db3_files_give_the_golden_metrics_info_and_plot(
        kind: str, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        golden_metrics: dict[str, Any]) -> None:
    # given the golden flight as rosbags writes it: a folder, or its bare .db3 file
    folder = write_rosbag2(GOLDEN["nn"], tmp_path / "flight",
                           storage="mcap" if kind == "folder-mcap" else "sqlite3")
    assert (folder / "metadata.yaml").is_file()
    bag = folder
    if kind == "db3":
        (db3,) = folder.glob("*.db3")
        bag = tmp_path / "alone.db3"
        shutil.copy(db3, bag)

    # then info names the storage and every topic with the golden counts
    assert quadnn("bag", "info", bag) == 0
    info = capsys.readouterr().out
    storage = {"folder-sqlite3": "rosbag2 folder (sqlite3)", "folder-mcap":
               "rosbag2 folder (mcap)", "db3": "sqlite3 .db3"}[kind]
    assert info.startswith(f"{bag}: {storage}"), info
    from msg_bridge.bag import open_bag

    for topic, n in open_bag(GOLDEN["nn"]).counts().items():
        assert any(line.split()[:1] == [topic] and line.split()[-1] == str(n)
                   for line in info.splitlines()), (topic, info)
    assert f"poses on {bag_name(ifc.POSE)}: 1001 over 10.00 s, 100.0 Hz" in info

    # and the metrics are the golden MCAP's, row for row (stamps from the headers)
    m, _ = metrics_json(capsys, bag, "--ss-start", SS)
    assert m["bag"]["rows"] == golden_metrics["bag"]["rows"] == 449
    assert m["bag"]["storage"] == storage
    for key in TRACKING:
        assert m[key] == golden_metrics[key], key
    assert m["pose_stream"] == golden_metrics["pose_stream"]

    # and Fig. 5 is drawn
    png = tmp_path / "fig5.png"
    assert quadnn("plot", bag, "--out", png, "--ss-start", SS) == 0
    assert png.stat().st_size > 20_000


def test_a_mocap_driver_bag_gives_what_the_poses_tell_and_says_what_needs_commands(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # given only the golden poses, on a mocap driver's topic, in a rosbag2 folder
    bag = write_rosbag2(GOLDEN["nn"], tmp_path / "vrpn",
                        rename=lambda t: MOCAP_DRIVER_TOPIC if t == bag_name(ifc.POSE) else None)

    # when the default topics are asked for, the refusal names the topic and the way out
    assert quadnn("metrics", bag) == 2
    line = error_line(capsys)
    assert f"topic {bag_name(ifc.POSE)}: no messages" in line and bag_name(ifc.WRENCH) in line
    assert f"{MOCAP_DRIVER_TOPIC} (--pose-topic picks one)" in line
    assert quadnn("bag", "info", bag) == 0
    info = capsys.readouterr().out
    assert f"no poses on {bag_name(ifc.POSE)}" in info and MOCAP_DRIVER_TOPIC in info
    assert f"no commands on {bag_name(ifc.WRENCH)}" in info

    # then with --pose-topic: rate, intervals, gaps, noise (the sim's 0.2 mm and 0.1 deg) and
    # the estimator's rejections; the tracking metrics are absent, and a note says why
    m, err = metrics_json(capsys, bag, "--pose-topic", MOCAP_DRIVER_TOPIC)
    ps = m["pose_stream"]
    assert ps["topic"] == MOCAP_DRIVER_TOPIC and ps["poses"] == 1001
    assert ps["rate_hz"] == pytest.approx(100.0, rel=1e-9)
    assert ps["gaps"] == {"threshold_s": 0.1, "count": 0, "longest_s": 0.0, "missing_poses": 0}
    assert ps["noise"]["position_mm"] == pytest.approx([0.2] * 3, rel=0.15)
    assert ps["noise"]["attitude_deg"] == pytest.approx([0.1] * 3, rel=0.15)
    assert ps["estimator_rejections"] == {}
    assert "ss_mean_err_m" not in m
    assert f"no messages on {bag_name(ifc.WRENCH)}" in err
    assert "need the controller's commands" in err
    assert quadnn("bag", "info", bag, "--pose-topic", MOCAP_DRIVER_TOPIC) == 0
    assert f"poses on {MOCAP_DRIVER_TOPIC}: 1001 over 10.00 s, 100.0 Hz" in \
        capsys.readouterr().out
    png = tmp_path / "poses.png"
    assert quadnn("plot", bag, "--out", png, "--pose-topic", MOCAP_DRIVER_TOPIC) == 0
    assert png.stat().st_size > 20_000
    assert "Fig. 5 need" in capsys.readouterr().err


def test_a_gap_and_a_duplicate_in_the_poses_are_counted(tmp_path: Path) -> None:
    # given the golden poses with 20 frames (0.2 s) cut out and one frame sent twice
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    from msg_bridge.bag import open_bag
    from quadnn_tools.flight_bag import pose_stream

    src = open_bag(GOLDEN["nn"])
    poses = list(src.messages([bag_name(ifc.POSE)]))
    kept = poses[:300] + poses[320:500] + [poses[499]] + poses[500:]
    store = get_typestore(Stores.ROS2_JAZZY)
    with Writer(tmp_path / "cut", version=9) as w:
        c = w.add_connection(MOCAP_DRIVER_TOPIC, ifc.POSE.type, typestore=store)
        for m in kept:
            w.write(c, m.log_time, m.data)
    ps = pose_stream(open_bag(tmp_path / "cut"), MOCAP_DRIVER_TOPIC)
    assert ps["poses"] == 1001 - 20 + 1
    assert ps["gaps"]["count"] == 1 and ps["gaps"]["longest_s"] == pytest.approx(0.21)
    assert ps["gaps"]["missing_poses"] == 20
    assert ps["estimator_rejections"] == {"gap": 1, "duplicate": 1}


def test_a_namespaced_flight_is_read_under_its_namespace(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        golden_metrics: dict[str, Any]) -> None:
    # given the golden flight with every topic under /uav1 (a vehicle started in a namespace)
    bag = write_rosbag2(GOLDEN["nn"], tmp_path / "uav1",
                        rename=lambda t: f"/uav1{t}" if t != bag_name(ifc.CLOCK) else t)
    # when read without options, the one namespace that has the topics is found; with
    # --namespace it is named
    for args in ((), ("--namespace", "uav1")):
        m, _ = metrics_json(capsys, bag, *args, "--ss-start", SS)
        for key in TRACKING:
            assert m[key] == golden_metrics[key], (args, key)
    # a namespace that does not have them is refused naming the one that does
    assert quadnn("metrics", bag, "--namespace", "uav2") == 2
    line = error_line(capsys)
    assert "/uav2/mocap/pose: no messages" in line and "or --namespace uav1)" in line
    # explicit topics: absolute as given, relative under the namespace
    m2, _ = metrics_json(capsys, bag, "--namespace", "/uav1", "--pose-topic", ifc.POSE.name,
                         "--wrench-topic", f"/uav1{bag_name(ifc.WRENCH)}", "--ss-start", SS)
    assert m2["ss_mean_err_m"] == golden_metrics["ss_mean_err_m"]
    assert m2["pose_stream"]["topic"] == f"/uav1{bag_name(ifc.POSE)}"

    # and replay --check recomputes every command of it (no MCAP metadata in a rosbag2
    # folder: the parameters come from the golden bag's params file)
    params = tmp_path / "flown.yaml"
    assert quadnn("bag", "params", GOLDEN["nn"], params) == 0
    capsys.readouterr()
    assert quadnn("replay", bag, "--check", "--params", params, "--namespace", "uav1") == 0
    out = capsys.readouterr().out
    assert "PASS" in out and "450 commands" in out, out


@pytest.mark.parametrize(("args", "named"), [
    (("--pose-topic", "/vrpn mocap"), "--pose-topic"),
    (("--wrench-topic", "cmd//wrench"), "--wrench-topic"),
    (("--namespace", "1uav"), "--namespace"),
])
def test_a_topic_option_that_is_not_a_ros_name_is_refused_naming_it(
        args: tuple[str, str], named: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert quadnn("metrics", GOLDEN["nn"], *args) == 2
    line = error_line(capsys)
    assert f"'{named}'" in line and repr(args[1]) in line and "not a ROS name" in line


def test_a_folder_without_metadata_and_a_foreign_file_are_refused_saying_what_is_expected(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "loose"
    folder.mkdir()
    shutil.copy(GOLDEN["nn"], folder / "flight.mcap")
    assert quadnn("metrics", folder) == 2
    line = error_line(capsys)
    assert str(folder) in line and "without metadata.yaml" in line and "flight.mcap" in line
    broken = write_rosbag2(GOLDEN["nn"], tmp_path / "broken")
    (broken / "metadata.yaml").write_text("just: text\n")
    assert quadnn("bag", "info", broken) == 2
    line = error_line(capsys)
    assert "metadata.yaml" in line and "rosbag2_bagfile_information" in line
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    assert quadnn("plot", text, "--out", tmp_path / "x.png") == 2
    line = error_line(capsys)
    assert str(text) in line and "not a bag" in line and ".db3" in line
    assert not (tmp_path / "x.png").exists()


def test_replay_check_topic_options_are_refused_for_playback(
        capsys: pytest.CaptureFixture[str]) -> None:
    assert quadnn("replay", GOLDEN["nn"], "--pose-topic", MOCAP_DRIVER_TOPIC) == 2
    assert "--pose-topic only apply with --check" in error_line(capsys)
