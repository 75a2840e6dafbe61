"""The ``wrench`` output: ``geometry_msgs/WrenchStamped`` in N and N m, body FLU.

Also the node's record of every command: the controller publishes it whichever output flies
the vehicle (bags, ``quadnn replay --check`` and calibration read the SI command from it). No
flight stack behind it: arming is answered at once and nothing stops on DISARMED (the
failsafe's zero command is the stream).
"""

from __future__ import annotations

from typing import Any

from geometry_msgs.msg import WrenchStamped
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.task import Future

from msg_bridge.interfaces import WRENCH
from msg_bridge.messages import wrench_to_msg
from quadnn_core.control.loop import TickOutput
from quadnn_ros.outputs.base import ArmReply, OutputContext, StackStatus, resolved
from quadnn_ros.qos import profile


class WrenchOutput:
    """SI wrench on ``topics.wrench`` (reliable, keep-last 1)."""

    name = "wrench"

    def __init__(self, ctx: OutputContext) -> None:
        self.pub = ctx.node.create_publisher(
            WrenchStamped, ctx.topics.wrench, profile(WRENCH),
            event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))

    @property
    def topic_name(self) -> str:
        return str(self.pub.topic_name)

    def send(self, stamp: Any, out: TickOutput) -> None:
        # the exact node-clock stamp: the sim's lockstep matches commands by it
        msg = wrench_to_msg(out.t, out.command)
        msg.header.stamp = stamp
        self.pub.publish(msg)

    def stop(self, reason: str) -> None:
        """Nothing streams between ticks: no tick, no wrench."""

    def request_arm(self) -> Future:
        return resolved(ArmReply(True, "no flight stack on the wrench output: nothing to arm"))

    def request_disarm(self) -> Future:
        return resolved(ArmReply(True, "no flight stack on the wrench output: nothing to "
                                       "disarm"))

    def stack_status(self) -> StackStatus | None:
        return None


__all__ = ["WrenchOutput"]
