"""Where a flight is in a bag: the interfaces' topic names under a namespace, or named.

:class:`FlightTopics` is what ``quadnn metrics | plot | bag info | replay --check`` read
(``--namespace``, ``--pose-topic``, ``--wrench-topic``); :func:`candidates` is the hint a
refusal gives when the topic asked for has no messages.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, fields, replace

from msg_bridge import interfaces as ifc
from msg_bridge.bag import Bag
from quadnn_core.config import ConfigError

_TOPIC_NAME = re.compile(r"/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*")


def in_namespace(namespace: str, name: str) -> str:
    """``name`` (absolute or relative) placed under ``namespace`` (``""``: the root)."""
    parts = [x for x in (namespace.strip("/"), name.strip("/")) if x]
    return "/" + "/".join(parts)


def _checked_name(option: str, value: str) -> str:
    if not _TOPIC_NAME.fullmatch(value):
        raise ConfigError("", option, f"{value!r} is not a ROS name (tokens of letters, "
                                      "digits and _, not starting with a digit, joined by /)")
    return value


@dataclass(frozen=True)
class FlightTopics:
    """The topics a flight is read from (defaults: :mod:`msg_bridge.interfaces`)."""

    pose: str = ifc.POSE.name
    wrench: str = ifc.WRENCH.name
    reference: str = ifc.REFERENCE.name
    truth: str = ifc.GROUND_TRUTH.name
    d_true: str = ifc.DISTURBANCE.name
    d_hat: str = ifc.DISTURBANCE_ESTIMATE.name
    status: str = ifc.STATUS.name
    tick: str = ifc.TICK.name

    @classmethod
    def resolve(cls, namespace: str = "", *, pose: str | None = None,
                wrench: str | None = None) -> FlightTopics:
        """Every default under ``namespace``; ``pose`` / ``wrench`` as given when absolute,
        under ``namespace`` when relative (``--namespace``, ``--pose-topic``,
        ``--wrench-topic``). Raises :class:`ConfigError` for a name that is not a ROS name."""
        if namespace:
            _checked_name("--namespace", namespace)
        out = cls(**{f.name: in_namespace(namespace, f.default) for f in fields(cls)})
        for key, value in (("pose", pose), ("wrench", wrench)):
            if value is not None:
                _checked_name(f"--{key}-topic", value)
                name = value if value.startswith("/") else in_namespace(namespace, value)
                out = replace(out, **{key: name})
        return out


    @classmethod
    def found(cls, bag: Bag) -> FlightTopics:
        """The defaults as ``bag`` recorded them: in the root namespace, or under the one
        namespace that has them (a vehicle's bag, ``/uav1/mocap/pose``). Raises
        :class:`~msg_bridge.bag.BagError` if several namespaces do (``--namespace`` picks)."""
        from msg_bridge.bag import BagError

        names = bag.topics()
        out = {}
        for f in fields(cls):
            try:
                out[f.name] = ifc.find_topic(names, f.default) or in_namespace("", f.default)
            except ValueError as exc:
                raise BagError(bag.path, f"{exc} (--namespace picks one)", f.default) from None
        return cls(**out)


def candidates(bag: Bag, type_name: str, option: str, default: str = "") -> str:
    """A hint naming the bag's topics of ``type_name`` and the option that picks one (and the
    namespace, for a topic that is ``default`` under one)."""
    found = bag.topics_of_type(type_name)
    short = type_name.replace("/msg/", "/")
    if not found:
        return f"the bag has no {short} topic"
    tail = "/" + default.strip("/")
    spaces = sorted({t[:-len(tail)].strip("/") for t in found if default and t.endswith(tail)
                     and t != tail})
    ns = f"; or --namespace {' / '.join(spaces)}" if spaces else ""
    return f"{short} topics in the bag: {', '.join(found)} ({option} picks one{ns})"


__all__ = ["FlightTopics", "candidates", "in_namespace"]
