"""quadnn calibrate: the thrust per command unit from the hovers of a flight whose true thrust
constant is off the profile's (flown through the Crazyflie firmware test double)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from quadnn_core.config import ConfigError
from quadnn_core.sim.log import ExitStatus
from quadnn_ros.outputs.crazyflie_link import CrazyflieRatesLink
from quadnn_ros.stack_doubles.loop import DoubleLoop, crazyflie_double, fly_profile
from quadnn_tools import vehicle_cli
from quadnn_tools.calibrate import thrust_per_unit
from quadnn_tools.cli import main
from quadnn_tools.flight_bag import write_sim_bag
from quadnn_tools.params_files import load_vehicle

VEHICLES = Path(__file__).resolve().parents[1] / "params" / "vehicles"
CF21 = VEHICLES / "crazyflie21.yaml"


def test_a_thrust_constant_15_percent_off_is_recovered_within_3_percent(
        tmp_path: Path) -> None:
    # given: the vehicle's motors give 85 % of what the profile says (thrust and torque per
    # command unit both), and the law flies a hover through crazyflie_rates
    v = load_vehicle(CF21)
    true = dataclasses.replace(v.crazyflie,
                               motor_thrust_max=0.85 * v.crazyflie.motor_thrust_max)
    double = crazyflie_double(CF21, "127.0.0.1", 0, params=true, armed=True)
    host, port = double.address
    link = CrazyflieRatesLink(f"udp://{host}:{port}", vehicle_cli.board_damping(CF21),
                              v.crazyflie)
    try:
        log = fly_profile(CF21, link=DoubleLoop(link.send, double), gain=double.gain,
                          duration=15.0, reference={"type": "hover",
                                                    "position": [0.0, 0.0, -1.0]})
    finally:
        link.close()
        double.close()
    assert log.status is ExitStatus.COMPLETED
    bag = tmp_path / "hover.mcap"
    write_sim_bag(log, bag)
    # when: calibrated from the bag
    out, js = tmp_path / "corrected.yaml", tmp_path / "cal.json"
    assert main(["calibrate", str(bag), "--profile", str(CF21), "--out", str(out),
                 "--json", str(js)]) == 0
    # then: the corrected profile's thrust per unit is the true one, within 3 %
    fixed = load_vehicle(out)
    assert fixed.crazyflie.thrust_per_unit == pytest.approx(true.thrust_per_unit, rel=0.03)
    assert fixed.crazyflie.thrust_per_unit != pytest.approx(v.crazyflie.thrust_per_unit,
                                                            rel=0.1)
    cal = json.loads(js.read_text())
    assert cal["hover_rows"] > 200
    # the network absorbed the missing 15 %: m (1/0.85 - 1) of extra weight
    assert cal["mass_absorbed_kg"] == pytest.approx(0.027 * (1 / 0.85 - 1), rel=0.15)
    # and the rest of the profile is what it was
    assert fixed.crazyflie.thrust_cap == v.crazyflie.thrust_cap
    assert fixed.crazyflie.arm_length == v.crazyflie.arm_length


def test_a_profile_without_a_flight_stack_has_nothing_to_calibrate() -> None:
    with pytest.raises(ConfigError, match="stack"):
        thrust_per_unit(load_vehicle(VEHICLES / "blade_200qx.yaml"), "blade_200qx.yaml")
