"""Waiting on a few subscriptions without an executor cycle, and taking what they hold.

rclpy's executor rebuilds its wait set in Python from every entity of the node (parameter
services, timers, guard conditions) at each ``spin_once`` and hands out one callback per call;
profiled in the lockstep loop, that cost more per tick than the physics.
:class:`SubscriptionWaiter` keeps one rcl wait set over just the subscriptions (timers,
services) given, waits on it (in rcl, GIL released) and says which are ready; :func:`take`
takes a queued message from one, and the caller runs the same callback the executor would.
:func:`spin_lean` spins a whole node that way (the controller). Everything here is
single-threaded: the entities are used without rclpy's per-call handle locks, so an entity must
not be destroyed while a wait on it runs (nothing else runs then).
"""

from __future__ import annotations

import inspect
from collections.abc import Coroutine, Sequence
from typing import Any

from rclpy.context import Context
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.service import Service
from rclpy.subscription import Subscription
from rclpy.timer import Timer


def take(sub: Subscription, raw: bool = False) -> Any:
    """The next queued message of ``sub`` (raw CDR bytes if ``raw``), or None if none."""
    taken = sub.handle.take_message(sub.msg_type, raw)
    return None if taken is None else taken[0]


class SubscriptionWaiter:
    """One rcl wait set over ``subs`` (and ``timers``, ``services``) only, refilled at each
    :meth:`wait` (rcl clears what was not ready) and freed by :meth:`close`."""

    def __init__(self, context: Context, subs: Sequence[Subscription],
                 timers: Sequence[Timer] = (), services: Sequence[Service] = ()) -> None:
        self.context = context
        self.subs = list(subs)
        self.timers = list(timers)
        self.services = list(services)
        self._handles = ([s.handle for s in self.subs], [t.handle for t in self.timers],
                         [v.handle for v in self.services])
        self._by_pointer: dict[int, Any] = {
            h.pointer: e for hs, es in zip(self._handles, (self.subs, self.timers, self.services),
                                           strict=True)
            for h, e in zip(hs, es, strict=True)}
        self._ws: Any = _rclpy.WaitSet(len(self.subs), 0, len(self.timers), 0,
                                       len(self.services), 0, context.handle)

    def wait(self, timeout_s: float) -> None:
        """Return when a message is queued on one of the subscriptions (a timer is ready, a
        request came), or after ``timeout_s`` wall seconds (``< 0``: no limit)."""
        ws = self._ws
        ws.clear_entities()
        subs, timers, services = self._handles
        for h in subs:
            ws.add_subscription(h)
        for h in timers:
            ws.add_timer(h)
        for h in services:
            ws.add_service(h)
        ws.wait(-1 if timeout_s < 0.0 else int(timeout_s * 1e9))

    def ready(self, kind: str) -> list[Any]:
        """The entities of ``kind`` (``subscription``, ``timer``, ``service``) the last wait
        found ready, in the order given."""
        by = self._by_pointer
        return [by[p] for p in self._ws.get_ready_entities(kind)]

    def close(self) -> None:
        """Free the wait set (before the context shuts down)."""
        self._ws.destroy_when_not_in_use()


def spin_lean(node: Node, *, timeout: float = 0.1, batch: int = 10) -> None:
    """Spin ``node`` until its context shuts down, as a single-threaded executor would, from
    a wait set of its subscriptions, timers and services: each wake takes up to ``batch``
    queued messages of each ready subscription, then runs every timer that is ready by then
    and answers every request, with the node's callbacks.

    Subscriptions must be plain (``callback(msg)``, not raw); no QoS-event callbacks or guard
    conditions are served (the nodes disable the first and use none). An ``async`` service
    callback is run until it awaits a future that is not done, then resumed after each wake
    until it returns (its answer is sent then). Unlike ``spin_once``, nothing found ready in
    an earlier wait is run later (rclpy's executor keeps the rest of a wait's ready handlers
    for its next calls, and a timer handler run then fires although it is no longer due). The
    wait set is rebuilt when the node's entities change (a timer replaced by a live change).
    """
    context = node.context
    pending: list[tuple[Coroutine[Any, Any, Any], Service, Any]] = []
    entities: tuple[list[Any], list[Any], list[Any]] = ([], [], [])
    waiter: SubscriptionWaiter | None = None
    try:
        while context.ok():
            now = (list(node.subscriptions), list(node.timers), list(node.services))
            if waiter is None or now != entities:
                if waiter is not None:
                    waiter.close()
                entities = now
                waiter = SubscriptionWaiter(context, *now)
            waiter.wait(timeout)
            for sub in waiter.ready("subscription"):  # bounded: a flood must not hold timers
                for _ in range(batch):
                    if (msg := take(sub)) is None:
                        break
                    sub.callback(msg)
            # every timer, not just the ones the wait saw ready: a /clock message just taken
            # makes a sim-time timer due now (rclpy's executor would run it one wait later)
            for tmr in waiter.timers:
                if tmr.handle.is_timer_ready():  # False for a cancelled timer
                    tmr.handle.call_timer()
                    tmr.callback()
            for srv in waiter.ready("service"):
                request, header = srv.handle.service_take_request(srv.srv_type.Request)
                if header is None:
                    continue
                answer = srv.callback(request, srv.srv_type.Response())
                if inspect.iscoroutine(answer):
                    pending.append((answer, srv, header))
                else:
                    srv.send_response(answer, header)
            pending = [p for p in pending if not _resume(*p)]
    finally:
        if waiter is not None:
            waiter.close()


def _resume(coro: Coroutine[Any, Any, Any], srv: Service, header: Any) -> bool:
    """Run ``coro`` (a service callback) to its next ``await``; True once it has answered."""
    try:
        coro.send(None)
    except StopIteration as done:
        srv.send_response(done.value, header)
        return True
    return False


__all__ = ["SubscriptionWaiter", "spin_lean", "take"]
