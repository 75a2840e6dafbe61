"""mavlink_rates and crazyflie_rates in the ROS closed loop: the controller node's output over
pymavlink / cflib on UDP loopback to the sim node's test double of the stack (``input:
mavlink`` / ``crazyflie``), against the same profile on the wrench path (slow: four process
flights; its own file so that pytest-xdist's loadfile spreads it)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

VEHICLES = Path(__file__).resolve().parents[1] / "params" / "vehicles"
X500, CF21 = VEHICLES / "x500.yaml", VEHICLES / "crazyflie21.yaml"


@pytest.mark.slow
@pytest.mark.ros
@pytest.mark.parametrize(("profile", "output"), [(X500, "mavlink_rates"),
                                                 (CF21, "crazyflie_rates")])
def test_a_udp_output_flies_its_profile_in_the_ros_loop_within_10_percent_of_the_wrench_path(
        tmp_path: Path, profile: Path, output: str,
        wrench_reference: Callable[..., dict[str, Any]]) -> None:
    # controller node -> pymavlink / cflib over UDP -> the sim node's test double (input
    # mavlink / crazyflie), against the same profile on the wrench path
    from ros_helpers_controller import random_domain

    from quadnn_ros.closed_loop import run_closed_loop

    kw: dict[str, Any] = {"duration": 20.0, "ss_start": 10.0, "seed": 0}
    ref = wrench_reference(profile, **kw)  # flown once for both files
    got = run_closed_loop("", tmp_path / output, profile=profile, output=output,
                          domain=random_domain(), **kw)
    sim = got["closed_loop"]["sim"]
    assert sim["udp_double"]["setpoints"] >= sim["commands_used"] >= 0.95 * 20.0 * 45.0
    assert not sim["udp_double"]["failsafe"] and sim["udp_double"]["stops"] == 0
    a, b = got["ss_mean_err_m"], ref["ss_mean_err_m"]
    print(f"\n{profile.name} {output}: {100 * a:.3f} cm, wrench {100 * b:.3f} cm "
          f"({100 * (a - b) / b:+.2f} %)")
    assert got["status"] == ref["status"] == "completed"
    assert abs(a - b) <= 0.10 * b
