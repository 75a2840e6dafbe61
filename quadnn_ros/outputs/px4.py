"""PX4 offboard over ROS 2 (uXRCE-DDS): ``px4_rates`` and ``px4_thrust_torque``.

Both publish, from the tick that computed the command, PX4's offboard heartbeat
(``OffboardControlMode``) and the setpoint of their mode on PX4's ``/fmu/in/...`` topics with
PX4's QoS (:data:`msg_bridge.interfaces.PX4_QOS`), stamped with the tick's node-clock time in
microseconds. On a DISARMED tick, and when the node stops, both stop (heartbeat included):
after ``COM_OF_LOSS_T`` PX4 applies its offboard-loss action (docs/flying.md).

- ``px4_rates`` (``body_rate``): ``VehicleRatesSetpoint``, body FRD rad/s, with the rate
  setpoint that makes PX4's P-only rate loop apply the law's torque plus the board damping it
  assumes (:func:`quadnn_core.vehicles.body_rate_setpoint`; gains as ``quadnn vehicle
  px4-params`` writes them) and the normalised collective thrust.
- ``px4_thrust_torque`` (``thrust_and_torque``): ``VehicleThrustSetpoint`` and
  ``VehicleTorqueSetpoint``, normalised by PX4's allocation
  (:class:`quadnn_core.vehicles.Px4Allocation`). Only PX4's allocator runs, so the law must
  damp the body rates itself (``gains.damping: controller``; refused otherwise).

Arming (on request only): ``VEHICLE_CMD_DO_SET_MODE`` offboard, then
``VEHICLE_CMD_COMPONENT_ARM_DISARM``; the request is confirmed when ``VehicleStatus`` reports
armed and offboard, refused on a ``VehicleCommandAck`` that is not accepted (with PX4's
result) or when no confirmation comes within :data:`ARM_TIMEOUT` s of node-clock time.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from px4_msgs.msg import (
    OffboardControlMode,
    VehicleCommand,
    VehicleCommandAck,
    VehicleRatesSetpoint,
    VehicleStatus,
    VehicleThrustSetpoint,
    VehicleTorqueSetpoint,
)
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.task import Future

from msg_bridge import px4 as bridge
from msg_bridge.interfaces import (
    CONTROLLER_NODE,
    PX4_OFFBOARD_CONTROL_MODE,
    PX4_RATES_SETPOINT,
    PX4_THRUST_SETPOINT,
    PX4_TORQUE_SETPOINT,
    PX4_VEHICLE_COMMAND,
    PX4_VEHICLE_COMMAND_ACK,
    PX4_VEHICLE_STATUS,
    Topic,
)
from quadnn_core.config import ConfigError
from quadnn_core.control.loop import TickOutput
from quadnn_core.failsafe import Mode
from quadnn_core.vehicles import Px4Allocation, body_rate_setpoint
from quadnn_ros.outputs.base import ArmReply, OutputContext, StackStatus, resolved
from quadnn_ros.qos import profile
from quadnn_tools.params_files import load_vehicle
from quadnn_tools.vehicle_cli import board_damping as rate_loop_damping

#: Node-clock seconds an arm/disarm request waits for PX4's VehicleStatus to confirm it.
ARM_TIMEOUT = 3.0


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


class Px4Output:
    """What both PX4 outputs share: heartbeat, stop, the arming handshake, the status."""

    name = ""
    #: the OffboardControlMode flag this output sets
    offboard_mode = ""

    def __init__(self, ctx: OutputContext) -> None:
        if ctx.vehicle_profile is None:
            raise ConfigError(CONTROLLER_NODE, "vehicle_profile",
                              f"'': output {self.name} needs the vehicle profile whose "
                              "quadnn_vehicle block gives PX4's CA_* parameters")
        vehicle = load_vehicle(ctx.vehicle_profile)
        if vehicle.stack != "px4":
            raise ConfigError(str(ctx.vehicle_profile), "stack",
                              f"'{vehicle.stack}': output {self.name} needs a px4 profile")
        self.profile = ctx.vehicle_profile
        self.alloc = Px4Allocation.from_params(vehicle.px4)
        self.node = ctx.node
        quiet = PublisherEventCallbacks(use_default_callbacks=False)
        self.pub_mode = self._pub(OffboardControlMode, PX4_OFFBOARD_CONTROL_MODE, quiet)
        self.pub_cmd = self._pub(VehicleCommand, PX4_VEHICLE_COMMAND, quiet)
        sub_cb = SubscriptionEventCallbacks(use_default_callbacks=False)
        self.sub_status = ctx.node.create_subscription(
            VehicleStatus, PX4_VEHICLE_STATUS.name, self._on_status,
            profile(PX4_VEHICLE_STATUS), event_callbacks=sub_cb)
        # PX4 acks both commands at once: queue them (VehicleCommandAck's ORB_QUEUE_LENGTH)
        self.sub_ack = ctx.node.create_subscription(
            VehicleCommandAck, PX4_VEHICLE_COMMAND_ACK.name, self._on_ack,
            profile(PX4_VEHICLE_COMMAND_ACK, depth=VehicleCommandAck.ORB_QUEUE_LENGTH),
            event_callbacks=sub_cb)
        self.streaming = False
        self.heartbeats = 0  # published since start
        self.stop_reason = ""
        self.status: VehicleStatus | None = None
        self.status_heard: float | None = None
        self.last_refusal = ""
        # the pending request: (want_armed, future, node-clock deadline, commands sent); an ack
        # refuses it, only VehicleStatus confirms it
        self._pending: tuple[bool, Future, float, set[int]] | None = None
        # checks a pending request's deadline when no tick runs (before the first pose)
        self._timer = ctx.node.create_timer(0.1, self._check_deadline)

    def _pub(self, cls: type, topic: Topic, quiet: PublisherEventCallbacks) -> Any:
        return self.node.create_publisher(cls, topic.name, profile(topic), event_callbacks=quiet)

    def _now(self) -> tuple[int, float]:
        ns = self.node.get_clock().now().nanoseconds
        return ns, ns * 1e-9

    # -- the stream ----------------------------------------------------------------------------
    def send(self, stamp: Any, out: TickOutput) -> None:
        if out.mode is Mode.DISARMED:
            self.stop("failsafe DISARMED")
            return
        ts = bridge.timestamp_us(_ns(stamp))
        self.pub_mode.publish(bridge.offboard_control_mode(ts, self.offboard_mode))
        self.heartbeats += 1
        self._publish_setpoint(ts, out)
        if not self.streaming:
            self.node.get_logger().info(
                f"{self.name}: streaming {self.offboard_mode} setpoints and the offboard "
                f"heartbeat on {self.pub_mode.topic_name}")
        self.streaming, self.stop_reason = True, ""
        self._check_deadline()

    def _publish_setpoint(self, ts: int, out: TickOutput) -> None:
        raise NotImplementedError

    def stop(self, reason: str) -> None:
        if self.streaming:
            self.node.get_logger().warning(
                f"{self.name}: heartbeat and setpoints stopped ({reason}); PX4 applies its "
                "offboard-loss action after COM_OF_LOSS_T")
        self.streaming, self.stop_reason = False, reason

    # -- arming --------------------------------------------------------------------------------
    def request_arm(self) -> Future:
        if not self.streaming:
            why = self.stop_reason or "no tick has sent one yet (is a pose arriving?)"
            return self._refused(f"PX4 enters offboard only while the heartbeat streams: {why}")
        ns, _ = self._now()
        ts = bridge.timestamp_us(ns)
        future = self._start(True, {VehicleCommand.VEHICLE_CMD_DO_SET_MODE,
                                    VehicleCommand.VEHICLE_CMD_COMPONENT_ARM_DISARM})
        if future.done():
            return future
        self.pub_cmd.publish(bridge.offboard_mode_command(ts))
        self.pub_cmd.publish(bridge.arm_command(ts, True))
        return future

    def request_disarm(self) -> Future:
        ns, _ = self._now()
        future = self._start(False, {VehicleCommand.VEHICLE_CMD_COMPONENT_ARM_DISARM})
        if not future.done():
            self.pub_cmd.publish(bridge.arm_command(bridge.timestamp_us(ns), False))
        return future

    def _start(self, arm: bool, commands: set[int]) -> Future:
        if self._pending is not None:
            return self._refused("another arm/disarm request is waiting for PX4")
        future = Future()
        self._pending = (arm, future, self._now()[1] + ARM_TIMEOUT, set(commands))
        return future

    def _refused(self, why: str) -> Future:
        self.last_refusal = why
        self.node.get_logger().warning(f"{self.name}: refused: {why}")
        return resolved(ArmReply(False, why))

    def _finish(self, reply: ArmReply) -> None:
        assert self._pending is not None
        future = self._pending[1]
        self._pending = None
        if not reply.ok:
            self.last_refusal = reply.message
        log = self.node.get_logger()
        if reply.ok:
            log.info(f"{self.name}: {reply.message}")
        else:
            log.warning(f"{self.name}: refused: {reply.message}")
        future.set_result(reply)

    def _on_ack(self, msg: VehicleCommandAck) -> None:
        if self._pending is None or int(msg.command) not in self._pending[3]:
            return
        if int(msg.result) not in (VehicleCommandAck.VEHICLE_CMD_RESULT_ACCEPTED,
                                   VehicleCommandAck.VEHICLE_CMD_RESULT_IN_PROGRESS):
            self._finish(ArmReply(False, f"PX4: {bridge.ack_text(msg)}"))

    def _on_status(self, msg: VehicleStatus) -> None:
        self.status, self.status_heard = msg, self._now()[1]
        self._confirm()

    def _confirm(self) -> None:
        """Resolve the pending request once PX4's status shows what was asked."""
        p, st = self._pending, self.status
        if p is None or st is None:
            return
        armed, offboard = bridge.is_armed(st), bridge.is_offboard(st)
        if p[0] and armed and offboard:
            self._finish(ArmReply(True, "PX4 armed in offboard (VehicleStatus arming_state "
                                        f"{st.arming_state}, nav_state {st.nav_state})"))
        elif not p[0] and not armed:
            self._finish(ArmReply(True, "PX4 disarmed (VehicleStatus arming_state "
                                        f"{st.arming_state})"))

    def _check_deadline(self) -> None:
        p = self._pending
        if p is None or self._now()[1] < p[2]:
            return
        heard = ("no VehicleStatus heard on " + str(self.sub_status.topic_name)
                 if self.status is None else
                 f"VehicleStatus arming_state {self.status.arming_state}, nav_state "
                 f"{self.status.nav_state}")
        self._finish(ArmReply(False, f"PX4 did not confirm within {ARM_TIMEOUT:g} s "
                                     f"({heard}; commands sent: {sorted(p[3])})"))

    def stack_status(self) -> StackStatus | None:
        st = self.status
        if st is None:
            return StackStatus(False, False, None, f"no VehicleStatus yet on "
                                                   f"{self.sub_status.topic_name}")
        detail = f"arming_state {st.arming_state}, nav_state {st.nav_state}"
        if self.last_refusal:
            detail += f"; last refusal: {self.last_refusal}"
        return StackStatus(bridge.is_armed(st), bridge.is_offboard(st), self.status_heard,
                           detail)


class Px4RatesOutput(Px4Output):
    """``px4_rates``: body-rate offboard (see the module)."""

    name = "px4_rates"
    offboard_mode = "body_rate"

    def __init__(self, ctx: OutputContext) -> None:
        super().__init__(ctx)
        assert self.profile is not None
        try:
            #: the rate loop's gain K (3,) N m s/rad that px4-params loads onto PX4
            self.rate_gain = rate_loop_damping(self.profile)
        except ConfigError as exc:
            raise ConfigError(exc.source, exc.key, f"{exc.message} (output {self.name})") \
                from None
        self.pub_sp = self._pub(VehicleRatesSetpoint, PX4_RATES_SETPOINT,
                                PublisherEventCallbacks(use_default_callbacks=False))

    def _publish_setpoint(self, ts: int, out: TickOutput) -> None:
        w = out.omega_hat if out.omega_hat is not None else np.zeros(3)
        omega_sp = body_rate_setpoint(out.command.tau, self.rate_gain,
                                      np.asarray(out.board_damping, dtype=np.float64), w)
        self.pub_sp.publish(bridge.rates_setpoint(ts, omega_sp,
                                                  self.alloc.thrust_body(out.command.T)))


class Px4ThrustTorqueOutput(Px4Output):
    """``px4_thrust_torque``: thrust-and-torque offboard (see the module)."""

    name = "px4_thrust_torque"
    offboard_mode = "thrust_and_torque"

    def __init__(self, ctx: OutputContext) -> None:
        super().__init__(ctx)
        if any(d != 0.0 for d in ctx.law_board_damping):
            raise ConfigError(CONTROLLER_NODE, "gains.damping",
                              f"the law leaves {list(ctx.law_board_damping)} N m s/rad of "
                              f"rate damping to the board; output {self.name} bypasses PX4's "
                              "rate loop, so the law must damp itself (damping: controller)")
        quiet = PublisherEventCallbacks(use_default_callbacks=False)
        self.pub_thrust = self._pub(VehicleThrustSetpoint, PX4_THRUST_SETPOINT, quiet)
        self.pub_torque = self._pub(VehicleTorqueSetpoint, PX4_TORQUE_SETPOINT, quiet)

    def _publish_setpoint(self, ts: int, out: TickOutput) -> None:
        cmd = out.command
        self.pub_thrust.publish(bridge.thrust_setpoint(ts, self.alloc.thrust_body(cmd.T)))
        self.pub_torque.publish(bridge.torque_setpoint(ts, self.alloc.normalised_torque(cmd.tau)))


__all__ = ["ARM_TIMEOUT", "Px4Output", "Px4RatesOutput", "Px4ThrustTorqueOutput"]
