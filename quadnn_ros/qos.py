"""rclpy ``QoSProfile`` of the interfaces' plain QoS descriptions (:mod:`msg_bridge.interfaces`).

Every node, the recorder and the playback build their profiles here, so a topic's QoS is
written once, in the interfaces module.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from msg_bridge.interfaces import (
    BEST_EFFORT,
    RELIABLE,
    TRANSIENT_LOCAL,
    VOLATILE,
    QoS,
    Topic,
)

_RELIABILITY = {RELIABLE: ReliabilityPolicy.RELIABLE, BEST_EFFORT: ReliabilityPolicy.BEST_EFFORT}
_DURABILITY = {VOLATILE: DurabilityPolicy.VOLATILE,
               TRANSIENT_LOCAL: DurabilityPolicy.TRANSIENT_LOCAL}


def profile(qos: QoS | Topic, *, depth: int | None = None) -> QoSProfile:
    """The keep-last profile of ``qos`` (or of a topic's QoS); ``depth`` replaces its depth
    (a subscriber that must queue more than the publisher keeps, e.g. the recorder)."""
    q = qos.qos if isinstance(qos, Topic) else qos
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=q.depth if depth is None else depth,
                      reliability=_RELIABILITY[q.reliability],
                      durability=_DURABILITY[q.durability])


__all__ = ["profile"]
