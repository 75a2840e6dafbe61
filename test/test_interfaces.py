"""The interfaces declared once (msg_bridge.interfaces) and what is built from them.

The plain QoS descriptions and their rclpy profiles, the controller's ``topics.*`` parameters
as the replay check validates them, and the recorder's parameter dataclass.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from msg_bridge import interfaces as ifc
from quadnn_core.config import ConfigError, from_mapping, specs


def test_the_interfaces_module_imports_without_rclpy() -> None:
    # Given a fresh interpreter, when the module is imported, then rclpy was not loaded (the
    # launch file and the ROS-free tools read it).
    code = "import sys, msg_bridge.interfaces; print('rclpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "False"


def test_the_topics_carry_the_qos_of_docs_design_section_7() -> None:
    # pose in: best effort, keep-last 10; wrench out: reliable, keep-last 1; the sim's
    # outputs and the clock: reliable; all volatile
    assert (ifc.POSE.qos.reliability, ifc.POSE.qos.depth) == (ifc.BEST_EFFORT, 10)
    assert (ifc.WRENCH.qos.reliability, ifc.WRENCH.qos.depth) == (ifc.RELIABLE, 1)
    for t in (ifc.GROUND_TRUTH, ifc.DISTURBANCE, ifc.CLOCK, ifc.PARAMETER_EVENTS, ifc.TICK,
              ifc.SIM_STATUS, ifc.GOAL, ifc.TRAJECTORY, ifc.REQUESTS):
        assert t.qos.reliability == ifc.RELIABLE, t.name
    assert {t.qos.durability for t in ifc.TOPICS} == {ifc.VOLATILE}
    assert len({t.name for t in ifc.TOPICS}) == len(ifc.TOPICS) == 14
    assert all(ifc.by_name(t.name) is t for t in ifc.TOPICS) and ifc.by_name("/chatter") is None
    # ... a resolved name finds its topic, in the root namespace or under one
    assert ifc.by_name(ifc.resolve(ifc.POSE.name)) is ifc.POSE
    assert ifc.by_name(ifc.resolve(ifc.WRENCH.name, "/uav1")) is ifc.WRENCH


def test_topic_names_are_relative_but_the_clock_and_parameter_events_are_global() -> None:
    # Given the interfaces, then a namespace moves every vehicle topic and no global one
    globals_ = {ifc.CLOCK, ifc.PARAMETER_EVENTS}
    assert all(t.name.startswith("/") == (t in globals_) for t in ifc.TOPICS)
    assert ifc.resolve(ifc.POSE.name) == "/" + ifc.POSE.name  # what bags have always carried
    assert ifc.resolve(ifc.POSE.name, "/uav1") == "/uav1/" + ifc.POSE.name
    assert ifc.resolve(ifc.CLOCK.name, "/uav1") == ifc.CLOCK.name
    node = ifc.CONTROLLER_NODE
    assert ifc.fully_qualified(node, "/uav1") == f"/uav1/{node}"
    assert ifc.namespace_of(f"/uav1/{node}") == "/uav1"
    assert ifc.namespace_of(ifc.fully_qualified(node)) == "/"


def test_a_bag_topic_is_found_in_the_root_namespace_or_under_exactly_one() -> None:
    pose = ifc.POSE.name
    root = [ifc.resolve(pose), ifc.CLOCK.name]
    assert ifc.find_topic(root, pose) == ifc.resolve(pose)
    assert ifc.find_topic([ifc.resolve(pose, "/uav2")], pose) == ifc.resolve(pose, "/uav2")
    assert ifc.find_topic([ifc.resolve(pose, "/uav2")], ifc.resolve(pose)) is None  # exact
    assert ifc.find_topic(root, ifc.WRENCH.name) is None
    both = [ifc.resolve(pose, "/uav1"), ifc.resolve(pose, "/uav2")]
    with pytest.raises(ValueError, match=", ".join(both)):
        ifc.find_topic(both, pose)


_C, _S = ifc.CONTROLLER_NODE, ifc.SIM_NODE


@pytest.mark.parametrize(("key", "fqn", "applies"), [
    (_C, f"/{_C}", True),
    (_C, f"/uav1/{_C}", False),  # rcl: a key without '/' is in the root namespace
    (f"/**/{_C}", f"/uav1/{_C}", True),
    (f"/**/{_C}", f"/{_C}", True),
    (f"/**/{_C}", f"/a/b/{_C}", True),
    ("/**", f"/uav1/{_S}", True),
    (f"/*/{_C}", f"/uav1/{_C}", True),
    (f"/*/{_C}", f"/{_C}", False),
    (f"/uav1/{_C}", f"/uav2/{_C}", False),
    (f"/**/{_S}", f"/uav1/{_C}", False),
])
def test_params_file_keys_match_node_names_as_rcl_does(key: str, fqn: str, applies: bool) -> None:
    assert ifc.key_matches(key, fqn) is applies
    assert ifc.params_key(_C) == f"/**/{_C}"


def test_the_controller_topic_parameters_default_to_the_interface_names() -> None:
    want = {"pose": ifc.POSE, "wrench": ifc.WRENCH, "reference": ifc.REFERENCE,
            "disturbance": ifc.DISTURBANCE_ESTIMATE, "status": ifc.STATUS, "tick": ifc.TICK,
            "goal": ifc.GOAL, "trajectory": ifc.TRAJECTORY, "requests": ifc.REQUESTS}
    got = {s.key: s.default for s in specs(ifc.TopicNames)}
    assert got == {k: t.name for k, t in want.items()}
    assert all(s.doc for s in specs(ifc.TopicNames))
    inputs = {ifc.POSE.name, ifc.GOAL.name, ifc.TRAJECTORY.name}
    assert {t.name for t in ifc.CONTROLLER_OUTPUTS} == set(got.values()) - inputs


@pytest.mark.parametrize(("kwargs", "fragment"), [
    ({"reliability": "sometimes", "depth": 1}, "reliability"),
    ({"reliability": ifc.RELIABLE, "depth": 0}, "depth"),
    ({"reliability": ifc.RELIABLE, "depth": 1, "durability": "forever"}, "durability"),
])
def test_a_qos_description_refuses_what_rclpy_has_no_policy_for(kwargs: dict[str, object],
                                                                fragment: str) -> None:
    with pytest.raises(ValueError, match=fragment):
        ifc.QoS(**kwargs)  # type: ignore[arg-type]


def test_the_rclpy_profiles_are_the_plain_descriptions() -> None:
    pytest.importorskip("rclpy")
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

    from quadnn_ros.qos import profile

    pose = profile(ifc.POSE)
    assert (pose.reliability, pose.history, pose.depth, pose.durability) == (
        ReliabilityPolicy.BEST_EFFORT, HistoryPolicy.KEEP_LAST, 10, DurabilityPolicy.VOLATILE)
    wrench = profile(ifc.WRENCH)
    assert (wrench.reliability, wrench.depth) == (ReliabilityPolicy.RELIABLE, 1)
    deep = profile(ifc.WRENCH, depth=50)  # a subscriber that keeps more
    assert (deep.reliability, deep.depth) == (ReliabilityPolicy.RELIABLE, 50)
    latched = profile(ifc.QoS(ifc.RELIABLE, 1, ifc.TRANSIENT_LOCAL))
    assert latched.durability == DurabilityPolicy.TRANSIENT_LOCAL


def test_replay_validates_recorded_topic_names_against_the_interface() -> None:
    from quadnn_tools.replay import parse_overrides, split_topics

    # Given recorded parameters with the controller's topics, then they name the topics and
    # the rest is left for the settings
    topics, rest = split_topics({"topics.pose": "/vicon/pose", "gains.beta": 0.5}, source="bag")
    assert topics == ifc.TopicNames(pose="/vicon/pose") and rest == {"gains.beta": 0.5}
    # ... a topics.* name the interface does not declare, or a non-string, is refused by name
    with pytest.raises(ConfigError, match=r"'topics\.posee': unknown parameter"):
        split_topics({"topics.posee": "/x"}, source="bag")
    with pytest.raises(ConfigError, match=r"'topics\.wrench': expected a string"):
        split_topics({"topics.wrench": 3}, source="bag")
    # ... and --set accepts them like any declared parameter
    assert parse_overrides(["topics.pose=/vicon/pose"]) == {"topics.pose": "/vicon/pose"}


def test_a_string_array_parameter_keeps_its_items_and_refuses_other_types() -> None:
    from dataclasses import dataclass

    from quadnn_core.config import param

    @dataclass(frozen=True)
    class Names:
        items: tuple[str, ...] = param(("a",), doc="names")

    (spec,) = specs(Names)
    assert (spec.kind, spec.length) == ("string_array", None)  # any length
    assert from_mapping(Names, {"items": ["x", "y", "z"]}).items == ("x", "y", "z")
    with pytest.raises(ConfigError, match="item 1 is 2, expected a string"):
        from_mapping(Names, {"items": ["x", 2]})


def test_the_recorder_parameters_are_one_dataclass_with_the_old_defaults_and_checks() -> None:
    pytest.importorskip("rclpy")
    from quadnn_ros.nodes.recorder import RecorderConfig

    cfg = RecorderConfig()
    assert cfg.topics == tuple(t.name for t in ifc.TOPICS)
    assert cfg.parameters_of == (ifc.CONTROLLER_NODE,)  # in the recorder's namespace
    assert (cfg.output, cfg.flush_period, cfg.chunk_size, cfg.queue_depth, cfg.compression) == (
        "flight.mcap", 1.0, 1 << 20, 10000, "zstd")
    assert (cfg.wait_for_publishers, cfg.wait_for_parameters, cfg.all_topics, cfg.metadata) == (
        ("",), False, False, "")
    for values, key in (({"compression": "gzip"}, "compression"),
                        ({"flush_period": -1.0}, "flush_period"),
                        ({"queue_depth": 0}, "queue_depth"),
                        ({"topics": []}, "topics"),
                        ({"topics": [ifc.POSE.name], "wait_for_publishers": [ifc.WRENCH.name]},
                         "wait_for_publishers")):
        with pytest.raises(ConfigError, match=f"'{key}'"):
            from_mapping(RecorderConfig, values, source=ifc.RECORDER_NODE)
    assert from_mapping(RecorderConfig, {"topics": [], "all_topics": True}).topics == ()
