"""Thrust calibration (quadnn calibrate): closed forms, the hover windows, a simulated flight
whose rotors give 15 % less thrust than the profile says, the corrected profile."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from msg_bridge.interfaces import CONTROLLER_NODE, VEHICLE_BLOCK
from quadnn_core.airframe import Airframe
from quadnn_core.config import ConfigError
from quadnn_core.faults import FaultSchedule
from quadnn_core.sim.log import ExitStatus
from quadnn_core.sim.session import VehicleSession
from quadnn_core.vehicles.calibration import HoverCriteria, calibrate_thrust, hover_windows
from quadnn_ros.outputs.crazyflie_link import CrazyflieRatesLink
from quadnn_ros.stack_doubles.loop import DoubleLoop, crazyflie_double, fly_profile
from quadnn_tools import vehicle_cli
from quadnn_tools.calibrate_cli import corrected_profile
from quadnn_tools.cli import main
from quadnn_tools.flight_bag import write_sim_bag
from quadnn_tools.params_files import load_params_file, load_vehicle, read_yaml

ROOT = Path(__file__).resolve().parents[1]
X500 = ROOT / "params" / "vehicles" / "x500.yaml"
CF21 = ROOT / "params" / "vehicles" / "crazyflie21.yaml"
MISSION = ROOT / "params" / "missions" / "clelia.yaml"
G = 9.81


def test_a_constant_acceleration_hover_gives_the_closed_form_scale() -> None:
    # 3 s at 100 Hz, speed under 0.1 m/s, a = (0.01, 0, -0.02) m/s^2 (NED); the command is
    # 10 % above what m ||g e3 - a|| needs, so the scale is 1 / 1.1 exactly
    m = 1.5
    t = np.arange(0.0, 3.0, 0.01)
    a = np.array([0.01, 0.0, -0.02])
    v = np.outer(t - 1.5, a)
    T_true = m * np.linalg.norm(np.array([0.0, 0.0, G]) - a)
    T = np.full(t.size, 1.1 * T_true)
    cal = calibrate_thrust(t, v, T, mass=m, gravity=G)
    assert len(cal.windows) == 1
    assert cal.scale == pytest.approx(1.0 / 1.1, rel=1e-12)
    assert np.allclose(cal.windows[0].accel, a, atol=1e-12)
    assert cal.mass_equivalent == pytest.approx(1.1 * m, rel=1e-12)


def test_windows_need_low_speed_enough_thrust_and_duration() -> None:
    t = np.arange(0.0, 10.0, 0.01)
    v = np.zeros((t.size, 3))
    v[(t > 3.0) & (t < 4.0), 0] = 0.5  # moving: splits the hover
    T = np.full(t.size, 14.7)
    T[t < 1.0] = 1.0  # on the floor, spooling
    T[t > 9.5] = 0.0
    crit = HoverCriteria(max_speed=0.1, min_duration=1.0, trim=0.25)
    spans = hover_windows(t, v, T, 14.7, crit)
    got = [(t[lo], t[hi - 1]) for lo, hi in spans]
    assert np.allclose(got, [(1.25, 2.75), (4.25, 9.25)], atol=0.011)  # one row of 10 ms
    low = np.where(t < 6.0, 1.0, 0.3)  # m: the last part in ground effect
    spans = hover_windows(t, v, T, 14.7, crit, height=low)
    got = [(t[lo], t[hi - 1]) for lo, hi in spans]
    assert np.allclose(got, [(1.25, 2.75), (4.25, 5.74)], atol=0.011)


def test_a_flight_without_a_hover_is_refused_naming_the_criteria() -> None:
    t = np.arange(0.0, 5.0, 0.01)
    v = np.tile([1.0, 0.0, 0.0], (t.size, 1))
    with pytest.raises(ConfigError, match=r"no hover window.*speed <= 0.1 m/s.*height >= 0.5"):
        calibrate_thrust(t, v, np.full(t.size, 14.7), mass=1.5, gravity=G, source="f.mcap")


def test_a_rotor_fault_from_time_zero_is_in_force_from_the_first_step() -> None:
    from quadnn_tools.params_files import profile_scenario, resolve_run

    run = resolve_run(profile_scenario(X500))
    af = Airframe(run.airframe)
    s = VehicleSession(af, af.initial_state(np.array([0.0, 0.0, -1.0])),
                       np.random.default_rng(0), None,
                       FaultSchedule.parse(["motor:0:10:2:0.85", "mass:0:1.2"]))
    s.advance_to(s.t)  # the events due now: the faults starting at t = 0
    assert s.airframe.params.rotors.efficiency == (1.0, 1.0, 0.85, 1.0)
    assert s.airframe.params.mass == pytest.approx(1.2 * run.airframe.mass)


def test_thrust_15_percent_below_the_profile_is_recovered_within_3_percent(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag, out = tmp_path / "flight.mcap", tmp_path / "x500_calibrated.yaml"
    faults = [a for i in range(4) for a in ("--fault", f"motor:0:1000:{i}:0.85")]
    assert main(["sim", "--profile", str(X500), "--mission", str(MISSION), "--duration", "12",
                 "--mcap", str(bag), "--quiet", *faults]) == 0
    assert main(["calibrate", str(bag), "--profile", str(X500), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    scale = float(text.split("thrust per commanded newton: ")[1].split()[0])
    assert scale == pytest.approx(0.85, rel=0.03)
    old = read_yaml(X500)[VEHICLE_BLOCK]["ros__parameters"]["px4"]["ct"]
    new = read_yaml(out)[VEHICLE_BLOCK]["ros__parameters"]["px4"]["ct"]
    assert np.allclose(np.array(new) / np.array(old), scale, rtol=1e-3)  # scale printed to 4 d.p.
    # the corrected file is still a complete profile the controller accepts
    assert load_params_file(out, CONTROLLER_NODE)["limits"]["thrust_max"] == pytest.approx(
        scale * load_params_file(X500, CONTROLLER_NODE)["limits"]["thrust_max"], rel=1e-3)


def test_the_corrected_profile_scales_the_thrust_constants_and_nothing_else() -> None:
    doc = read_yaml(X500)
    new, changed = corrected_profile(doc, 0.9)
    assert len(changed) == 6 and "quadnn_vehicle: px4.ct" in changed
    flat_old = yaml.safe_dump(doc, sort_keys=True).splitlines()
    flat_new = yaml.safe_dump(new, sort_keys=True).splitlines()
    assert len(flat_old) == len(flat_new)
    differing = sum(a != b for a, b in zip(flat_old, flat_new, strict=True))
    # thrust_max x3, torque_max x 2 x 3 rows, ct x 4 rows
    assert differing == 3 + 6 + 4
    sim = new["/**/quadnn_sim"]["ros__parameters"]
    assert sim["airframe"]["rotors"]["thrust_max"] == pytest.approx(0.9 * 8.54858)


def test_a_crazyflie_whose_motors_give_85_percent_is_recovered_within_3_percent(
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
    assert cal["hover_s"] > 2.0
    # the network absorbed the missing 15 %: m (1/0.85 - 1) of extra weight
    assert cal["mass_absorbed_kg"] == pytest.approx(0.027 * (1 / 0.85 - 1), rel=0.15)
    # and the rest of the profile is what it was
    assert fixed.crazyflie.thrust_cap == v.crazyflie.thrust_cap
    assert fixed.crazyflie.arm_length == v.crazyflie.arm_length
