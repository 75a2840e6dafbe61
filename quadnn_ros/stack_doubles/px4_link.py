"""The ROS side of the PX4 test double (:mod:`quadnn_ros.stack_doubles.px4`) in the sim node.

PX4's topics with PX4's QoS (:mod:`msg_bridge.interfaces`, px4_msgs 1.16): offboard setpoints
become the vehicle's held command and its board's rate loop, each ``VehicleCommand`` is
answered with a ``VehicleCommandAck``, and ``VehicleStatus`` is published every
``px4.status_period`` of sim time and at each change. Imported only with ``input: px4``.
"""

from __future__ import annotations

from collections.abc import Callable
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

from msg_bridge import px4 as px4_bridge
from msg_bridge.interfaces import (
    PX4_OFFBOARD_CONTROL_MODE,
    PX4_RATES_SETPOINT,
    PX4_THRUST_SETPOINT,
    PX4_TORQUE_SETPOINT,
    PX4_VEHICLE_COMMAND,
    PX4_VEHICLE_COMMAND_ACK,
    PX4_VEHICLE_STATUS,
)
from quadnn_core.sim.session import TIME_TOL
from quadnn_core.types import Command
from quadnn_ros.qos import profile
from quadnn_ros.stack_doubles.px4 import ARMING_ARMED, ARMING_DISARMED, Px4Double


class Px4Link:
    """The double on one sim vehicle (``vehicle``: the sim node's ``Vehicle``: ``now()``,
    ``take_command(stamp, cmd)``, ``apply(cmd)``, ``session``)."""

    def __init__(self, node: Any, vehicle: Any, double: Px4Double) -> None:
        self.node, self.vehicle, self.double = node, vehicle, double

        def sub(cls: type, topic: Any, cb: Callable[[Any], None]) -> Any:
            return node.create_subscription(cls, topic.name, cb, profile(topic))

        self.sub_mode = sub(OffboardControlMode, PX4_OFFBOARD_CONTROL_MODE, self._on_mode)
        self.sub_rates = sub(VehicleRatesSetpoint, PX4_RATES_SETPOINT, self._on_rates)
        self.sub_thrust = sub(VehicleThrustSetpoint, PX4_THRUST_SETPOINT, self._on_thrust)
        self.sub_torque = sub(VehicleTorqueSetpoint, PX4_TORQUE_SETPOINT, self._on_torque)
        # commands come in bursts (offboard, then arm): PX4 queues 8 (ORB_QUEUE_LENGTH)
        self.sub_cmd = node.create_subscription(
            VehicleCommand, PX4_VEHICLE_COMMAND.name, self._on_command,
            profile(PX4_VEHICLE_COMMAND, depth=VehicleCommand.ORB_QUEUE_LENGTH))
        self.pub_status = node.create_publisher(VehicleStatus, PX4_VEHICLE_STATUS.name,
                                                profile(PX4_VEHICLE_STATUS))
        self.pub_ack = node.create_publisher(VehicleCommandAck, PX4_VEHICLE_COMMAND_ACK.name,
                                             profile(PX4_VEHICLE_COMMAND_ACK))
        self._thrust: tuple[float, Any] | None = None
        self._torque: tuple[float, Any] | None = None
        self.next_status = 0.0
        self.stream_lost = False  # lockstep: the controller stopped answering (no wait)
        self.setpoints = 0
        self.events: list[str] = []

    def subscriptions(self) -> list[Any]:
        """Every subscription of the double's ROS side (PX4's ``/fmu/in`` topics)."""
        return [self.sub_mode, self.sub_rates, self.sub_thrust, self.sub_torque, self.sub_cmd]

    def _on_mode(self, msg: Any) -> None:
        self.double.heartbeat(self.vehicle.now(), px4_bridge.offboard_mode_of(msg))
        self.stream_lost = False

    def _on_rates(self, msg: Any) -> None:
        stamp, omega_sp, thrust_body = px4_bridge.rates_of(msg)
        self.setpoints += 1
        self.vehicle.take_command(stamp, self.double.rates_command(omega_sp, thrust_body))

    def _on_thrust(self, msg: Any) -> None:
        self._thrust = px4_bridge.xyz_of(msg)
        self._pair()

    def _on_torque(self, msg: Any) -> None:
        self._torque = px4_bridge.xyz_of(msg)
        self._pair()

    def _pair(self) -> None:
        """A thrust and a torque setpoint of one timestamp make one command."""
        a, b = self._thrust, self._torque
        if a is None or b is None or abs(a[0] - b[0]) > 1e-7:
            return
        self._thrust = self._torque = None
        self.setpoints += 1
        self.vehicle.take_command(a[0], self.double.thrust_torque_command(a[1], b[1]))

    def _on_command(self, msg: Any) -> None:
        t = self.vehicle.now()
        ans = self.double.command(t, int(msg.command), float(msg.param1), float(msg.param2))
        self.pub_ack.publish(VehicleCommandAck(
            timestamp=px4_bridge.timestamp_us(round(t * 1e9)), command=ans.command,
            result=ans.result, result_param1=ans.result_param1, target_system=1,
            target_component=1, from_external=False))
        text = f"PX4 double: command {ans.command} at t = {t:.3f} s: {ans.reason}"
        self.events.append(text)
        self.node.get_logger().info(text)
        self.update(t)

    def update(self, t: float) -> None:
        """Watchdog, the motors after a change, and the status when due (sim time ``t``)."""
        note = self.double.watchdog(t)
        if note is not None:
            self.events.append(note)
            self.node.get_logger().warning(f"PX4 double: {note}")
        if self.double.changed:
            if not self.double.armed:  # motors off now
                self.vehicle.apply(Command(0.0, np.zeros(3)))
            else:
                self.vehicle.session.set_board(self.double.board())
        if self.double.changed or t >= self.next_status - TIME_TOL:
            self.double.changed = False
            self.next_status = t + self.double.params.status_period
            d = self.double
            self.pub_status.publish(VehicleStatus(
                timestamp=px4_bridge.timestamp_us(round(t * 1e9)),
                arming_state=ARMING_ARMED if d.armed else ARMING_DISARMED,
                nav_state=d.nav_state, failsafe=d.failsafe,
                pre_flight_checks_pass=d.params.preflight_checks_pass, system_id=1,
                component_id=1, vehicle_type=VehicleStatus.VEHICLE_TYPE_ROTARY_WING))

    def summary(self) -> dict[str, Any]:
        d = self.double
        return {"heartbeats": d.heartbeats, "setpoints": self.setpoints, "armed": d.armed,
                "nav_state": d.nav_state, "failsafe": d.failsafe, "events": list(self.events)}


__all__ = ["Px4Link"]
