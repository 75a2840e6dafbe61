"""The controller node's outputs: ``output`` parameter value -> factory (docs/flying.md).

Each factory takes an :class:`~quadnn_ros.outputs.base.OutputContext` and returns an
:class:`~quadnn_ros.outputs.base.Output`. A stack's module is imported only when its output is
chosen, so a machine without that stack's client library (px4_msgs, pymavlink, cflib) still
runs the others.
"""

from __future__ import annotations

from msg_bridge.interfaces import OutputParams
from quadnn_ros.outputs.base import (
    ArmReply,
    Output,
    OutputContext,
    OutputFactory,
    StackStatus,
    resolved,
)


def _wrench(ctx: OutputContext) -> Output:
    from quadnn_ros.outputs.wrench import WrenchOutput

    return WrenchOutput(ctx)


def _px4_rates(ctx: OutputContext) -> Output:
    from quadnn_ros.outputs.px4 import Px4RatesOutput

    return Px4RatesOutput(ctx)


def _px4_thrust_torque(ctx: OutputContext) -> Output:
    from quadnn_ros.outputs.px4 import Px4ThrustTorqueOutput

    return Px4ThrustTorqueOutput(ctx)


def _mavlink_rates(ctx: OutputContext) -> Output:
    from quadnn_ros.outputs.mavlink import MavlinkRatesOutput

    return MavlinkRatesOutput(ctx)


def _crazyflie_rates(ctx: OutputContext) -> Output:
    from quadnn_ros.outputs.crazyflie import CrazyflieRatesOutput

    return CrazyflieRatesOutput(ctx)


#: ``output`` parameter value (:data:`msg_bridge.interfaces.OUTPUT_NAMES`) -> factory.
#: ``wrench`` is also the record every run publishes.
OUTPUTS: dict[str, OutputFactory] = {
    "wrench": _wrench,
    "px4_rates": _px4_rates,
    "px4_thrust_torque": _px4_thrust_torque,
    "mavlink_rates": _mavlink_rates,
    "crazyflie_rates": _crazyflie_rates,
}


def make_output(name: str, ctx: OutputContext) -> Output:
    """The output ``name`` (KeyError naming the known ones for another name)."""
    if name not in OUTPUTS:
        raise KeyError(f"output {name!r}: expected one of {sorted(OUTPUTS)}")
    return OUTPUTS[name](ctx)


__all__ = ["OUTPUTS", "ArmReply", "Output", "OutputContext", "OutputFactory", "OutputParams",
           "StackStatus", "make_output", "resolved"]
