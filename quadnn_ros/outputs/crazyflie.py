"""``crazyflie_rates``: rate-mode setpoints and 16-bit thrust through cflib on a link URI.

Needs the firmware's rate mode and P-only rate PID (``quadnn vehicle crazyflie-params``);
docs/flying.md has the checklist. Parameter ``crazyflie.uri``; the stream, the STOP setpoint
and the supervisor handshake are :class:`~quadnn_ros.outputs.crazyflie_link.
CrazyflieRatesLink`'s.
"""

from __future__ import annotations

from msg_bridge.interfaces import CONTROLLER_NODE
from quadnn_core.config import ConfigError
from quadnn_ros.outputs.base import OutputContext, StackStatus
from quadnn_ros.outputs.crazyflie_link import CrazyflieRatesLink, is_armed, state_names
from quadnn_ros.outputs.link_params import CrazyflieLinkParams
from quadnn_ros.outputs.stack_link import LinkOutput
from quadnn_ros.ros_params import read_config
from quadnn_tools.params_files import load_vehicle
from quadnn_tools.vehicle_cli import board_damping as rate_loop_damping


class CrazyflieRatesOutput(LinkOutput):
    """``crazyflie_rates`` (see the module)."""

    name = "crazyflie_rates"

    def __init__(self, ctx: OutputContext) -> None:
        cfg = read_config(ctx.node, CrazyflieLinkParams, "crazyflie.", source=CONTROLLER_NODE)
        if ctx.vehicle_profile is None:
            raise ConfigError(CONTROLLER_NODE, "vehicle_profile",
                              f"'': output {self.name} needs the vehicle profile whose "
                              "quadnn_vehicle block gives the firmware's constants")
        vehicle = load_vehicle(ctx.vehicle_profile)
        if vehicle.stack != "crazyflie":
            raise ConfigError(str(ctx.vehicle_profile), "stack",
                              f"'{vehicle.stack}': output {self.name} needs a crazyflie "
                              "profile")
        try:
            link = CrazyflieRatesLink(cfg.uri, rate_loop_damping(ctx.vehicle_profile),
                                      vehicle.crazyflie)
        except Exception as exc:  # cflib's drivers raise plain Exception (no radio, ...)
            raise ConfigError(CONTROLLER_NODE, "crazyflie.uri", f"{cfg.uri!r}: {exc}") \
                from None
        self.cf_link = link
        super().__init__(ctx, link, f"rate setpoints on {cfg.uri}")

    def stack_status(self) -> StackStatus | None:
        bits, t = self.cf_link.bitfield, self.cf_link.bitfield_t
        refusal = f"; last refusal: {self.link.last_refusal}" if self.link.last_refusal else ""
        if bits is None:
            return StackStatus(False, False, t, f"no supervisor state yet{refusal}")
        armed = is_armed(bits)
        return StackStatus(armed, armed and not self.cf_link.paused, t,
                           f"supervisor: {', '.join(state_names(bits)) or 'none'}{refusal}")


__all__ = ["CrazyflieRatesOutput"]
