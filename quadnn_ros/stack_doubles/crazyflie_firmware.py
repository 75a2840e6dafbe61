"""Crazyflie firmware test double: CRTP over cflib's UDP link driver, rate mode, watchdog.

A test double, not the firmware: it listens where cflib's UDP driver sends
(``udp://127.0.0.1:PORT``, one CRTP packet per datagram: header byte, payload), decodes the
packets with cflib's :class:`~cflib.crtp.crtpstack.CRTPPacket` and the firmware's layouts, and
answers as the firmware documents (docs/flying.md), from the vehicle profile:

- legacy RPYT setpoint (port 3, ``<fffH``: roll, pitch as cflib put it on the wire, yaw rate
  deg/s, thrust uint16) in rate mode; thrust capped at ``thrust_cap``, one unit
  ``CrazyflieParams.thrust_per_unit`` N; the rate PID's ``kp`` (firmware units per deg/s) as a
  P-only loop at the board rate: the simulator's flight-board model with
  ``board.rate_damping = K``, ``K`` = :func:`quadnn_core.vehicles.crazyflie.rate_damping`
  of ``kp``;
- generic-commander STOP (port 7, type 0): motors off until the next setpoint;
- supervisor (port 9): arm command and state bitfield (``BIT_IS_ARMED``, ``BIT_CAN_BE_ARMED``);
  ``refuse_arm`` makes the arm response fail;
- commander watchdog: no setpoint for 0.5 s -> level (rates zero, thrust kept), 2 s -> motors
  off.
"""

from __future__ import annotations

import select
import socket
import struct
import time
from dataclasses import dataclass

import numpy as np
from cflib.crazyflie import supervisor as sv
from cflib.crazyflie.commander import TYPE_STOP
from cflib.crtp.crtpstack import CRTPPacket, CRTPPort
from numpy.typing import ArrayLike

from quadnn_core.types import Command
from quadnn_core.vehicles import CrazyflieParams
from quadnn_core.vehicles import crazyflie as cf

#: Firmware commander watchdog (commander.h): level after, motors off after, s.
WATCHDOG_LEVEL, WATCHDOG_SHUTDOWN = 0.5, 2.0
_RPYT = struct.Struct("<fffH")


@dataclass(frozen=True)
class RateSetpoint:
    """The newest RPYT setpoint: FRD rates rad/s (3,), thrust (commander units), sim time."""

    omega: np.ndarray
    thrust: int
    t: float


class CrazyflieFirmwareDouble:
    """The vehicle side of a cflib UDP link (see the module).

    Parameters
    ----------
    host, port : where cflib's UDP driver sends (``udp://host:port``).
    kp : (3,) the rate PID's ``pid_rate.{roll,pitch,yaw}_kp`` (``quadnn vehicle
        crazyflie-params``).
    params : the firmware's constants.
    """

    def __init__(self, host: str, port: int, kp: ArrayLike, params: CrazyflieParams, *,
                 armed: bool = False, refuse_arm: bool = False) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.params = params
        self.gain = cf.rate_damping(np.asarray(kp, dtype=np.float64), params)
        self.armed = armed
        self.refuse_arm = refuse_arm
        self.setpoint: RateSetpoint | None = None
        self.stopped = False
        self.setpoints = 0
        self.setpoint_times: list[float] = []
        self.stops: list[float] = []
        self.capped = 0
        self._peer: tuple[str, int] | None = None

    @property
    def address(self) -> tuple[str, int]:
        host, port = self.sock.getsockname()[:2]
        return str(host), int(port)

    def serve(self, t: float, wait_setpoints: int = 0, timeout: float = 2.0) -> int:
        """Take what arrived by sim time ``t``; with ``wait_setpoints``, wait (at most
        ``timeout`` wall s) for that many new setpoints. Returns the setpoints taken."""
        before = self.setpoints
        deadline = time.monotonic() + timeout
        while True:
            self._drain(t)
            left = deadline - time.monotonic()
            if self.setpoints - before >= wait_setpoints or left <= 0.0:
                break
            select.select([self.sock], [], [], min(left, 0.05))
        return self.setpoints - before

    def _drain(self, t: float) -> None:
        while True:
            try:
                data, peer = self.sock.recvfrom(64)
            except BlockingIOError:
                return
            self._peer = peer
            if data:
                self._take(t, CRTPPacket(header=data[0], data=data[1:]))

    def _take(self, t: float, pk: CRTPPacket) -> None:
        payload = bytes(pk.data)
        if pk.port == CRTPPort.COMMANDER and len(payload) == _RPYT.size:
            roll, pitch_wire, yawrate, thrust = _RPYT.unpack(payload)
            # cflib put -pitch on the wire; the FRD mapping is the output's inverse
            omega = cf.rates_from_cflib(np.array([roll, -pitch_wire, yawrate]))
            if thrust > self.params.thrust_cap:
                self.capped += 1
                thrust = self.params.thrust_cap
            self.setpoint = RateSetpoint(omega, int(thrust), t)
            self.stopped = False
            self.setpoints += 1
            self.setpoint_times.append(t)
        elif pk.port == CRTPPort.COMMANDER_GENERIC and payload[:1] == bytes([TYPE_STOP]):
            self.stopped = True
            self.stops.append(t)
        elif pk.port == CRTPPort.SUPERVISOR and payload:
            self._supervisor(pk.channel, payload)

    def _supervisor(self, channel: int, payload: bytes) -> None:
        cmd = payload[0]
        if channel == sv.SUPERVISOR_CH_INFO and cmd == sv.CMD_GET_STATE_BITFIELD:
            bits = (1 << sv.BIT_CAN_BE_ARMED) * int(not self.refuse_arm) | \
                (1 << sv.BIT_IS_ARMED) * int(self.armed)
            self._reply(channel, bytes([cmd | 0x80]) + struct.pack("<H", bits))
        elif channel == sv.SUPERVISOR_CH_COMMAND and cmd == sv.CMD_ARM_SYSTEM:
            want = bool(payload[1]) if len(payload) > 1 else False
            ok = not (want and self.refuse_arm)
            if ok:
                self.armed = want
            self._reply(channel, bytes([cmd | 0x80, int(ok), int(self.armed)]))

    def _reply(self, channel: int, payload: bytes) -> None:
        if self._peer is None:
            return
        pk = CRTPPacket()
        pk.set_header(CRTPPort.SUPERVISOR, channel)
        self.sock.sendto(bytes([pk.header]) + payload, self._peer)

    def command(self, t: float) -> Command:
        """The held command from sim time ``t`` on: thrust and ``K Omega_sp``; the
        watchdog's level hold, or motors off (disarmed, stopped, or silent for 2 s)."""
        sp = self.setpoint
        if not self.armed or sp is None or self.stopped:
            return Command(0.0, np.zeros(3))
        age = t - sp.t
        if age > WATCHDOG_SHUTDOWN:
            return Command(0.0, np.zeros(3))
        T = cf.thrust_from_command(sp.thrust, self.params)
        if age > WATCHDOG_LEVEL:
            return Command(T, np.zeros(3))
        return Command(T, self.gain * sp.omega)

    def close(self) -> None:
        self.sock.close()


__all__ = ["WATCHDOG_LEVEL", "WATCHDOG_SHUTDOWN", "CrazyflieFirmwareDouble", "RateSetpoint"]
