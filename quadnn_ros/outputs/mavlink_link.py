"""The MAVLink side of the ``mavlink_rates`` output, without ROS: one pymavlink UDP link.

Each :meth:`MavlinkRatesLink.send` (called from the tick that computed the command) packs one
``SET_ATTITUDE_TARGET`` (body rates + thrust, attitude ignored; :mod:`quadnn_core.vehicles.
mavlink`) and, every ``heartbeat_period`` of node time, the companion's ``HEARTBEAT``: both
exist only while ticks run, so when the law stops (a DISARMED tick, :meth:`stop`, the process
gone) the setpoint stream and the heartbeat end together, and the autopilot's own
offboard-loss failsafe takes over. Arming and the mode switch are sent only on
:meth:`request_arm` (``COMMAND_LONG``) and confirmed from the autopilot's ``HEARTBEAT``
(armed flag, custom mode); a ``COMMAND_ACK`` other than ACCEPTED/IN_PROGRESS is a refusal,
reported with its ``MAV_RESULT`` name and the autopilot's last ``STATUSTEXT``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from pymavlink import mavutil

from quadnn_core.control.loop import TickOutput
from quadnn_core.failsafe import Mode
from quadnn_core.vehicles import body_rate_setpoint
from quadnn_core.vehicles import mavlink as mv
from quadnn_ros.outputs.link_types import LinkReply, LinkRequest

#: The MAVLink dialect both ends speak (SET_ATTITUDE_TARGET, COMMAND_LONG are in common).
DIALECT = "common"
#: MAV_COMP_ID_ONBOARD_COMPUTER, MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID.
COMPANION_COMPONENT, COMPANION_TYPE, COMPANION_AUTOPILOT = 191, 18, 8
#: MAV_STATE_ACTIVE
STATE_ACTIVE = 4


def connection(url: str, source_system: int, source_component: int) -> Any:
    """A pymavlink connection (``udpout:HOST:PORT`` to an autopilot, ``udpin:...`` to listen)
    speaking :data:`DIALECT` in MAVLink 2 (PX4 and ArduPilot take both; pymavlink picks the
    wire version from ``MAVLINK20`` when it loads a dialect); a bad URL raises ``ValueError``
    naming it."""
    os.environ.setdefault("MAVLINK20", "1")
    if not url.startswith(("udpin:", "udpout:", "udp:", "tcp:", "serial:", "/dev/")):
        raise ValueError(f"mavlink url {url!r}: expected udpin:HOST:PORT, udpout:HOST:PORT, "
                         "tcp:HOST:PORT or a serial device")
    return mavutil.mavlink_connection(url, source_system=source_system,
                                      source_component=source_component, dialect=DIALECT)


@dataclass(frozen=True)
class AutopilotState:
    """What the autopilot's newest HEARTBEAT said (``t``: node time it arrived, s)."""

    armed: bool
    offboard: bool
    custom_mode: int
    t: float


class MavlinkRatesLink:
    """Body-rate setpoints to one autopilot over one MAVLink connection.

    Parameters
    ----------
    url : pymavlink connection string, e.g. ``udpout:127.0.0.1:14540`` (PX4 SITL's offboard
        port) or ``udpout:192.168.1.10:14550``.
    gain : (3,) N m s/rad, the autopilot's P-only rate gain per FRD axis (what ``quadnn
        vehicle px4-params`` loads).
    thrust_per_unit : N of collective thrust per unit of MAVLink ``thrust``.
    autopilot : ``px4`` or ``ardupilot`` (its offboard mode: OFFBOARD or GUIDED_NOGPS).
    heartbeat_period : s of node time between two companion HEARTBEATs.
    arm_timeout : s of node time an arm/disarm request waits for its confirmation.
    """

    def __init__(self, url: str, gain: ArrayLike, thrust_per_unit: float, *,
                 autopilot: str = "px4", target_system: int = 1, target_component: int = 1,
                 source_system: int = 255, heartbeat_period: float = 0.5,
                 arm_timeout: float = 3.0) -> None:
        if autopilot not in mv.AUTOPILOTS:
            raise ValueError(f"autopilot: expected one of {mv.AUTOPILOTS}, got {autopilot!r}")
        self.gain = np.asarray(gain, dtype=np.float64)
        if self.gain.shape != (3,) or not np.all(self.gain > 0.0):
            raise ValueError(f"gain: expected 3 positive N m s/rad, got {gain!r}")
        if not thrust_per_unit > 0.0:
            raise ValueError(f"thrust_per_unit: expected > 0 N, got {thrust_per_unit!r}")
        self.thrust_per_unit = float(thrust_per_unit)
        self.autopilot = autopilot
        self.target = (target_system, target_component)
        self.heartbeat_period = heartbeat_period
        self.arm_timeout = arm_timeout
        self.conn = connection(url, source_system, COMPANION_COMPONENT)
        self.t0: float | None = None
        self._next_heartbeat = -math.inf
        self.stopped: str | None = None
        self.paused = False  # a DISARMED tick: nothing is sent until a NOMINAL/HOLD tick
        self.state: AutopilotState | None = None
        self.last_statustext = ""
        self.last_refusal = ""
        self._request: LinkRequest | None = None
        self.setpoints_sent = 0
        self.heartbeats_sent = 0
        self.thrust_clipped = 0

    # -- the stream ----------------------------------------------------------------------------

    def send(self, out: TickOutput) -> bool:
        """One tick: the setpoint (and the heartbeat when due); False if nothing was sent
        (stopped, or a DISARMED tick)."""
        t = out.t
        self.poll(t)
        if self.stopped is not None:
            return False
        if out.mode is Mode.DISARMED:
            self.paused = True
            return False
        self.paused = False
        if self.t0 is None:
            self.t0 = t
        w_hat = np.zeros(3) if out.omega_hat is None else out.omega_hat
        omega_sp = body_rate_setpoint(out.command.tau, self.gain,
                                      np.asarray(out.board_damping), w_hat)
        thrust, clipped = mv.normalised_thrust(out.command.T, self.thrust_per_unit)
        self.thrust_clipped += int(clipped)
        p, q, r = mv.rates_field(omega_sp)
        if t >= self._next_heartbeat:  # before the setpoint: a tick's datagrams end with it
            self.conn.mav.heartbeat_send(COMPANION_TYPE, COMPANION_AUTOPILOT, 0, 0,
                                         STATE_ACTIVE)
            self.heartbeats_sent += 1
            self._next_heartbeat = t + self.heartbeat_period
        self.conn.mav.set_attitude_target_send(
            mv.time_boot_ms(t, self.t0), *self.target, mv.TYPE_MASK_BODY_RATES,
            mv.IGNORED_Q, p, q, r, thrust)
        self.setpoints_sent += 1
        return True

    def stop(self, reason: str) -> None:
        """The law stopped for good: nothing is sent any more (idempotent)."""
        if self.stopped is None:
            self.stopped = reason

    def close(self) -> None:
        self.stop("closed")
        self.conn.close()

    # -- what the autopilot says ---------------------------------------------------------------

    def poll(self, t: float) -> None:
        """Take every message waiting (non-blocking) and settle a pending request."""
        while (msg := self.conn.recv_match(blocking=False)) is not None:
            self._take(t, msg)
        req = self._request
        if req is not None and req.reply is None and t > req.deadline:
            state = "none" if self.state is None else (
                f"armed={self.state.armed}, offboard={self.state.offboard}")
            req.reply = LinkReply(False, f"no confirmation from the autopilot's HEARTBEAT "
                                         f"within {self.arm_timeout:g} s (last: {state})")

    def _take(self, t: float, msg: Any) -> None:
        kind = msg.get_type()
        if msg.get_srcSystem() != self.target[0]:
            return
        if kind == "HEARTBEAT" and msg.get_srcComponent() == self.target[1]:
            armed = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            self.state = AutopilotState(armed, mv.in_offboard(self.autopilot, msg.custom_mode),
                                        int(msg.custom_mode), t)
            req = self._request
            if req is not None and req.reply is None:
                if req.arm and armed and self.state.offboard:
                    req.reply = LinkReply(True, "armed and in offboard (autopilot HEARTBEAT)")
                elif not req.arm and not armed:
                    req.reply = LinkReply(True, "disarmed (autopilot HEARTBEAT)")
        elif kind == "STATUSTEXT":
            self.last_statustext = str(msg.text).rstrip("\x00")
        elif kind == "COMMAND_ACK":
            self._take_ack(msg)

    def _take_ack(self, msg: Any) -> None:
        ok = (mavutil.mavlink.MAV_RESULT_ACCEPTED, mavutil.mavlink.MAV_RESULT_IN_PROGRESS)
        if msg.result in ok:
            return
        enums = mavutil.mavlink.enums
        cmd = enums["MAV_CMD"][msg.command].name if msg.command in enums["MAV_CMD"] \
            else str(msg.command)
        result = enums["MAV_RESULT"][msg.result].name if msg.result in enums["MAV_RESULT"] \
            else str(msg.result)
        text = f" ({self.last_statustext})" if self.last_statustext else ""
        self.last_refusal = f"{cmd} refused: {result}{text}"
        req = self._request
        if req is not None and req.reply is None:
            req.reply = LinkReply(False, self.last_refusal)

    # -- arming on request ---------------------------------------------------------------------

    def request_arm(self, t: float) -> LinkRequest:
        """Ask for the offboard mode and arming (COMMAND_LONG x2); the returned request's
        ``reply`` is set by :meth:`poll` (HEARTBEAT armed + offboard, a refusal, or the
        timeout)."""
        m = mavutil.mavlink
        p1, p2, p3 = mv.set_mode_params(self.autopilot)
        self.conn.mav.command_long_send(*self.target, m.MAV_CMD_DO_SET_MODE, 0,
                                        p1, p2, p3, 0, 0, 0, 0)
        self.conn.mav.command_long_send(*self.target, m.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                        1, 0, 0, 0, 0, 0, 0)
        self.last_statustext = ""
        self._request = LinkRequest(True, t + self.arm_timeout)
        return self._request

    def request_disarm(self, t: float) -> LinkRequest:
        m = mavutil.mavlink
        self.conn.mav.command_long_send(*self.target, m.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                        0, 0, 0, 0, 0, 0, 0)
        self.last_statustext = ""
        self._request = LinkRequest(False, t + self.arm_timeout)
        return self._request


__all__ = ["AutopilotState", "MavlinkRatesLink", "connection"]
