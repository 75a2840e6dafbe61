"""Vehicle profiles (params/vehicles/*.yaml): complete, valid, consistent; their flight-stack
parameters against closed forms."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from msg_bridge.interfaces import CONTROLLER_NODE, SIM_NODE
from quadnn_core.airframe import AirframeParams
from quadnn_core.config import ConfigError, flatten, from_mapping
from quadnn_core.control.settings import all_specs, settings_from_values
from quadnn_core.sim import SimConfig
from quadnn_core.vehicles import Px4Allocation
from quadnn_core.vehicles import crazyflie as cf
from quadnn_tools import vehicle_cli
from quadnn_tools.cli import main
from quadnn_tools.params_files import load_params_file, load_vehicle

PROFILES = sorted((Path(__file__).resolve().parents[1] / "params" / "vehicles").glob("*.yaml"))
NAMES = [p.stem for p in PROFILES]


def test_the_three_vehicles_are_there() -> None:
    assert {"blade_200qx", "x500", "crazyflie21"} <= set(NAMES)


@pytest.mark.parametrize("path", PROFILES, ids=NAMES)
def test_profile_is_complete_and_passes_the_nodes_validation(path: Path) -> None:
    ctrl = flatten(load_params_file(path, CONTROLLER_NODE))
    declared = set(all_specs()) | {k for k in ctrl if k.startswith("topics.")}
    # complete: every parameter the controller declares is written in the file
    assert set(all_specs()) - set(ctrl) == {"stale_timeout"}  # a deprecated alias
    assert set(ctrl) <= declared
    s = settings_from_values({k: v for k, v in ctrl.items() if not k.startswith("topics.")},
                             source=str(path))
    assert s.node.controller == "nn" and s.trajectory.name == "clelia"
    sim = load_params_file(path, SIM_NODE)
    air = from_mapping(AirframeParams, sim["airframe"], source=str(path))
    simc = from_mapping(SimConfig, sim["sim"], source=str(path))
    # the sim flies the stack the node runs: same limits and failsafe
    assert simc.limits == s.limits and simc.failsafe == s.failsafe
    # the controller's model is the airframe, and the board damping is the law's split
    assert (ctrl["model.mass"], tuple(ctrl["model.inertia"])) == (air.mass, air.inertia)
    if ctrl["gains.damping"] == "onboard":
        j1, j2, _ = air.inertia
        Kd, d = ctrl["gains.K_d"], abs(ctrl["model.delta"])
        want = (j1 * Kd[1] / d, j2 * Kd[0] / d, 0.0)
        np.testing.assert_allclose(air.board.rate_damping, want, rtol=1e-12)
        np.testing.assert_allclose(ctrl["gnn.gains.board_damping"], want, rtol=1e-12)
        assert air.board.enabled
    else:  # the law damps itself (PX4 thrust_and_torque): no board loop, at >= 100 Hz
        assert ctrl["gains.damping"] == ctrl["gnn.gains.damping"] == "controller"
        assert not air.board.enabled and s.node.control_rate >= 100.0
    # the output box is the X layout's
    a = air.rotors.arm_length / math.sqrt(2.0)
    T = air.rotors.thrust_max
    assert s.limits.thrust_max == pytest.approx(4 * T)
    np.testing.assert_allclose(s.limits.torque_max,
                               [2 * a * T, 2 * a * T, 2 * air.rotors.yaw_moment_coeff * T])
    assert air.hover_thrust < 4 * T
    load_vehicle(path)


def test_px4_profile_allocation_matches_its_airframe() -> None:
    # The CA_* the tool writes make PX4's torque per unit equal to the simulated X layout's.
    path = Path(PROFILES[NAMES.index("x500")])
    v = load_vehicle(path)
    air = from_mapping(AirframeParams, load_params_file(path, SIM_NODE)["airframe"])
    alloc = Px4Allocation.from_params(v.px4)
    a = air.rotors.arm_length / math.sqrt(2.0)
    T = air.rotors.thrust_max
    # all four rotors at full command -> 4 T; a unit roll command -> 2 sqrt2 a CT
    assert alloc.thrust_per_unit == pytest.approx(4 * T)
    assert alloc.torque_per_unit[0] == pytest.approx(2 * math.sqrt(2.0) * a * T)
    assert alloc.torque_per_unit[2] == pytest.approx(4 * air.rotors.yaw_moment_coeff * T)


def test_px4_params_set_k_times_p_to_damping_per_unit_torque() -> None:
    path = Path(PROFILES[NAMES.index("x500")])
    rows = {n: (v, t) for n, v, t in vehicle_cli.px4_params(path)}
    alloc = Px4Allocation.from_params(load_vehicle(path).px4)
    D = vehicle_cli.board_damping(path)
    for i, axis in enumerate(("ROLL", "PITCH", "YAW")):
        k, p = rows[f"MC_{axis}RATE_K"][0], rows[f"MC_{axis}RATE_P"][0]
        # the rate loop outputs K P e normalised units = K P e / scale N m
        assert k * p / alloc.scale[i] == pytest.approx(D[i], rel=1e-12)
        assert all(rows[f"MC_{axis}RATE_{g}"][0] == 0.0 for g in ("I", "D", "FF"))
    assert rows["MC_ROLLRATE_P"][0] <= 0.5 and rows["MC_PITCHRATE_P"][0] <= 0.6
    assert rows["CA_ROTOR_COUNT"] == (4, vehicle_cli.INT32)
    text = vehicle_cli.format_px4(vehicle_cli.px4_params(path), path)
    assert "# Vehicle-Id Component-Id Name Value Type" in text
    assert "1\t1\tMC_ROLLRATE_I\t0.000000000000000000\t9" in text.splitlines()


def test_crazyflie_params_give_the_damping_through_the_firmware_units() -> None:
    path = Path(PROFILES[NAMES.index("crazyflie21")])
    rows = dict(vehicle_cli.crazyflie_params(path))
    p = load_vehicle(path).crazyflie
    kp = np.array([rows[f"pid_rate.{a}_kp"] for a in ("roll", "pitch", "yaw")])
    np.testing.assert_allclose(cf.rate_damping(kp, p), vehicle_cli.board_damping(path),
                               rtol=1e-12)
    # kp [units per deg/s] * (180/pi) * N m per unit = D: roll near the firmware's 250
    assert 200.0 < rows["pid_rate.roll_kp"] < 350.0
    assert rows["flightmode.stabModeRoll"] == rows["flightmode.stabModePitch"] == 0
    assert all(rows[f"pid_rate.{a}_{g}"] == 0.0 for a in ("roll", "pitch", "yaw")
               for g in ("ki", "kd", "kff"))


def test_vehicle_tool_refuses_a_profile_of_another_stack(capsys: pytest.CaptureFixture[str],
                                                         tmp_path: Path) -> None:
    blade = str(PROFILES[NAMES.index("blade_200qx")])
    assert main(["vehicle", "px4-params", blade]) == 2
    assert "parameter 'stack': 'none', expected 'px4'" in capsys.readouterr().err
    out = tmp_path / "x500.params"
    assert main(["vehicle", "px4-params", str(PROFILES[NAMES.index("x500")]),
                 "--out", str(out)]) == 0
    assert "MC_ROLLRATE_K" in out.read_text()


def test_rate_gains_refuse_a_damping_out_of_px4s_range() -> None:
    from quadnn_core.vehicles.px4 import rate_gains

    alloc = Px4Allocation.from_params(load_vehicle(PROFILES[NAMES.index("x500")]).px4)
    with pytest.raises(ValueError, match="MC_ROLLRATE_K \\* MC_ROLLRATE_P"):
        rate_gains(np.array([100.0, 1.0, 0.1]), alloc)


def test_profile_with_a_bad_value_is_refused_naming_it(tmp_path: Path) -> None:
    text = PROFILES[NAMES.index("x500")].read_text().replace("thr_mdl_fac: 1.0",
                                                             "thr_mdl_fac: 2.0")
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    with pytest.raises(ConfigError, match=r"px4\.thr_mdl_fac"):
        load_vehicle(bad)


@pytest.mark.slow
@pytest.mark.parametrize("name, limit_cm", [("blade_200qx", 2.0), ("x500", 2.0),
                                            ("crazyflie21", 2.0),
                                            ("blade_px4_thrust_torque", 2.0)])
def test_each_profile_flies_its_clelia_within_the_readme_bound(
        name: str, limit_cm: float, tmp_path: Path) -> None:
    out = tmp_path / "m.json"
    assert main(["sim", "--profile", str(PROFILES[NAMES.index(name)]), "--duration", "40",
                 "--json", str(out)]) == 0
    import json

    m = json.loads(out.read_text())
    assert not m["diverged"] and 100.0 * m["ss_mean_err_m"] < limit_cm
