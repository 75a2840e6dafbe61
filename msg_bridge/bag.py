"""Reading bags: rosbag2-style MCAP files, rosbag2 folders and sqlite3 ``.db3`` files.

What the recorder (:mod:`quadnn_ros.nodes.recorder`) writes is what ``ros2 bag record -s mcap``
writes (profile ``ros2``, ``ros2msg`` schemas, ``cdr`` messages, docs/design.md section 7). This
module reads such a file for the tools (``quadnn replay``, ``quadnn plot``, ``quadnn metrics``,
``quadnn bag``) with one rule: a bad file gives a :class:`BagError` naming the file, the topic
(where there is one) and the problem, never a traceback.

A lab's bags are read too (:func:`open_bag` tells them apart by content, not by name): a rosbag2
folder (``metadata.yaml`` and its ``.mcap`` or ``.db3`` files, what ``ros2 bag record`` writes)
and a bare sqlite3 ``.db3`` file, both through ``rosbags``. They hold no MCAP metadata records;
A folder of one uncompressed ``.mcap`` file is read as that file. In every bag the
``publish_time`` of a stamped type is its ``header.stamp`` (what the recorder writes there;
rosbag2 and rosbags store the send time), else the receive time or what the file holds.

- :func:`open_bag` reads the whole file once, in record order, checking every CRC. A complete
  file (footer and summary) is read as is. A file that ends early (a recorder killed by
  SIGKILL or a power cut) or is corrupt part-way is refused with how much of it is intact,
  unless ``tolerant``: then every record before the damage is kept (for the recorder's file:
  every complete chunk) and :attr:`Bag.damage` says where it stopped. :func:`recover` rewrites
  the intact part as a complete file that every MCAP reader opens (like ``mcap recover``).
- :meth:`Bag.messages` yields :class:`BagMessage` (raw CDR) in ``log_time`` order (stable:
  equal times keep file order); :meth:`Bag.decode` deserialises one with rclpy, refusing a
  type that is not installed or bytes that do not decode, with the topic and the message's
  index and time.
- Metadata records (the recorder stores the controller's parameters and the run's description
  there) are in :attr:`Bag.metadata`, ``name -> {key: value}``.

Times: ``log_time`` and ``publish_time`` are integer nanoseconds as in the file (the recorder's
node clock, and the ``header.stamp`` of stamped types).
"""

from __future__ import annotations

import importlib
import io
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.records import Channel, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from msg_bridge.encoding import header_stamp_ns

#: The MCAP magic that opens and closes a file.
MAGIC = b"\x89MCAP0\r\n"
#: What a sqlite3 database file (rosbag2's ``.db3`` storage) starts with.
SQLITE_MAGIC = b"SQLite format 3\x00"
#: The rosbag2 folder's description of its files.
ROSBAG2_METADATA = "metadata.yaml"


class BagError(Exception):
    """A bag that cannot be used as asked: ``str()`` names the file, topic and problem."""

    def __init__(self, path: Path | str, problem: str, topic: str | None = None) -> None:
        self.path = str(path)
        self.topic = topic
        self.problem = problem
        where = f"{self.path}: topic {topic}: " if topic else f"{self.path}: "
        super().__init__(where + problem)


@dataclass(frozen=True)
class BagMessage:
    """One recorded message: raw CDR ``data`` on ``topic`` of ROS type ``type_name``."""

    topic: str
    type_name: str
    log_time: int  # ns, receive time on the recorder's clock
    publish_time: int  # ns, header.stamp of stamped types (else as the file holds it)
    sequence: int
    data: bytes
    index: int  # position among the messages of its topic (0-based, file order)


@dataclass
class Bag:
    """A bag read into memory (see the module docstring)."""

    path: Path
    profile: str
    library: str
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    damage: str | None = None  # None: complete file; else where and why reading stopped
    storage: str = "MCAP"  # what was read: "MCAP", "rosbag2 folder (sqlite3)", "sqlite3 .db3"
    _messages: list[Message] = field(default_factory=list)

    # -- contents ------------------------------------------------------------------------------
    @property
    def complete(self) -> bool:
        return self.damage is None

    def topics(self) -> dict[str, str]:
        """Topic -> ROS type name (``pkg/msg/Name``) of every channel."""
        return {c.topic: self.schemas[c.schema_id].name if c.schema_id in self.schemas else ""
                for c in self.channels.values()}

    def counts(self) -> dict[str, int]:
        """Messages per topic."""
        out = {c.topic: 0 for c in self.channels.values()}
        for m in self._messages:
            out[self.channels[m.channel_id].topic] += 1
        return out

    def __len__(self) -> int:
        return len(self._messages)

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Messages in ``log_time`` order (file order for equal times), optionally filtered."""
        wanted = None if topics is None else set(topics)
        index: dict[int, int] = {}
        order = sorted(range(len(self._messages)), key=lambda i: self._messages[i].log_time)
        per_channel: dict[int, int] = {}
        for i, m in enumerate(self._messages):  # index = file order within the topic
            index[i] = per_channel.get(m.channel_id, 0)
            per_channel[m.channel_id] = index[i] + 1
        stamped = self._stamped_channels()
        for i in order:
            m = self._messages[i]
            ch = self.channels[m.channel_id]
            if wanted is not None and ch.topic not in wanted:
                continue
            schema = self.schemas.get(ch.schema_id)
            data = bytes(m.data)
            stamp = header_stamp_ns(data) if m.channel_id in stamped else None
            yield BagMessage(ch.topic, schema.name if schema else "", m.log_time,
                             m.publish_time if stamp is None else stamp, m.sequence, data,
                             index[i])

    def _stamped_channels(self) -> set[int]:
        """Channels of stamped types: their ``publish_time`` is read as ``header.stamp`` (what
        the recorder writes there; rosbag2 and rosbags store the send time)."""
        out = set()
        for cid, ch in self.channels.items():
            schema = self.schemas.get(ch.schema_id)
            if schema is not None and stamped_type(schema.name,
                                                   schema.data.decode(errors="replace")):
                out.add(cid)
        return out

    def require(self, topic: str, what: str = "", *, hint: str = "") -> str:
        """The type of ``topic``; :class:`BagError` if the bag has no message on it (``hint``
        is appended to the message)."""
        types = self.topics()
        if topic not in types or self.counts().get(topic, 0) == 0:
            have = ", ".join(sorted(t for t, n in self.counts().items() if n)) or "none"
            need = f" ({what})" if what else ""
            raise BagError(self.path, f"no messages on this topic{need}; topics with messages: "
                                      f"{have}{'; ' + hint if hint else ''}", topic)
        return types[topic]

    def topics_of_type(self, type_name: str) -> list[str]:
        """Topics with messages whose type is ``type_name`` (``pkg/msg/Name`` or
        ``pkg/Name``), sorted."""
        want = type_name.replace("/msg/", "/")
        counts = self.counts()
        return sorted(t for t, ty in self.topics().items()
                      if counts.get(t, 0) and ty.replace("/msg/", "/") == want)

    def decode(self, msg: BagMessage) -> Any:
        """Deserialise ``msg`` with rclpy into its generated Python class."""
        if not msg.type_name:
            raise BagError(self.path, "message without a schema: its type is unknown", msg.topic)
        try:
            cls = message_class(msg.type_name)
        except (ImportError, AttributeError, ValueError):
            raise BagError(self.path, f"cannot decode type {msg.type_name!r}: no such message "
                                      "type is installed here", msg.topic) from None
        from rclpy.serialization import deserialize_message

        try:
            return deserialize_message(msg.data, cls)
        except Exception as exc:  # rclpy raises its own types for bad CDR
            raise BagError(self.path, f"message #{msg.index} (log_time {msg.log_time} ns) does "
                                      f"not decode as {msg.type_name}: {exc}",
                           msg.topic) from None


def has_header(cls: Any) -> bool:
    """Whether the first field of the generated message class is a ``std_msgs/Header``."""
    fields = list(cls.get_fields_and_field_types().items())
    return bool(fields) and fields[0][1] == "std_msgs/Header"


def stamped_type(type_name: str, definition: str = "") -> bool:
    """Whether ``type_name`` starts with a Header: from its installed class, else from the first
    field of its ``.msg`` ``definition``."""
    try:
        return has_header(message_class(type_name))
    except (ImportError, AttributeError, ValueError):
        pass
    for line in definition.splitlines():
        words = line.split("#", 1)[0].split()
        if words:
            return words[0] in ("Header", "std_msgs/Header", "std_msgs/msg/Header")
    return False


def message_class(type_name: str) -> Any:
    """The generated Python class of ``pkg/msg/Name`` (or ``pkg/Name``)."""
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        pkg, name = parts[0], parts[2]
    elif len(parts) == 2:
        pkg, name = parts
    else:
        raise ValueError(f"not a message type name: {type_name!r}")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


class _Counting(io.RawIOBase):
    """A file wrapper that knows how many bytes were consumed (to report where damage is)."""

    def __init__(self, f: io.BufferedReader) -> None:
        self._f = f
        self.pos = 0

    def readable(self) -> bool:
        return True

    def readinto(self, b: Any) -> int:
        n = self._f.readinto(b)
        self.pos += n or 0
        return n or 0


def open_bag(path: Path | str, *, tolerant: bool = False) -> Bag:
    """Read ``path``: an MCAP file, a rosbag2 folder or a ``.db3`` file (see the module
    docstring). Raises :class:`BagError`."""
    path = Path(path)
    if path.is_dir():
        return _open_folder(path, tolerant=tolerant)
    try:
        with path.open("rb") as f:
            head = f.read(len(SQLITE_MAGIC))
    except FileNotFoundError:
        raise BagError(path, "no such file or folder") from None
    except OSError as exc:
        raise BagError(path, f"cannot read: {exc.strerror or exc}") from None
    if head.startswith(MAGIC):
        return _open_mcap(path, tolerant=tolerant)
    if head == SQLITE_MAGIC:
        return _open_rosbags(path, "sqlite3 .db3")
    what = "empty file" if not head else f"starts with {head[:8]!r}"
    raise BagError(path, f"not a bag ({what}): expected an MCAP file, a rosbag2 sqlite3 .db3 "
                         f"file or a rosbag2 folder with {ROSBAG2_METADATA}")


def _open_folder(path: Path, *, tolerant: bool) -> Bag:
    """A rosbag2 folder: one plain ``.mcap`` as that file, anything else through rosbags."""
    import yaml

    meta_file = path / ROSBAG2_METADATA
    if not meta_file.is_file():
        inside = sorted(p.name for p in path.iterdir() if p.suffix in (".mcap", ".db3"))
        hint = f"; it holds {', '.join(inside)}: pass one of them" if inside else ""
        raise BagError(path, f"a folder without {ROSBAG2_METADATA}: not a rosbag2 bag{hint}")
    try:
        info = (yaml.safe_load(meta_file.read_text()) or {})["rosbag2_bagfile_information"]
        storage = str(info["storage_identifier"])
        files = [str(f) for f in info.get("relative_file_paths") or []]
        compressed = bool(info.get("compression_format"))
    except (yaml.YAMLError, KeyError, TypeError, OSError) as exc:
        raise BagError(meta_file, f"not a rosbag2 {ROSBAG2_METADATA} ({type(exc).__name__}: "
                                  f"{exc}); expected rosbag2_bagfile_information with "
                                  "storage_identifier and relative_file_paths") from None
    if storage == "mcap" and len(files) == 1 and files[0].endswith(".mcap") and not compressed:
        bag = _open_mcap(path / files[0], tolerant=tolerant)
        bag.path, bag.storage = path, "rosbag2 folder (mcap)"
        return bag
    return _open_rosbags(path, f"rosbag2 folder ({storage})")


def _open_rosbags(path: Path, storage: str) -> Bag:
    """A rosbag2 folder or a ``.db3`` file, read with ``rosbags`` into a :class:`Bag`."""
    from rosbags.interfaces import MessageDefinitionFormat
    from rosbags.rosbag2 import Reader, ReaderError

    bag = Bag(path, profile="", library="", storage=storage)
    try:
        with Reader(path) as reader:
            conns = {}
            for cid, c in enumerate(reader.connections, start=1):
                text = c.msgdef.data if c.msgdef.format == MessageDefinitionFormat.MSG else ""
                bag.schemas[cid] = Schema(id=cid, name=c.msgtype, encoding="ros2msg" if text
                                          else "", data=text.encode())
                qos = getattr(c.ext, "offered_qos_profiles", "")
                bag.channels[cid] = Channel(
                    id=cid, topic=c.topic, schema_id=cid,
                    message_encoding=getattr(c.ext, "serialization_format", "cdr"),
                    metadata={"offered_qos_profiles": qos if isinstance(qos, str) else ""})
                conns[c.id] = (cid, stamped_type(c.msgtype, text))
            sequence: dict[int, int] = {}
            for c, log_time, data in reader.messages():
                cid, stamped = conns[c.id]
                raw = bytes(data)
                stamp = header_stamp_ns(raw) if stamped else None
                seq = sequence.get(cid, 0)
                sequence[cid] = seq + 1
                bag._messages.append(Message(channel_id=cid, sequence=seq, log_time=log_time,
                                             publish_time=log_time if stamp is None else stamp,
                                             data=raw))
    except (ReaderError, OSError, KeyError, ValueError) as exc:
        raise BagError(path, f"cannot read the {storage} bag: {type(exc).__name__}: "
                             f"{' '.join(str(exc).split())}") from None
    except Exception as exc:  # sqlite's own errors (apsw/sqlite3) on a damaged database
        raise BagError(path, f"cannot read the {storage} bag (damaged?): "
                             f"{type(exc).__name__}: {' '.join(str(exc).split())}") from None
    return bag


def _open_mcap(path: Path, *, tolerant: bool) -> Bag:
    """An MCAP file, record by record (see the module docstring)."""
    try:
        size = path.stat().st_size
        f = path.open("rb")
    except FileNotFoundError:
        raise BagError(path, "no such file") from None
    except OSError as exc:
        raise BagError(path, f"cannot read: {exc.strerror or exc}") from None
    with f:
        counting = _Counting(f)
        reader = StreamReader(io.BufferedReader(counting, buffer_size=1 << 16),
                              validate_crcs=True)
        bag = Bag(path, profile="", library="")
        footer = False
        try:
            for rec in reader.records:
                if isinstance(rec, Message):
                    bag._messages.append(rec)
                elif isinstance(rec, Schema):
                    bag.schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    bag.channels[rec.id] = rec
                elif isinstance(rec, Metadata):
                    bag.metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, Header):
                    bag.profile, bag.library = rec.profile, rec.library
                elif isinstance(rec, Footer):
                    footer = True
                elif isinstance(rec, DataEnd):
                    pass
        # any failure to parse is damage: mcap's own errors, CRC (ValueError), a short read,
        # and the decompressors' (zstandard.ZstdError, lz4's RuntimeError)
        except Exception as exc:
            bag.damage = _damage_text(exc, counting.pos, size)
        if bag.damage is None and not footer:
            bag.damage = f"ends at byte {size} without a footer"
    for m in bag._messages:
        if m.channel_id not in bag.channels:
            raise BagError(path, f"message on channel {m.channel_id}, which no Channel record "
                                 "defines (corrupt file)")
    if bag.damage is not None and not tolerant:
        n_topics = len({bag.channels[m.channel_id].topic for m in bag._messages})
        raise BagError(path, f"damaged: {bag.damage} (was the recorder killed?). Before the "
                             f"damage {len(bag._messages)} messages on {n_topics} topics are "
                             f"intact; `quadnn bag recover {path} FIXED.mcap` rewrites them "
                             "as a complete bag")
    return bag


def _damage_text(exc: BaseException, pos: int, size: int) -> str:
    name = type(exc).__name__
    detail = str(exc) or name
    if pos >= size or "EndOfFile" in name or isinstance(exc, EOFError):
        return f"truncated: the last record before byte {size} is incomplete ({detail})"
    return f"corrupt near byte {pos} of {size}: {name}: {detail}"


@dataclass(frozen=True)
class RecoverReport:
    """What :func:`recover` kept."""

    messages: int
    topics: dict[str, int]
    damage: str | None


def recover(src: Path | str, dst: Path | str) -> RecoverReport:
    """Rewrite the intact part of ``src`` as a complete MCAP at ``dst`` (zstd chunks,
    summary, metadata kept). ``dst`` must differ from ``src``. Raises :class:`BagError`."""
    from mcap.writer import CompressionType, Writer

    src, dst = Path(src), Path(dst)
    if src.resolve() == dst.resolve():
        raise BagError(dst, "the output must be a different file than the input")
    bag = open_bag(src, tolerant=True)
    dst.parent.mkdir(parents=True, exist_ok=True)
    with dst.open("wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile=bag.profile or "ros2", library=bag.library or "quadnn bag recover")
        sid = {old: w.register_schema(s.name, s.encoding, s.data)
               for old, s in bag.schemas.items()}
        cid = {old: w.register_channel(c.topic, c.message_encoding, sid.get(c.schema_id, 0),
                                       dict(c.metadata))
               for old, c in bag.channels.items()}
        for name, data in bag.metadata.items():
            w.add_metadata(name, data)
        for m in bag._messages:
            w.add_message(cid[m.channel_id], m.log_time, bytes(m.data), m.publish_time,
                          m.sequence)
        w.finish()  # type: ignore[no-untyped-call]
    return RecoverReport(len(bag), bag.counts(), bag.damage)


__all__ = ["Bag", "BagError", "BagMessage", "RecoverReport", "has_header", "message_class",
           "open_bag", "recover", "stamped_type"]
