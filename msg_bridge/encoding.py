"""rosbag2's MCAP encoding: ``ros2msg`` schema texts and a writer that lays files out like it.

What ``ros2 bag record -s mcap`` writes (docs/design.md 7): profile ``ros2``; one schema per
message type with encoding ``ros2msg`` whose text is the type's ``.msg`` file followed by its
dependencies, each after a line of 80 ``=`` and ``MSG: pkg/Name``, in rosbag2's order
(:func:`full_definition`); message encoding ``cdr``; channel metadata ``offered_qos_profiles``.
The ``.msg`` files are those the ROS wheels ship under ``share/<pkg>/msg/`` (:func:`share_dirs`).
:class:`BagWriter` is the writer of the recorder node and of ``quadnn sim --mcap``; the reading
side is :mod:`msg_bridge.bag`.
"""

from __future__ import annotations

import os
import re
import struct
import sys
from pathlib import Path
from typing import BinaryIO

from mcap.writer import CompressionType, Writer

#: Metadata records quadnn writes: ``ros_parameters:<node>`` (a node's parameters, see the
#: recorder) and ``quadnn_run`` (the run's description).
PARAMETERS_RECORD = "ros_parameters:"
RUN_RECORD = "quadnn_run"

#: Chunk compressions by name.
COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}

_SEPARATOR = "=" * 80
# rosbag2's dependency scan of a .msg text (rosbag2_cpp LocalMessageDefinitionSource).
_MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64", "string", "wstring",
})


def share_dirs() -> list[Path]:
    """Prefixes searched for ``share/<pkg>/msg/<Name>.msg``: the venv, then the ament path."""
    roots = [os.environ.get("VIRTUAL_ENV", ""), sys.prefix,
             *os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)]
    out: list[Path] = []
    for r in roots:
        if r and (Path(r) / "share").is_dir() and Path(r) / "share" not in out:
            out.append(Path(r) / "share")
    return out


def _split_type(name: str) -> tuple[str, str]:
    """``pkg/msg/Name`` or ``pkg/Name`` -> ``(pkg, Name)``."""
    parts = name.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise ValueError(f"not a message type name: {name!r}")


def msg_text(type_name: str, shares: list[Path] | None = None) -> str:
    """The ``.msg`` file of ``type_name``, verbatim."""
    pkg, name = _split_type(type_name)
    for share in shares or share_dirs():
        p = share / pkg / "msg" / f"{name}.msg"
        if p.is_file():
            return p.read_text()
    raise FileNotFoundError(f"no {pkg}/msg/{name}.msg under {', '.join(map(str, shares or []))}"
                            if shares else f"no {pkg}/msg/{name}.msg in share/ of the prefixes")


def msg_dependencies(text: str, package: str) -> list[str]:
    """Field types of a ``.msg`` text as ``pkg/Name``, sorted (rosbag2 keeps a ``std::set``)."""
    deps = set()
    for m in _MSG_FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in _PRIMITIVES:
            continue
        deps.add(t if "/" in t else f"{package}/{t}")
    return sorted(deps)


def full_definition(type_name: str, shares: list[Path] | None = None) -> str:
    """The ``ros2msg`` schema text of ``type_name``, as rosbag2 concatenates it.

    The root text comes first; each dependency not seen yet follows depth-first (sorted within
    a level) as ``"\\n" + 80 '=' + "\\nMSG: pkg/Name\\n" + its text``.
    """
    seen: set[str] = set()

    def append(name: str) -> str:
        pkg, _ = _split_type(name)
        text = msg_text(name, shares)
        out = text
        for dep in msg_dependencies(text, pkg):
            if dep not in seen:
                seen.add(dep)
                out += f"\n{_SEPARATOR}\nMSG: {dep}\n" + append(dep)
        return out

    return append(type_name)


def header_stamp_ns(data: bytes) -> int | None:
    """``header.stamp`` of a CDR message whose first field is a Header (ns), from the bytes."""
    if len(data) < 12:
        return None
    fmt = "<iI" if data[1] & 1 else ">iI"  # encapsulation 0x0001 CDR_LE, 0x0000 CDR_BE
    sec, nsec = struct.unpack_from(fmt, data, 4)
    return max(0, int(sec) * 1_000_000_000 + int(nsec))



class BagWriter:
    """A rosbag2-style MCAP file being written (profile ``ros2``, ``cdr`` messages).

    Parameters
    ----------
    f : binary file open for writing (not closed here).
    compression : ``zstd | lz4 | none``.
    chunk_size : uncompressed bytes after which a chunk is closed.
    library : the header's library string.
    shares : where to look for ``.msg`` files (default :func:`share_dirs`).
    """

    def __init__(self, f: BinaryIO, *, compression: str = "zstd", chunk_size: int = 1 << 20,
                 library: str = "quadnn", shares: list[Path] | None = None) -> None:
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression {compression!r} is not one of "
                             f"{', '.join(COMPRESSIONS)}")
        self.shares = share_dirs() if shares is None else shares
        self.writer = Writer(f, chunk_size=chunk_size, compression=COMPRESSIONS[compression])
        self.writer.start(profile="ros2", library=library)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.counts: dict[str, int] = {}

    def has_channel(self, topic: str) -> bool:
        return topic in self._channels

    def channel(self, topic: str, type_name: str, *, offered_qos: str = "") -> int:
        """Register ``topic`` (once) with its type's schema; ``offered_qos`` is rosbag2's YAML
        of the publishers' QoS profiles (empty if unknown)."""
        if topic in self._channels:
            return self._channels[topic]
        if type_name not in self._schemas:
            self._schemas[type_name] = self.writer.register_schema(
                name=type_name, encoding="ros2msg",
                data=full_definition(type_name, self.shares).encode())
        cid = self.writer.register_channel(
            topic=topic, message_encoding="cdr", schema_id=self._schemas[type_name],
            metadata={"offered_qos_profiles": offered_qos})
        self._channels[topic] = cid
        self.counts[topic] = 0
        return cid

    def write(self, topic: str, type_name: str, data: bytes, log_time: int,
              publish_time: int | None = None) -> None:
        """One CDR message; ``publish_time`` defaults to the ``header.stamp`` in ``data`` for
        stamped types as rosbag2 does, else ``log_time`` (both ns)."""
        cid = self.channel(topic, type_name)
        self.writer.add_message(channel_id=cid, log_time=int(log_time), data=bytes(data),
                                publish_time=int(log_time if publish_time is None
                                                 else publish_time),
                                sequence=self.counts[topic])
        self.counts[topic] += 1

    def write_message(self, topic: str, type_name: str, msg: object, log_time: int,
                      publish_time: int | None = None) -> None:
        """:meth:`write` of a generated message object, serialised to CDR with rclpy."""
        from rclpy.serialization import serialize_message

        self.write(topic, type_name, serialize_message(msg), log_time, publish_time)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self.writer.add_metadata(name, data)

    def flush(self) -> None:
        """Close the open chunk (what is on disk is then readable after a crash)."""
        self.writer.flush()  # type: ignore[no-untyped-call]

    def finish(self) -> None:
        """Write the summary and footer (the file object stays open)."""
        self.writer.finish()  # type: ignore[no-untyped-call]


__all__ = ["COMPRESSIONS", "PARAMETERS_RECORD", "RUN_RECORD", "BagWriter", "full_definition",
           "header_stamp_ns", "msg_dependencies", "msg_text", "share_dirs"]
