"""What every output of the controller node implements: one command channel to one vehicle.

The node calls :meth:`Output.send` from the tick that computed the command (the same callback,
right after the law), so a stream and its heartbeat exist only while ticks run; it calls
:meth:`Output.stop` when the law stops for good (node shutdown). ``send`` receives every
tick's output, failsafe ticks included: an output to a flight stack stops its stream *and* its
heartbeat on a DISARMED tick (the stack's own offboard-loss failsafe then takes over) and
resumes when a later tick is NOMINAL or HOLD again (after ``~/reset``).

Arming is on request only: :meth:`Output.request_arm` asks the stack to arm and enter its
offboard mode and returns a future that the stack's own status resolves (accepted, or refused
with the stack's reason, or timed out); quadnn never arms or switches modes by itself. An
output without a stack (``wrench``) answers at once.

The SI -> stack conversions are pure functions (:mod:`quadnn_core.vehicles`,
:mod:`msg_bridge`); an output only fills messages with them and publishes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from rclpy.node import Node
from rclpy.task import Future

from msg_bridge.interfaces import TopicNames
from quadnn_core.control.loop import TickOutput


@dataclass(frozen=True)
class ArmReply:
    """The stack's answer to an arm/disarm request: ``ok`` and a one-line reason."""

    ok: bool
    message: str


@dataclass(frozen=True)
class StackStatus:
    """What the node last heard from the flight stack (for ``~/status``, keys ``stack.*``).

    Attributes
    ----------
    armed, offboard : the stack's own arming state and whether it is in its offboard mode.
    last_heard : s, node-clock time of the stack's newest status message (None: never).
    detail : one line (the stack's raw state names, the last refusal).
    """

    armed: bool
    offboard: bool
    last_heard: float | None
    detail: str


@dataclass(frozen=True)
class OutputContext:
    """What an output's factory may use.

    Attributes
    ----------
    node : the controller node (publishers, subscriptions, timers and the clock are its).
    topics : the node's ``topics.*`` (the ``wrench`` output publishes on ``topics.wrench``).
    vehicle_profile : the vehicle profile (params/vehicles/*.yaml) whose ``quadnn_vehicle``
        block gives the stack's constants and whose law gives the rate-loop gains; None if the
        node was started without one (an output that needs it raises ConfigError).
    control_rate : Hz, the node's tick rate.
    law_board_damping : N m s/rad per FRD axis, the rate damping the node's law leaves to the
        vehicle's board at start-up (zeros: the law damps itself).
    """

    node: Node
    topics: TopicNames
    vehicle_profile: Path | None
    control_rate: float
    law_board_damping: tuple[float, float, float] = (0.0, 0.0, 0.0)


class Output(Protocol):
    """One command channel of the controller node (see the module)."""

    #: the ``output`` parameter's value that selects it
    name: str

    def send(self, stamp: Any, out: TickOutput) -> None:
        """Publish ``out`` (``stamp``: the tick's ``builtin_interfaces/Time``)."""

    def stop(self, reason: str) -> None:
        """The law stopped: the stream and any heartbeat stop now (idempotent)."""

    def request_arm(self) -> Future:
        """Ask the stack to arm and enter offboard; the future resolves to an ArmReply."""

    def request_disarm(self) -> Future:
        """Ask the stack to disarm; the future resolves to an ArmReply."""

    def stack_status(self) -> StackStatus | None:
        """What the stack last reported (None: no stack behind this output)."""


OutputFactory = Callable[[OutputContext], Output]


def resolved(reply: ArmReply) -> Future:
    """A future already holding ``reply`` (an output that answers without the stack)."""
    f = Future()
    f.set_result(reply)
    return f


__all__ = ["ArmReply", "Output", "OutputContext", "OutputFactory", "StackStatus", "resolved"]
