"""MAVLink autopilot test double: PX4's offboard body-rate behaviour over real MAVLink/UDP.

A test double, not PX4: pymavlink parses the companion's datagrams on a loopback UDP port and
the double answers as PX4 documents it (docs/flying.md), from the vehicle profile:

- ``HEARTBEAT`` every ``heartbeat_period`` s of sim time, with the armed flag in ``base_mode``
  and PX4's custom main mode (6 = OFFBOARD) in ``custom_mode``;
- ``COMMAND_LONG``: ``MAV_CMD_DO_SET_MODE`` to OFFBOARD is accepted only after a setpoint
  stream (PX4 refuses offboard without one: ``TEMPORARILY_REJECTED``), arming is accepted
  unless ``refuse_arm`` names a pre-flight failure (then ``DENIED`` with a ``STATUSTEXT``);
  each answered with ``COMMAND_ACK``;
- ``SET_ATTITUDE_TARGET`` with ``type_mask`` ATTITUDE_IGNORE: body rates and thrust, applied
  by a P-only rate loop of gain ``K`` (N m s/rad, per FRD axis) at the board rate: the
  simulator's own flight-board model with ``board.rate_damping = K`` (the double holds the
  torque ``K Omega_sp``, the board subtracts ``K Omega``), thrust ``thrust * thrust_per_unit``;
- setpoint timeout (``COM_OF_LOSS_T``): no setpoint for ``setpoint_timeout`` s in OFFBOARD ->
  the mode drops to the failsafe (rates zero, thrust decaying: a stand-in for PX4's land
  fallback) and the HEARTBEAT says so.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from pymavlink import mavutil

from quadnn_core.types import Command
from quadnn_core.vehicles import mavlink as mv
from quadnn_ros.outputs.mavlink_link import connection

#: MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4; MAV_STATE_STANDBY / ACTIVE.
QUADROTOR, AUTOPILOT_PX4 = 2, 12
STANDBY, ACTIVE = 3, 4
#: PX4's custom main modes the double reports: MANUAL before offboard, POSCTL after a loss.
MAIN_MANUAL, MAIN_FAILSAFE = 1, 3


@dataclass(frozen=True)
class Setpoint:
    """The newest accepted SET_ATTITUDE_TARGET: FRD rates rad/s (3,), thrust [0, 1], the sim
    time it was taken, and its ``time_boot_ms``."""

    omega: np.ndarray
    thrust: float
    t: float
    time_boot_ms: int


class MavlinkAutopilotDouble:
    """The autopilot side of a MAVLink link (see the module).

    Parameters
    ----------
    url : where to listen, ``udpin:127.0.0.1:PORT``.
    gain : (3,) N m s/rad, the P-only rate loop's gain (MC_*RATE_K * _P / scale).
    thrust_per_unit : N of collective thrust per unit of ``thrust``.
    setpoint_timeout : s, COM_OF_LOSS_T.
    armed, offboard : the state it starts in (a flight test starts after the handshake).
    refuse_arm : '' to accept arming, else the pre-flight failure it reports.
    """

    def __init__(self, url: str, gain: ArrayLike, thrust_per_unit: float, *,
                 setpoint_timeout: float = 0.5, heartbeat_period: float = 1.0,
                 armed: bool = False, offboard: bool = False, refuse_arm: str = "",
                 system: int = 1, component: int = 1, failsafe_decay: float = 0.5) -> None:
        self.conn = connection(url, system, component)
        self.gain = np.asarray(gain, dtype=np.float64)
        self.thrust_per_unit = float(thrust_per_unit)
        self.setpoint_timeout = setpoint_timeout
        self.heartbeat_period = heartbeat_period
        self.armed = armed
        self.offboard = offboard
        self.failsafe = False
        self.refuse_arm = refuse_arm
        self.failsafe_decay = failsafe_decay
        self.setpoint: Setpoint | None = None
        self.setpoints = 0
        self.rejected_setpoints = 0
        self.companion_heartbeats: list[float] = []  # sim times of the companion's HEARTBEATs
        self.setpoint_times: list[float] = []
        self.acks: list[tuple[int, int]] = []
        self._next_heartbeat = 0.0
        self._t_failsafe = math.nan
        self._t_first: float | None = None
        self._peer = False

    @property
    def address(self) -> tuple[str, int]:
        """The UDP address it listens on (``udpin:...:0`` takes a free port)."""
        host, port = self.conn.port.getsockname()[:2]
        return str(host), int(port)

    # -- receiving -----------------------------------------------------------------------------

    def serve(self, t: float, wait_setpoints: int = 0, timeout: float = 2.0) -> int:
        """Take what arrived by sim time ``t`` (and send the HEARTBEAT when due). With
        ``wait_setpoints`` > 0, wait (at most ``timeout`` s of wall time) until that many
        new setpoints arrived: the lockstep of a closed-loop test. Returns the setpoints
        taken."""
        before = self.setpoints
        while (msg := self.conn.recv_match(blocking=False)) is not None:
            self._take(t, msg)
        deadline = time.monotonic() + timeout
        while self.setpoints - before < wait_setpoints:
            left = deadline - time.monotonic()
            if left <= 0.0:
                break
            msg = self.conn.recv_match(blocking=True, timeout=min(left, 0.05))
            if msg is not None:
                self._take(t, msg)
        self._watchdog(t)
        if t >= self._next_heartbeat and self._peer:
            self._heartbeat()
            self._next_heartbeat = t + self.heartbeat_period
        return self.setpoints - before

    def _take(self, t: float, msg: Any) -> None:
        self._peer = True
        kind = msg.get_type()
        if kind == "SET_ATTITUDE_TARGET":
            if not msg.type_mask & mv.TYPE_MASK_BODY_RATES or not 0.0 <= msg.thrust <= 1.0:
                self.rejected_setpoints += 1
                return
            self.setpoint = Setpoint(np.array([msg.body_roll_rate, msg.body_pitch_rate,
                                               msg.body_yaw_rate]), float(msg.thrust), t,
                                     int(msg.time_boot_ms))
            self.setpoints += 1
            self.setpoint_times.append(t)
        elif kind == "HEARTBEAT":
            self.companion_heartbeats.append(t)
        elif kind == "COMMAND_LONG":
            self._command(t, msg)

    def _command(self, t: float, msg: Any) -> None:
        m = mavutil.mavlink
        result = m.MAV_RESULT_UNSUPPORTED
        if msg.command == m.MAV_CMD_DO_SET_MODE:
            if int(msg.param2) != mv.PX4_MAIN_MODE_OFFBOARD:
                result = m.MAV_RESULT_UNSUPPORTED
            elif not self._stream_fresh(t):
                self._text("Offboard: no setpoint stream, not switching")
                result = m.MAV_RESULT_TEMPORARILY_REJECTED
            else:
                self.offboard, self.failsafe = True, False
                result = m.MAV_RESULT_ACCEPTED
        elif msg.command == m.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 == 1.0 and self.refuse_arm:
                self._text(f"Arming denied: {self.refuse_arm}")
                result = m.MAV_RESULT_DENIED
            else:
                self.armed = msg.param1 == 1.0
                result = m.MAV_RESULT_ACCEPTED
        self.acks.append((int(msg.command), int(result)))
        self.conn.mav.command_ack_send(msg.command, result)
        if result == m.MAV_RESULT_ACCEPTED:
            self._heartbeat()  # the state change is reported at once

    def _stream_fresh(self, t: float) -> bool:
        sp = self.setpoint
        return sp is not None and t - sp.t <= self.setpoint_timeout

    def _watchdog(self, t: float) -> None:
        if self._t_first is None:  # handed over in offboard: the stream counts from here
            self._t_first = t
        sp = self.setpoint
        last = sp.t if sp is not None else self._t_first
        if self.offboard and t - last > self.setpoint_timeout:
            self.offboard, self.failsafe = False, True
            self._t_failsafe = t
            self._text("Failsafe: offboard setpoints lost")
            self._heartbeat()

    def _text(self, text: str) -> None:
        self.conn.mav.statustext_send(mavutil.mavlink.MAV_SEVERITY_WARNING, text.encode())

    def _heartbeat(self) -> None:
        if not self._peer:
            return
        m = mavutil.mavlink
        base = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (m.MAV_MODE_FLAG_SAFETY_ARMED
                                                      if self.armed else 0)
        main = (mv.PX4_MAIN_MODE_OFFBOARD if self.offboard
                else MAIN_FAILSAFE if self.failsafe else MAIN_MANUAL)
        self.conn.mav.heartbeat_send(QUADROTOR, AUTOPILOT_PX4, base,
                                     main << mv.PX4_MAIN_MODE_SHIFT,
                                     ACTIVE if self.armed else STANDBY)

    # -- what the vehicle gets -----------------------------------------------------------------

    def command(self, t: float) -> Command:
        """The held command from sim time ``t`` on: thrust and ``K Omega_sp`` (the board
        model subtracts ``K Omega``); zero when disarmed; the failsafe's level, decaying
        thrust after a setpoint loss."""
        sp = self.setpoint
        if not self.armed or sp is None:
            return Command(0.0, np.zeros(3))
        T = mv.thrust_from_normalised(sp.thrust, self.thrust_per_unit)
        if self.failsafe:
            return Command(T * math.exp(-self.failsafe_decay * (t - self._t_failsafe)),
                           np.zeros(3))
        return Command(T, self.gain * sp.omega)

    def close(self) -> None:
        self.conn.close()


__all__ = ["MavlinkAutopilotDouble", "Setpoint"]
