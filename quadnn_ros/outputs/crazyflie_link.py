"""The Crazyflie side of the ``crazyflie_rates`` output, without ROS: cflib over one link.

cflib's own :class:`~cflib.crazyflie.commander.Commander` packs the setpoints (legacy RPYT:
port 3, ``<fffH`` roll, -pitch, yaw rate in deg/s and a uint16 thrust; rate mode with
``flightmode.stabModeRoll/Pitch/Yaw = 0``, docs/vehicles.md section 3) and cflib's link driver
for the URI carries them (``radio://0/80/2M/E7E7E7E7E7`` on a vehicle, ``udp://HOST:PORT`` for
the SITL/test double). A full :class:`~cflib.crazyflie.Crazyflie` connection downloads the
log and parameter TOCs first, which a double cannot answer cheaply: the commander is driven
over the link driver directly (:class:`CrtpLink` gives it ``send_packet``), as cflib's
Commander allows (it only needs an object with ``send_packet``).

One setpoint per tick, from the tick: when the law stops (a DISARMED tick, :meth:`stop`) one
STOP setpoint (motors off) is sent and nothing after it; without setpoints the firmware's
commander watchdog levels the vehicle after 0.5 s and stops the motors after 2 s. Arming on
request: the supervisor's arm command (port 9), confirmed by its state bitfield
(``BIT_IS_ARMED``), refused by its arm response.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import Any

import cflib.crtp
import numpy as np
from cflib.crazyflie import supervisor as sv
from cflib.crazyflie.commander import Commander
from cflib.crtp.crtpstack import CRTPPacket, CRTPPort
from numpy.typing import ArrayLike

from quadnn_core.control.loop import TickOutput
from quadnn_core.failsafe import Mode
from quadnn_core.vehicles import CrazyflieParams, body_rate_setpoint
from quadnn_core.vehicles import crazyflie as cf
from quadnn_ros.outputs.link_types import LinkReply, LinkRequest

#: Response bit of a supervisor command's answer.
RESPONSE = 0x80


def open_link(uri: str) -> Any:
    """cflib's link driver for ``uri`` (``ValueError`` naming the URI if none takes it)."""
    if not cflib.crtp.CLASSES:
        cflib.crtp.init_drivers()
    errors: list[str] = []
    driver = cflib.crtp.get_link_driver(uri, link_error_callback=errors.append)
    if driver is None:
        raise ValueError(f"crazyflie uri {uri!r}: no cflib link driver takes it (expected "
                         "radio://0/80/2M/E7E7E7E7E7, usb://0 or udp://HOST:PORT)")
    return driver


class CrtpLink:
    """What cflib's Commander needs of a Crazyflie (``send_packet``), on a link driver; the
    packets that come back are handed to per-port callbacks by :meth:`poll`."""

    def __init__(self, driver: Any) -> None:
        self.driver = driver
        self.callbacks: dict[int, list[Callable[[CRTPPacket], None]]] = {}
        self.sent = 0

    def send_packet(self, pk: CRTPPacket) -> None:
        self.driver.send_packet(pk)
        self.sent += 1

    def add_port_callback(self, port: int, cb: Callable[[CRTPPacket], None]) -> None:
        self.callbacks.setdefault(port, []).append(cb)

    def poll(self) -> None:
        while (pk := self.driver.receive_packet(0)) is not None:
            for cb in self.callbacks.get(pk.port, []):
                cb(pk)

    def close(self) -> None:
        self.driver.close()


class CrazyflieRatesLink:
    """Rate setpoints and 16-bit thrust to one Crazyflie.

    Parameters
    ----------
    uri : cflib link URI.
    gain : (3,) N m s/rad, the firmware rate PID's ``kp`` in SI (``quadnn vehicle
        crazyflie-params`` loads ``kp = gain / (N m per unit) * pi / 180``).
    params : the firmware's constants (thrust per unit, cap).
    """

    def __init__(self, uri: str, gain: ArrayLike, params: CrazyflieParams, *,
                 arm_timeout: float = 3.0) -> None:
        self.gain = np.asarray(gain, dtype=np.float64)
        if self.gain.shape != (3,) or not np.all(self.gain > 0.0):
            raise ValueError(f"gain: expected 3 positive N m s/rad, got {gain!r}")
        self.params = params
        self.arm_timeout = arm_timeout
        self.link = CrtpLink(open_link(uri))
        self.link.add_port_callback(CRTPPort.SUPERVISOR, self._on_supervisor)
        self.commander = Commander(self.link)
        self.stopped: str | None = None
        self.paused = False
        self.setpoints_sent = 0
        self.thrust_clipped = 0
        self.bitfield: int | None = None
        self.bitfield_t: float | None = None
        self.last_refusal = ""
        self._request: LinkRequest | None = None
        self._t = -math.inf

    def send(self, out: TickOutput) -> bool:
        """One tick's setpoint; False if nothing streams (stopped, or a DISARMED tick, which
        sends one STOP setpoint)."""
        self.poll(out.t)
        if self.stopped is not None:
            return False
        if out.mode is Mode.DISARMED:
            if not self.paused:
                self.commander.send_stop_setpoint()
            self.paused = True
            return False
        self.paused = False
        w_hat = np.zeros(3) if out.omega_hat is None else out.omega_hat
        omega_sp = body_rate_setpoint(out.command.tau, self.gain,
                                      np.asarray(out.board_damping), w_hat)
        roll, pitch, yawrate = (float(x) for x in cf.rates_to_cflib(omega_sp))
        thrust, clipped = cf.thrust_command(out.command.T, self.params)
        self.thrust_clipped += int(clipped)
        self.commander.send_setpoint(roll, pitch, yawrate, thrust)
        self.setpoints_sent += 1
        return True

    def stop(self, reason: str) -> None:
        """The law stopped for good: one STOP setpoint (motors off), then nothing."""
        if self.stopped is None:
            if not self.paused:
                self.commander.send_stop_setpoint()
            self.stopped = reason

    def close(self) -> None:
        self.stop("closed")
        self.link.close()

    # -- supervisor ----------------------------------------------------------------------------

    def poll(self, t: float) -> None:
        """Take the packets that came back; settle a pending request (or time it out)."""
        self._t = t
        self.link.poll()
        req = self._request
        if req is not None and req.reply is None:
            if self.bitfield is not None:
                armed = is_armed(self.bitfield)
                if armed == req.arm:
                    req.reply = LinkReply(True, f"{'armed' if armed else 'disarmed'} "
                                                f"(supervisor state 0x{self.bitfield:04X})")
                    return
            if t > req.deadline:
                req.reply = LinkReply(False, "no confirmation from the supervisor within "
                                             f"{self.arm_timeout:g} s")
            else:
                self._query_state()

    def _query_state(self) -> None:
        pk = CRTPPacket()
        pk.set_header(CRTPPort.SUPERVISOR, sv.SUPERVISOR_CH_INFO)
        pk.data = [sv.CMD_GET_STATE_BITFIELD]
        self.link.send_packet(pk)

    def _on_supervisor(self, pk: CRTPPacket) -> None:
        data = bytes(pk.data)
        if not data or not data[0] & RESPONSE:
            return
        cmd = data[0] & 0x7F
        if cmd == sv.CMD_GET_STATE_BITFIELD:
            self.bitfield = int.from_bytes(data[1:], byteorder="little")
            self.bitfield_t = self._t
        elif cmd == sv.CMD_ARM_SYSTEM and len(data) >= 3:
            success, is_armed = bool(data[1]), bool(data[2])
            req = self._request
            if not success and req is not None and req.reply is None:
                state = "" if self.bitfield is None else \
                    f": {', '.join(state_names(self.bitfield)) or 'no state bit set'}"
                self.last_refusal = f"arm request refused by the supervisor{state}"
                req.reply = LinkReply(False, self.last_refusal)
            elif success:
                self.bitfield = (self.bitfield or 0) & ~(1 << sv.BIT_IS_ARMED) | \
                    int(is_armed) << sv.BIT_IS_ARMED

    def request_arm(self, t: float) -> LinkRequest:
        """Arm via the supervisor (and one zero-thrust setpoint: the commander's thrust lock
        opens on it); confirmed by the state bitfield."""
        return self._arm(t, True)

    def request_disarm(self, t: float) -> LinkRequest:
        return self._arm(t, False)

    def _arm(self, t: float, arm: bool) -> LinkRequest:
        self.bitfield = None
        pk = CRTPPacket()
        pk.set_header(CRTPPort.SUPERVISOR, sv.SUPERVISOR_CH_COMMAND)
        pk.data = struct.pack("<BB", sv.CMD_ARM_SYSTEM, int(arm))
        self.link.send_packet(pk)
        if arm:
            self.commander.send_setpoint(0.0, 0.0, 0.0, 0)
        self._request = LinkRequest(arm, t + self.arm_timeout)
        self._query_state()
        return self._request


def state_names(bitfield: int) -> list[str]:
    """cflib's names of the supervisor state bits set in ``bitfield``."""
    return [name for i, name in enumerate(sv.Supervisor.STATES) if bitfield >> i & 1]


def is_armed(bitfield: int) -> bool:
    """The supervisor's ``BIT_IS_ARMED``."""
    return bool(bitfield >> sv.BIT_IS_ARMED & 1)


__all__ = ["CrazyflieRatesLink", "CrtpLink", "is_armed", "open_link", "state_names"]
