"""The controller-node side of a ROS-free stack link (``mavlink_rates``, ``crazyflie_rates``).

The link (:mod:`~quadnn_ros.outputs.mavlink_link`, :mod:`~quadnn_ros.outputs.crazyflie_link`)
does the transport and the handshake on node time; this wrapper gives it the
:class:`~quadnn_ros.outputs.base.Output` shape: ``send`` from the tick, futures for arm
requests resolved by a poll timer on the node clock (the stack's answers arrive between ticks,
and before the first pose there is no tick), ``stack_status`` for ``~/status``.
"""

from __future__ import annotations

from typing import Any, Protocol

from rclpy.task import Future

from quadnn_core.control.loop import TickOutput
from quadnn_ros.outputs.base import ArmReply, OutputContext, StackStatus, resolved
from quadnn_ros.outputs.link_types import LinkRequest

#: Node-clock period of the poll timer, s.
POLL_PERIOD = 0.05


class Link(Protocol):
    """What a ROS-free stack link offers (node time ``t`` in s)."""

    stopped: str | None
    paused: bool
    last_refusal: str

    def send(self, out: TickOutput) -> bool: ...
    def stop(self, reason: str) -> None: ...
    def close(self) -> None: ...
    def poll(self, t: float) -> None: ...
    def request_arm(self, t: float) -> LinkRequest: ...
    def request_disarm(self, t: float) -> LinkRequest: ...


class LinkOutput:
    """An Output over a ROS-free link; subclasses build ``self.link`` and ``status()``."""

    name = ""

    def __init__(self, ctx: OutputContext, link: Link, what: str) -> None:
        self.node = ctx.node
        self.link = link
        self.what = what  # e.g. "SET_ATTITUDE_TARGET to udpout:127.0.0.1:14540"
        self._pending: list[tuple[LinkRequest, Future]] = []
        self._streaming = False
        self._timer = ctx.node.create_timer(POLL_PERIOD, self._poll)

    def _t(self) -> float:
        return float(self.node.get_clock().now().nanoseconds) * 1e-9

    def send(self, stamp: Any, out: TickOutput) -> None:
        sent = self.link.send(out)
        if sent and not self._streaming:
            self.node.get_logger().info(f"{self.name}: streaming {self.what}")
        elif not sent and self._streaming:
            why = self.link.stopped or "failsafe DISARMED"
            self.node.get_logger().warning(f"{self.name}: stream stopped ({why})")
        self._streaming = sent
        self._settle()

    def stop(self, reason: str) -> None:
        self.link.stop(reason)
        self._streaming = False

    def _poll(self) -> None:
        if self.link.stopped is None:
            self.link.poll(self._t())
        self._settle()

    def _settle(self) -> None:
        for req, fut in list(self._pending):
            reply = req.reply
            if reply is None:
                continue
            self._pending.remove((req, fut))
            log = self.node.get_logger()
            if reply.ok:
                log.info(f"{self.name}: {reply.message}")
            else:
                log.warning(f"{self.name}: refused: {reply.message}")
            fut.set_result(ArmReply(reply.ok, reply.message))

    def _request(self, arm: bool) -> Future:
        if self.link.stopped is not None:
            return resolved(ArmReply(False, f"the output is stopped ({self.link.stopped})"))
        if self._pending:
            return resolved(ArmReply(False, "another arm/disarm request is waiting"))
        t = self._t()
        req = self.link.request_arm(t) if arm else self.link.request_disarm(t)
        fut = Future()
        self._pending.append((req, fut))
        self._settle()
        return fut

    def request_arm(self) -> Future:
        return self._request(True)

    def request_disarm(self) -> Future:
        return self._request(False)

    def stack_status(self) -> StackStatus | None:
        raise NotImplementedError

    def destroy(self) -> None:
        self.node.destroy_timer(self._timer)
        self.link.close()


__all__ = ["POLL_PERIOD", "Link", "LinkOutput"]
