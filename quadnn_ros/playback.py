"""``quadnn replay BAG`` without ``--check``: publish a bag over DDS, like ``ros2 bag play``.

Every message (or those of ``topics``) is published raw, with its recorded QoS reliability
(keep-last ``PUBLISH_DEPTH``), at its recorded ``log_time`` spacing divided by ``rate``;
``clock`` also publishes ``/clock`` from the bag's times (the recorded ``/clock`` topic is then
skipped), so nodes with ``use_sim_time`` follow the bag. The controller node can be driven by
it.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import rclpy
import yaml
from rosgraph_msgs.msg import Clock

from msg_bridge.bag import Bag, BagError, BagMessage, message_class, open_bag
from msg_bridge.interfaces import BEST_EFFORT, CLOCK, RELIABLE, REPLAY_NODE, QoS, find_topic
from quadnn_core.config import ConfigError
from quadnn_ros.qos import profile

#: Keep-last depth of each publisher (a bag topic may be any topic: its recorded reliability is
#: used, not the interfaces' QoS).
PUBLISH_DEPTH = 100


@dataclass
class PlayStats:
    published: dict[str, int] = field(default_factory=dict)
    wall_s: float = 0.0


def _reliable(bag: Bag, topic: str) -> bool:
    """Whether the recorded publishers of ``topic`` offered reliable QoS."""
    for ch in bag.channels.values():
        if ch.topic == topic:
            text = ch.metadata.get("offered_qos_profiles", "")
            try:
                profiles = yaml.safe_load(text) or []
            except yaml.YAMLError:
                return False
            return bool(profiles) and all(
                isinstance(p, dict) and p.get("reliability") == "reliable" for p in profiles)
    return False


def play_bag(path: Path | str, *, rate: float = 1.0, topics: Sequence[str] | None = None,
             clock: bool = False, wait_for_subscribers: float = 0.0,
             start_offset: float = 0.0) -> PlayStats:
    """Publish the bag's messages over DDS with their recorded timing (see the module).

    ``wait_for_subscribers`` (wall s): before starting, wait up to that long for every topic to
    have a subscriber. Raises :class:`BagError` for a bad bag or an unknown topic.
    """
    if not rate > 0.0:
        raise ConfigError("--rate", "rate", f"{rate!r} must be > 0")
    bag = open_bag(path)
    types = bag.topics()
    try:  # a relative name finds its topic under any one namespace
        chosen = list(types) if not topics else [find_topic(types, t) or t for t in topics]
    except ValueError as exc:
        raise BagError(bag.path, str(exc)) from None
    for t in chosen:
        if t not in types:
            raise BagError(bag.path, f"not in the bag (topics: {', '.join(sorted(types))})", t)
    if clock:
        chosen = [t for t in chosen if t != CLOCK.name]
    msgs: list[BagMessage] = list(bag.messages(chosen))
    stats = PlayStats({t: 0 for t in chosen})
    if not msgs:
        return stats
    rclpy.init()
    node = rclpy.create_node(REPLAY_NODE)
    try:
        pubs = {}
        for t in chosen:
            try:
                cls = message_class(types[t])
            except (ImportError, AttributeError, ValueError):
                raise BagError(bag.path, f"cannot publish type {types[t]!r}: not installed",
                               t) from None
            rel = RELIABLE if _reliable(bag, t) else BEST_EFFORT
            pubs[t] = node.create_publisher(cls, t, profile(QoS(rel, PUBLISH_DEPTH)))
        clock_pub = node.create_publisher(Clock, CLOCK.name, profile(CLOCK)) if clock else None
        waited = [*pubs.values(), *([clock_pub] if clock_pub is not None else [])]
        deadline = time.monotonic() + wait_for_subscribers
        while wait_for_subscribers > 0 and time.monotonic() < deadline and \
                not all(p.get_subscription_count() > 0 for p in waited):
            rclpy.spin_once(node, timeout_sec=0.01)
        t_first = msgs[0].log_time + int(start_offset * 1e9)
        wall0 = time.monotonic()
        for m in msgs:
            if m.log_time < t_first:
                continue
            due = wall0 + (m.log_time - t_first) * 1e-9 / rate
            while (delay := due - time.monotonic()) > 0:
                time.sleep(min(delay, 0.05))
            if clock_pub is not None:
                c = Clock()
                c.clock.sec, c.clock.nanosec = divmod(m.log_time, 1_000_000_000)
                clock_pub.publish(c)
            pubs[m.topic].publish(m.data)
            stats.published[m.topic] += 1
        stats.wall_s = time.monotonic() - wall0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return stats


__all__ = ["PlayStats", "play_bag"]
