"""Reading rosbag2-style MCAP files: messages, metadata, clear errors and recovery.

What the recorder (:mod:`quadnn_ros.nodes.recorder`) writes is what ``ros2 bag record -s mcap``
writes (profile ``ros2``, ``ros2msg`` schemas, ``cdr`` messages, docs/design.md section 7). This
module reads such a file for the tools (``quadnn replay``, ``quadnn plot``, ``quadnn metrics``,
``quadnn bag``) with one rule: a bad file gives a :class:`BagError` naming the file, the topic
(where there is one) and the problem, never a traceback.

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

#: The MCAP magic that opens and closes a file.
MAGIC = b"\x89MCAP0\r\n"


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
    publish_time: int  # ns, header.stamp of stamped types (else the receive time)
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
        for i in order:
            m = self._messages[i]
            ch = self.channels[m.channel_id]
            if wanted is not None and ch.topic not in wanted:
                continue
            schema = self.schemas.get(ch.schema_id)
            yield BagMessage(ch.topic, schema.name if schema else "", m.log_time,
                             m.publish_time, m.sequence, bytes(m.data), index[i])

    def require(self, topic: str, what: str = "") -> str:
        """The type of ``topic``; :class:`BagError` if the bag has no message on it."""
        types = self.topics()
        if topic not in types or self.counts().get(topic, 0) == 0:
            have = ", ".join(sorted(t for t, n in self.counts().items() if n)) or "none"
            need = f" ({what})" if what else ""
            raise BagError(self.path, f"no messages on this topic{need}; topics with messages: "
                                      f"{have}", topic)
        return types[topic]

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
    """Read ``path`` (see the module docstring). Raises :class:`BagError`."""
    path = Path(path)
    try:
        size = path.stat().st_size
        f = path.open("rb")
    except FileNotFoundError:
        raise BagError(path, "no such file") from None
    except OSError as exc:
        raise BagError(path, f"cannot read: {exc.strerror or exc}") from None
    with f:
        head = f.read(len(MAGIC))
        if head != MAGIC:
            what = "empty file" if not head else f"starts with {head[:8]!r}"
            raise BagError(path, f"not an MCAP file ({what}; expected the MCAP magic)")
        f.seek(0)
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


__all__ = ["Bag", "BagError", "BagMessage", "RecoverReport", "message_class", "open_bag",
           "recover"]
