"""``mavlink_rates``: SET_ATTITUDE_TARGET body rates + thrust over MAVLink with pymavlink.

PX4 (OFFBOARD, ``MAV_FWDEXTSP`` on) or ArduCopter (GUIDED_NOGPS, ``GUID_OPTIONS`` bit 3 so
that ``thrust`` is a throttle); docs/flying.md has each autopilot's checklist. The rate
setpoint makes the autopilot's P-only rate loop (``quadnn vehicle px4-params``) apply the law's
torque plus the board damping it assumes; the thrust is normalised with the profile's PX4
allocation. Parameters ``mavlink.*``; the stream, heartbeat and arming are
:class:`~quadnn_ros.outputs.mavlink_link.MavlinkRatesLink`'s.
"""

from __future__ import annotations

from msg_bridge.interfaces import CONTROLLER_NODE
from quadnn_core.config import ConfigError
from quadnn_core.vehicles import Px4Allocation
from quadnn_ros.outputs.base import OutputContext, StackStatus
from quadnn_ros.outputs.link_params import MavlinkParams
from quadnn_ros.outputs.mavlink_link import MavlinkRatesLink
from quadnn_ros.outputs.stack_link import LinkOutput
from quadnn_ros.ros_params import read_config
from quadnn_tools.params_files import load_vehicle
from quadnn_tools.vehicle_cli import board_damping as rate_loop_damping


def profile_constants(ctx: OutputContext, name: str) -> tuple[Px4Allocation, list[float]]:
    """The profile's PX4 allocation and the rate loop's gain K (3,) N m s/rad."""
    if ctx.vehicle_profile is None:
        raise ConfigError(CONTROLLER_NODE, "vehicle_profile",
                          f"'': output {name} needs the vehicle profile whose quadnn_vehicle "
                          "block gives the autopilot's allocation (CA_*)")
    vehicle = load_vehicle(ctx.vehicle_profile)
    if vehicle.stack != "px4":
        raise ConfigError(str(ctx.vehicle_profile), "stack",
                          f"'{vehicle.stack}': output {name} needs a px4 profile (its CA_* "
                          "give the thrust per unit)")
    return Px4Allocation.from_params(vehicle.px4), list(rate_loop_damping(ctx.vehicle_profile))


class MavlinkRatesOutput(LinkOutput):
    """``mavlink_rates`` (see the module)."""

    name = "mavlink_rates"

    def __init__(self, ctx: OutputContext) -> None:
        cfg = read_config(ctx.node, MavlinkParams, "mavlink.", source=CONTROLLER_NODE)
        alloc, gain = profile_constants(ctx, self.name)
        try:
            link = MavlinkRatesLink(cfg.url, gain, alloc.thrust_per_unit,
                                    autopilot=cfg.autopilot,
                                    target_system=cfg.target_system,
                                    target_component=cfg.target_component,
                                    heartbeat_period=cfg.heartbeat_period)
        except (ValueError, OSError) as exc:
            raise ConfigError(CONTROLLER_NODE, "mavlink.url", str(exc)) from None
        self.mav_link = link
        super().__init__(ctx, link, f"SET_ATTITUDE_TARGET and HEARTBEAT on {cfg.url}")

    def stack_status(self) -> StackStatus | None:
        st = self.mav_link.state
        refusal = f"; last refusal: {self.link.last_refusal}" if self.link.last_refusal else ""
        if st is None:
            return StackStatus(False, False, None, f"no autopilot HEARTBEAT yet{refusal}")
        return StackStatus(st.armed, st.offboard, st.t,
                           f"custom_mode 0x{st.custom_mode:08X}{refusal}")


__all__ = ["MavlinkRatesOutput", "profile_constants"]
