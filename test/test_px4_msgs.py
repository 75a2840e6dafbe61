"""The built px4_msgs package equals the vendored .msg files of PX4 1.16 (interfaces/px4_msgs).

Each generated class must carry exactly the fields, in order and with the types, that the .msg
file declares (the DDS type is px4_msgs::msg::dds_::<Name>_: a field missing or out of place
garbles every message silently), and survive a CDR round trip through rclpy's serializer.
"""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

from msg_bridge import interfaces as ifc

pytestmark = pytest.mark.ros
pytest.importorskip("rclpy")
px4_msg = pytest.importorskip("px4_msgs.msg", reason="px4_msgs not built (make venv builds it)")

MSG_DIR = Path(__file__).resolve().parents[1] / "interfaces" / "px4_msgs" / "msg"
MESSAGES = sorted(p.stem for p in MSG_DIR.glob("*.msg"))

# .msg primitive -> rosidl_generator_py's name in get_fields_and_field_types()
_PY_NAMES = {"bool": "boolean", "byte": "octet", "char": "uint8", "float32": "float",
             "float64": "double"}
_FIELD = re.compile(r"^([A-Za-z][\w/]*)(\[(\d*)\])?\s+([a-z]\w*)\s*(#.*)?$")


def parse_msg(path: Path, *, generated: bool = False) -> list[tuple[str, str]]:
    """(name, type) of every field of a .msg file, in order, constants skipped; the types as
    written, or (``generated``) as rosidl_generator_py names them."""
    out = []
    for raw in path.read_text().splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line or "=" in line:
            continue
        m = _FIELD.match(line)
        assert m, f"{path.name}: cannot parse {raw!r}"
        base, bracket, size, name = m.group(1), m.group(2), m.group(3), m.group(4)
        t = _PY_NAMES.get(base, base) if generated else base
        if bracket:
            t = f"{t}[{size}]" if size else f"sequence<{t}>"
        out.append((name, t))
    return out


def test_the_package_holds_the_messages_quadnn_uses() -> None:
    want = {"OffboardControlMode", "VehicleRatesSetpoint", "VehicleThrustSetpoint",
            "VehicleTorqueSetpoint", "VehicleCommand", "VehicleCommandAck", "VehicleStatus",
            "VehicleOdometry", "TrajectorySetpoint"}
    assert want <= set(MESSAGES)
    cmake = (MSG_DIR.parent / "CMakeLists.txt").read_text()
    assert sorted(re.findall(r"msg/(\w+)\.msg", cmake)) == MESSAGES


@pytest.mark.parametrize("name", MESSAGES)
def test_generated_fields_equal_the_vendored_msg_file(name: str) -> None:
    cls = getattr(px4_msg, name)
    assert list(cls.get_fields_and_field_types().items()) == parse_msg(MSG_DIR / f"{name}.msg",
                                                                     generated=True)


def test_the_field_lists_are_px4_1_16s() -> None:
    # A few layouts written out from PX4 1.16 (px4_msgs release/1.16): the parser reading the
    # vendored files must see them, so a file edited by mistake fails here too.
    assert parse_msg(MSG_DIR / "VehicleRatesSetpoint.msg") == [
        ("timestamp", "uint64"), ("roll", "float32"), ("pitch", "float32"),
        ("yaw", "float32"), ("thrust_body", "float32[3]"), ("reset_integral", "bool")]
    for name in ("VehicleThrustSetpoint", "VehicleTorqueSetpoint"):
        assert parse_msg(MSG_DIR / f"{name}.msg") == [
            ("timestamp", "uint64"), ("timestamp_sample", "uint64"), ("xyz", "float32[3]")]
    cmd = dict(parse_msg(MSG_DIR / "VehicleCommand.msg"))
    assert (cmd["param5"], cmd["param7"], cmd["source_component"],
            cmd["target_component"]) == ("float64", "float32", "uint16", "uint8")
    status = [n for n, _ in parse_msg(MSG_DIR / "VehicleStatus.msg")]
    assert len(status) == 39 and status[:4] == ["timestamp", "armed_time", "takeoff_time",
                                                 "arming_state"]
    assert "avoidance_system_required" not in status  # removed with MESSAGE_VERSION 1
    assert px4_msg.VehicleStatus.MESSAGE_VERSION == 1
    assert px4_msg.VehicleStatus.NAVIGATION_STATE_OFFBOARD == 14
    assert px4_msg.VehicleCommand.VEHICLE_CMD_DO_SET_MODE == 176
    assert px4_msg.VehicleCommand.VEHICLE_CMD_COMPONENT_ARM_DISARM == 400


def test_topic_names_carry_the_release_s_version_suffix() -> None:
    # 1.16: a message with MESSAGE_VERSION = N > 0 is published on <topic>_vN.
    for topic in ifc.PX4_TOPICS:
        pkg, _, name = topic.type.split("/")
        assert pkg == "px4_msgs" and name in MESSAGES, topic
        version = getattr(getattr(px4_msg, name), "MESSAGE_VERSION", 0)
        assert topic.name.endswith(f"_v{version}") == (version > 0), topic.name
    assert ifc.PX4_VEHICLE_STATUS.name == "/fmu/out/vehicle_status_v1"


def _filled(cls: type) -> object:
    msg = cls()
    for i, (field, t) in enumerate(cls.get_fields_and_field_types().items()):
        value: object
        if t == "boolean":
            value = i % 2 == 0
        elif t.startswith("float") and "[" in t:
            n = int(t[t.index("[") + 1:-1])
            value = [0.5 * (i + k) for k in range(n)]
        elif t.startswith(("float", "double")):
            value = 0.25 * i
        elif t.startswith("int"):
            value = -i
        else:
            value = i + 1
        setattr(msg, field, value)
    return msg


@pytest.mark.parametrize("name", MESSAGES)
def test_serialize_deserialize_round_trip(name: str) -> None:
    from rclpy.serialization import deserialize_message, serialize_message

    cls = getattr(importlib.import_module("px4_msgs.msg"), name)
    msg = _filled(cls)
    data = serialize_message(msg)
    back = deserialize_message(data, cls)
    assert back == msg
    # the same size again, and the same message; not the same bytes: CDR's alignment padding
    # is not zeroed by the serializer (seen: one byte of VehicleOdometry's padding differed)
    again = serialize_message(back)
    assert len(again) == len(data) and deserialize_message(again, cls) == msg
