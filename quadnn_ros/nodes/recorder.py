"""The ``quadnn_recorder`` node: raw messages of the quadnn topics into one rosbag2-style MCAP.

The file is what ``ros2 bag record -s mcap`` writes (docs/design.md section 7): profile ``ros2``,
one schema per type with encoding ``ros2msg`` (the ``.msg`` text followed by its dependencies,
each after a line of 80 ``=`` and ``MSG: pkg/Name``, in rosbag2's order), message encoding
``cdr``, channel metadata ``offered_qos_profiles``; zstd-compressed chunks. ``log_time`` is the
receive time on the node clock (ns; to within :data:`RECEIVE_BATCH`, 5 ms wall),
``publish_time`` the message's ``header.stamp`` (the receive time for types without a header).
Subscriptions are raw: nothing is deserialised.

Parameters (:class:`RecorderConfig`, all read-only; a wrong type, an out-of-range value or an
unknown name, or a ``--params-file`` that sets nothing for this node, stops it with one line
and exit code 2): ``output`` (path), ``topics`` (string
array), ``wait_for_publishers`` (topics to have matched before the others are subscribed),
``flush_period`` (wall s: a message is in a closed chunk on disk at most that long after it was
taken, so a SIGKILL loses at most that much), ``chunk_size`` (bytes), ``compression``
(``zstd | lz4 | none``), ``queue_depth``, ``all_topics`` (also every other topic of the graph,
as ``ros2 bag record -a``; the graph is polled every 0.2 s; a type that is not installed here is
skipped with a warning), ``parameters_of`` (nodes whose parameters are stored),
``wait_for_parameters`` (also hold the gate until they are stored) and ``metadata`` (a YAML
mapping stored as the ``quadnn_run`` metadata record). SIGINT/SIGTERM stop the recording: the
queued messages are drained, then the summary is written and the file closed; a second signal
skips the drain.

Keeping up: a cycle of rclpy's executor costs several times a message's write, so once the gate
is open and the parameters are stored the recording loop waits on the subscriptions alone
(:class:`quadnn_ros.waiting.SubscriptionWaiter`) and takes what is queued on every one of them
(up to :data:`DRAIN_BATCH` each; a recorder that falls behind catches up in batches), at most
every :data:`RECEIVE_BATCH`; a full executor cycle serves the node's services every
:data:`HOUSEKEEPING` s. The subscriptions carry no QoS-event handlers, and the flush is checked
after every batch and at least every quarter ``flush_period`` (``bench/bench_recorder.py``
measures the throughput and how far the file on disk is behind).

QoS: each topic is subscribed with ``queue_depth`` and the reliability its publishers offer;
before any shows up, with the reliability :mod:`msg_bridge.interfaces` declares for a quadnn
topic, best effort (which matches any publisher) for any other.

Parameters in the bag. For each node of ``parameters_of`` (default ``quadnn_controller`` in the
recorder's namespace) the
recorder lists and reads every parameter through the node's standard parameter services as soon
as they answer, and writes an MCAP metadata record ``ros_parameters:<node>`` holding
``parameters`` (a YAML mapping, full dotted name -> value) and ``node_clock_ns`` (the
recorder's clock when the values were read). Later changes are in the recorded
``/parameter_events``. ``quadnn replay --check`` rebuilds the controller's configuration from
them.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

import rclpy
import yaml
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from msg_bridge.bag import has_header, message_class
from msg_bridge.encoding import (
    COMPRESSIONS,
    PARAMETERS_RECORD,
    RUN_RECORD,
    BagWriter,
    header_stamp_ns,
    share_dirs,
)
from msg_bridge.interfaces import (
    BEST_EFFORT,
    CONTROLLER_NODE,
    RECORDER_NODE,
    RELIABLE,
    TOPICS,
    QoS,
    by_name,
    fully_qualified,
)
from quadnn_core.config import ConfigError, param, specs
from quadnn_core.control.settings import plain
from quadnn_ros.qos import profile
from quadnn_ros.ros_params import (
    check_params_files,
    declare_config,
    read_config,
    unknown_overrides,
)
from quadnn_ros.waiting import SubscriptionWaiter, take

NODE_NAME = RECORDER_NODE
#: Messages one callback takes from its subscription's queue at most (the other topics and the
#: flush wait that long: about 20 ms of writing).
DRAIN_BATCH = 500
#: Wall period of a full executor cycle once recording (the node's own services), s.
HOUSEKEEPING = 0.1
#: Wall s the ROS teardown may take once the bag is closed, before the process just exits.
TEARDOWN_TIMEOUT = 3.0
#: Once recording, the loop wakes at most this often (wall s) while a wake takes fewer than
#: BUSY_BATCH messages: ``log_time`` is the receive time to within it.
RECEIVE_BATCH = 0.005
BUSY_BATCH = 50

#: Topic -> type of every quadnn topic (the default ``topics``; relative names resolve in the
#: recorder's namespace); other topics take their type from the graph once a publisher shows up.
QUADNN_TOPICS: dict[str, str] = {t.name: t.type for t in TOPICS}


@dataclass(frozen=True)
class RecorderConfig:
    """The recorder's parameters (read-only: fixed at start-up)."""

    output: str = param("flight.mcap", doc="MCAP file to write (its folder is created)")
    topics: tuple[str, ...] = param(tuple(QUADNN_TOPICS),
                                    doc="topics to record (default: every quadnn topic)")
    flush_period: float = param(1.0, unit="s, wall", lo=0.0,
                                doc="a taken message is in a closed chunk on disk within this "
                                    "long (what a SIGKILL loses at most); 0 = only full chunks")
    chunk_size: int = param(1 << 20, unit="bytes",
                            doc="uncompressed bytes after which a chunk is closed")
    queue_depth: int = param(10000, lo=1,
                             doc="keep-last depth of each subscription (the backlog a slow disk "
                                 "may build)")
    # [""], not []: rclpy cannot tell the type of an empty list
    wait_for_publishers: tuple[str, ...] = param(
        ("",), doc="subscribe to these topics first and to the others only once each of them "
                   "has a matched publisher, so that a peer waiting for this recorder's "
                   "subscriptions knows these are being recorded too ('' entries are ignored)")
    compression: str = param("zstd", choices=tuple(COMPRESSIONS), doc="chunk compression")
    parameters_of: tuple[str, ...] = param(
        (CONTROLLER_NODE,),
        doc="nodes whose parameters are stored in the bag's metadata (ros_parameters:<node>; "
            "relative names are in this node's namespace; '' entries are ignored)")
    wait_for_parameters: bool = param(
        False, doc="with wait_for_publishers: open the gate only once the parameters of every "
                   "parameters_of node are stored")
    metadata: str = param("", doc="YAML mapping stored as the quadnn_run metadata record")
    all_topics: bool = param(
        False, doc="also record every other topic that shows up in the graph (like ros2 bag "
                   "record -a), subscribed once the gate is open")

    def __post_init__(self) -> None:
        if not self.topics and not self.all_topics:
            raise ConfigError("", "topics", "empty list (and all_topics is false)")
        missing = sorted({t for t in self.wait_for_publishers if t} - set(self.topics))
        if missing:
            raise ConfigError("", "wait_for_publishers", f"{missing[0]} is not in 'topics'")


def qos_yaml(profiles: list[QoSProfile]) -> str:
    """``offered_qos_profiles`` channel metadata in rosbag2's YAML form (names, sec/nsec)."""
    def dur(d: Any) -> dict[str, int]:
        ns = int(d.nanoseconds)
        return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}

    items = [{
        "history": q.history.name.lower(), "depth": int(q.depth),
        "reliability": q.reliability.name.lower(), "durability": q.durability.name.lower(),
        "deadline": dur(q.deadline), "lifespan": dur(q.lifespan),
        "liveliness": q.liveliness.name.lower(),
        "liveliness_lease_duration": dur(q.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(q.avoid_ros_namespace_conventions),
    } for q in profiles]
    return yaml.safe_dump(items, sort_keys=False).strip() if items else ""


def run_metadata(text: str) -> dict[str, str]:
    """The ``metadata`` parameter (a YAML mapping) as MCAP metadata (string values)."""
    if not text.strip():
        return {}
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f"parameter 'metadata': not YAML: {' '.join(str(exc).split())}") from None
    if not isinstance(doc, dict):
        raise ValueError("parameter 'metadata': expected a YAML mapping, got "
                         f"{type(doc).__name__}")
    return {str(k): v if isinstance(v, str) else json.dumps(v)
            for k, v in doc.items()}


def read_parameters(node: Node) -> RecorderConfig:
    """Declare :class:`RecorderConfig` on ``node`` (read-only) and read it back; a params-file
    or ``-p`` name it does not declare is refused (rclpy would ignore it). Raises
    :class:`ConfigError` naming the parameter."""
    try:
        declare_config(node, RecorderConfig, read_only=True)
    except ParameterException as exc:  # rclpy refused an override's type or range
        name = next((s.key for s in specs(RecorderConfig) if not node.has_parameter(s.key)),
                    "<parameters>")  # the first one not declared is the one refused
        raise ConfigError(NODE_NAME, name, " ".join(str(exc).split())) from None
    unknown = unknown_overrides(node)
    if unknown:
        raise ConfigError(NODE_NAME, unknown[0], "unknown parameter")
    return read_config(node, RecorderConfig, source=NODE_NAME)


# -- the node ----------------------------------------------------------------------------------

class Recorder:
    """Raw subscriptions -> a rosbag2-style MCAP (:class:`msg_bridge.encoding.BagWriter`)."""

    def __init__(self, node: Node) -> None:
        """Declare and read the parameters (:func:`read_parameters`), open the file and
        subscribe. Raises :class:`ConfigError` (parameters), ``ValueError`` (``metadata``)
        and ``OSError`` (the output file)."""
        self.node = n = node
        cfg = self.config = read_parameters(n)
        self.output = Path(cfg.output)
        # relative names (the defaults) are recorded as resolved in this node's namespace
        self.topics = [n.resolve_topic_name(t) for t in cfg.topics]
        self._types = {n.resolve_topic_name(t.name): t.type for t in TOPICS}
        self.flush_period = cfg.flush_period
        self.depth = cfg.queue_depth
        self.all_topics = cfg.all_topics
        run_meta = run_metadata(cfg.metadata)
        self.output.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.output, "wb")  # closed in close()
        self.writer = BagWriter(self._file, compression=cfg.compression,
                                chunk_size=cfg.chunk_size,
                                library=f"{NODE_NAME} (python mcap)", shares=share_dirs())
        if run_meta:
            self.writer.add_metadata(RUN_RECORD, run_meta)
        self._param_clients = {
            fqn: AsyncParameterClient(n, fqn) for fqn in
            (fully_qualified(name, n.get_namespace()) for name in cfg.parameters_of if name)}
        # node -> (step "list" | "get", names, in-flight future)
        self._params_pending: dict[str, tuple[str, list[str], Any]] = {}
        self.parameters_stored: set[str] = set()
        self._wait_params = cfg.wait_for_parameters
        self._subs: dict[str, Any] = {}
        self._topic_of: dict[int, str] = {}  # id(subscription) -> its topic
        self._kinds: dict[str, tuple[str, bool]] = {}  # topic -> (type name, has a header)
        # no default QoS-event handlers: two waitables per topic in every executor cycle (the
        # QoS is taken from the publishers, so there is nothing incompatible to warn of)
        self._quiet = SubscriptionEventCallbacks(use_default_callbacks=False)
        self._skipped: set[str] = set()  # all_topics: types not installed here
        self.counts: dict[str, int] = {}
        self.received = 0
        self._closed = False
        gate = [n.resolve_topic_name(t) for t in cfg.wait_for_publishers if t]
        self._gate = gate
        self._allowed = list(gate) if gate else list(self.topics)
        # Wall-clock timers: they must run whether or not /clock is being published.
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._subscribe_allowed()
        self._graph_timer = n.create_timer(0.02 if gate else 0.2, self._discover, clock=wall)
        # a chunk holding a message is closed within flush_period of taking it: checked after
        # each batch, and by a timer at a quarter of the period when messages stop
        self._pending_since: float | None = None  # monotonic s of the first unflushed message
        if self.flush_period > 0.0:
            self._flush_timer = n.create_timer(self.flush_period / 4.0, self._flush_if_due,
                                               clock=wall)

    def _qos(self, topic: str) -> QoSProfile:
        """``queue_depth`` and the publishers' reliability, else the declared one."""
        pubs = self.node.get_publishers_info_by_topic(topic)
        declared = by_name(topic)
        if pubs:
            reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in pubs)
            return profile(QoS(RELIABLE if reliable else BEST_EFFORT, self.depth))
        if declared is not None:
            return profile(declared, depth=self.depth)
        return profile(QoS(BEST_EFFORT, self.depth))

    def _subscribe(self, topic: str, type_name: str) -> None:
        cls = message_class(type_name)
        stamped = has_header(cls)
        self.counts[topic] = 0
        self._kinds[topic] = (type_name, stamped)
        self._subs[topic] = self.node.create_subscription(
            cls, topic, lambda data: self._on_message(topic, type_name, stamped, cls, data),
            self._qos(topic), raw=True, event_callbacks=self._quiet)
        self._topic_of[id(self._subs[topic])] = topic

    def _subscribe_allowed(self) -> None:
        for topic in self._allowed:
            if topic not in self._subs and topic in self._types:
                self._subscribe(topic, self._types[topic])

    def _fetch_parameters(self) -> None:
        """Advance the parameter reads of the ``parameters_of`` nodes: list, then get, then
        store (each step when the previous answer is in; a lost answer is asked again)."""
        for name, client in self._param_clients.items():
            if name in self.parameters_stored:
                continue
            step = self._params_pending.get(name)
            if step is None:
                if client.services_are_ready():
                    self._params_pending[name] = ("list", [], client.list_parameters())
                continue
            kind, names, fut = step
            if not fut.done():
                continue
            answer = fut.result()
            if answer is None:
                del self._params_pending[name]
                continue
            if kind == "list":
                names = list(answer.result.names)
                self._params_pending[name] = ("get", names, client.get_parameters(names))
                continue
            del self._params_pending[name]
            values = {k: plain(parameter_value_to_python(v))
                      for k, v in zip(names, answer.values, strict=True)}
            self.writer.add_metadata(f"{PARAMETERS_RECORD}{name}", {
                "parameters": yaml.safe_dump(values, sort_keys=True),
                "node_clock_ns": str(self.node.get_clock().now().nanoseconds)})
            self.parameters_stored.add(name)
            self.node.get_logger().info(f"stored the {len(values)} parameters of {name}")

    def _discover(self) -> None:
        """Subscribe to topics of unknown type once they show up; open the gate."""
        if len(self.parameters_stored) < len(self._param_clients):
            self._fetch_parameters()
        if any(t not in self._subs for t in self._allowed):
            graph = dict(self.node.get_topic_names_and_types())
            for topic in self._allowed:
                if topic not in self._subs and graph.get(topic):
                    self._subscribe(topic, graph[topic][0])
                    self.node.get_logger().info(f"recording {topic} [{graph[topic][0]}]")
        params_ready = not self._wait_params or \
            len(self.parameters_stored) == len(self._param_clients)
        if self._gate and params_ready and all(
                t in self._subs and self._subs[t].get_publisher_count() > 0 for t in self._gate):
            self.node.get_logger().info(f"publishers matched on {', '.join(self._gate)}")
            self._gate = []
            self._allowed = list(self.topics)
            self._subscribe_allowed()
        if self.all_topics and not self._gate:
            for topic, types in self.node.get_topic_names_and_types():
                if topic in self._subs or topic in self._skipped or not types:
                    continue
                try:
                    self._subscribe(topic, types[0])
                except (ImportError, AttributeError, ValueError):
                    self._skipped.add(topic)
                    self.node.get_logger().warning(
                        f"not recording {topic}: type {types[0]} is not installed here")
                    continue
                self.topics.append(topic)
                self.node.get_logger().info(f"recording {topic} [{types[0]}] (all_topics)")
        elif not self._gate and len(self._subs) == len(self.topics) and \
                len(self.parameters_stored) == len(self._param_clients):
            self._graph_timer.cancel()

    def _on_message(self, topic: str, type_name: str, stamped: bool, cls: Any,
                    data: bytes) -> None:
        """One message, then what is queued behind it on the same subscription (bounded)."""
        self._write(topic, type_name, stamped, data)
        sub = self._subs[topic]
        for _ in range(DRAIN_BATCH - 1):
            with sub.handle:
                taken = sub.handle.take_message(cls, True)
            if taken is None:
                break
            self._write(topic, type_name, stamped, taken[0])
        self._flush_if_due()

    @property
    def steady(self) -> bool:
        """Every topic subscribed (the gate open) and every parameter read stored: from here
        on the recording loop takes the messages itself (:meth:`take_all`)."""
        return not self._gate and not self.all_topics and len(self._subs) == len(
            self.topics) and len(self.parameters_stored) == len(self._param_clients)

    def subscriptions(self) -> list[Any]:
        return list(self._subs.values())

    def take_all(self, subs: Sequence[Any] | None = None) -> int:
        """Take what is queued on every subscription (or on ``subs``: the ones a wait found
        ready), up to DRAIN_BATCH each, then flush if due; returns how many were taken."""
        n = 0
        chosen = self._subs.values() if subs is None else subs
        for sub in chosen:
            topic = self._topic_of[id(sub)]
            type_name, stamped = self._kinds[topic]
            for _ in range(DRAIN_BATCH):
                data = take(sub, raw=True)
                if data is None:
                    break
                self._write(topic, type_name, stamped, data)
                n += 1
        self._flush_if_due()
        return n

    def _write(self, topic: str, type_name: str, stamped: bool, data: bytes) -> None:
        log_time = self.node.get_clock().now().nanoseconds
        if not self.writer.has_channel(topic):
            offered = [p.qos_profile for p in self.node.get_publishers_info_by_topic(topic)]
            self.writer.channel(topic, type_name, offered_qos=qos_yaml(offered))
        stamp = header_stamp_ns(data) if stamped else None
        self.writer.write(topic, type_name, data, log_time,
                          log_time if stamp is None else stamp)
        self.counts[topic] += 1
        self.received += 1
        if self._pending_since is None:
            self._pending_since = time.monotonic()

    def _flush_if_due(self) -> None:
        """Close the open chunk once its first message was taken half a flush period ago: the
        other half is the margin for the timer's quarter period and for a process the machine
        did not run for a while."""
        if self.flush_period <= 0.0 or self._pending_since is None:
            return
        if time.monotonic() - self._pending_since >= 0.5 * self.flush_period:
            self._flush()

    def _flush(self) -> None:
        self.writer.flush()
        self._pending_since = None

    def close(self) -> None:
        """Write the summary and close the file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self.writer.finish()
        self._file.close()


class _Stop:
    """SIGINT/SIGTERM -> a flag the spin loop checks; the second signal also skips the drain."""

    def __init__(self) -> None:
        self.count = 0

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        self.count += 1


def usage() -> str:
    """``recorder --help``: the command line and every parameter with its default."""
    lines = ["usage: recorder [-h] [--ros-args [-p NAME:=VALUE ...] [--params-file FILE]]", "",
             __doc__.split("\n", 1)[0], "",
             f"Parameters of {NODE_NAME} (read-only; unknown names are refused):"]
    for sp in specs(RecorderConfig):
        unit = f" [{sp.unit}]" if sp.unit else ""
        default = list(sp.default) if isinstance(sp.default, tuple) else sp.default
        allowed = f"; one of {' | '.join(sp.choices)}" if sp.choices else (
            f"; in {sp.describe_range()}" if sp.lo is not None or sp.hi is not None else "")
        lines.append(f"  {sp.key} ({sp.kind}, default {default!r}{allowed}){unit}: {sp.doc}")
    lines += ["", "SIGINT/SIGTERM: drain the queues, write the summary and close the file."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Console script ``recorder``: ``recorder --ros-args -p output:=flight.mcap``."""
    args = list(sys.argv if argv is None else argv)
    own = args[1:args.index("--ros-args")] if "--ros-args" in args else args[1:]
    if "-h" in own or "--help" in own:
        print(usage())
        return 0
    if own:
        print(f"{NODE_NAME}: error: unexpected argument {own[0]!r} (parameters go after "
              "--ros-args: -p NAME:=VALUE; see --help)", file=sys.stderr)
        return 2
    stop = _Stop()
    # rclpy's own handlers would shut the context down at once and lose the queued backlog.
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # rcl's command-line / params-file parser
        print(f"{NODE_NAME}: cannot start: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    node = rclpy.create_node(NODE_NAME)
    rec: Recorder | None = None
    executor = SingleThreadedExecutor()
    code = 1  # the exit code if the teardown must cut the process short
    try:
        try:
            check_params_files(args, node.get_fully_qualified_name())
            rec = Recorder(node)
        except ConfigError as exc:  # it names the node (or the params file) already
            print(f"error: {exc}", file=sys.stderr)
            code = 2
            return code
        except (ValueError, OSError) as exc:
            print(f"{NODE_NAME}: error: {exc}", file=sys.stderr)
            code = 2
            return code
        executor.add_node(node)
        node.get_logger().info(f"recording {len(rec.topics)} topics to {rec.output}")
        # Start-up (the gate, the parameter reads) through the executor; then the loop waits
        # on the subscriptions alone and takes everything queued at each wake (an executor
        # cycle over the node's services and timers costs more than the messages it serves),
        # with a full executor cycle every HOUSEKEEPING s (the node's services).
        while stop.count == 0 and not rec.steady:
            executor.spin_once(timeout_sec=0.1)
        waiter = SubscriptionWaiter(node.context, rec.subscriptions())
        next_spin = time.monotonic() + HOUSEKEEPING
        while stop.count == 0:
            waiter.wait(rec.flush_period / 4.0 if rec.flush_period > 0.0 else HOUSEKEEPING)
            woke = time.monotonic()
            taken = rec.take_all(waiter.ready("subscription"))
            if (now := time.monotonic()) >= next_spin:
                next_spin = now + HOUSEKEEPING
                executor.spin_once(timeout_sec=0.0)
            # a light stream: what arrives meanwhile is taken together at the next wake (one
            # wake per message was most of the recorder's CPU in the lockstep loop); a heavy
            # one is taken without a pause
            if taken < BUSY_BATCH and (pause := woke + RECEIVE_BATCH - time.monotonic()) > 0.0:
                time.sleep(pause)
        # Drain what is queued already (bounded), unless told twice.
        deadline = time.monotonic() + 5.0
        idle_since = time.monotonic()
        while stop.count < 2 and (now := time.monotonic()) < deadline:
            if rec.take_all():
                idle_since = now
            elif now - idle_since > 0.1:
                break
            else:
                waiter.wait(0.02)
        waiter.close()
        total = sum(rec.counts.values())
        rec.close()
        node.get_logger().info(f"wrote {total} messages to {rec.output}")
        code = 0
        return code
    finally:
        if rec is not None:
            rec.close()
        _teardown(executor, node, code)


def _teardown(executor: SingleThreadedExecutor, node: Node, code: int) -> None:
    """Shut the executor, node and context down within ``TEARDOWN_TIMEOUT`` s, else end the
    process with ``code``: the bag is closed by then, and a DDS participant's teardown once blocked
    for 13 s in a suite run, until the runner's SIGKILL turned a complete bag into a failure."""
    def down() -> None:
        executor.shutdown(timeout_sec=0.0)
        node.destroy_node()
        rclpy.try_shutdown()

    worker = threading.Thread(target=down, daemon=True)
    worker.start()
    worker.join(TEARDOWN_TIMEOUT)
    if worker.is_alive():
        print(f"{NODE_NAME}: the ROS teardown did not finish within {TEARDOWN_TIMEOUT:g} s; "
              "the bag is closed, exiting", file=sys.stderr, flush=True)
        sys.stdout.flush()
        os._exit(code)


if __name__ == "__main__":
    sys.exit(main())
