"""The controller node over real DDS: rates, thrust, status, start-up validation, live changes.

Each test runs ``.venv/bin/controller`` as a subprocess on its own random domain (see
:mod:`ros_helpers_controller`) and talks to it from an rclpy peer in the test process.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.parameter import Parameter, parameter_value_to_python  # noqa: E402
from ros_helpers_controller import (  # noqa: E402
    CONTROLLER_EXE,
    controller_process,
    parse_list,
    random_domain,
    rig,
    run_controller_to_exit,
    status_values,
    status_where,
    wait_until,
    write_params,
)

from msg_bridge import interfaces as ifc  # noqa: E402

pytestmark = [
    pytest.mark.ros,
    pytest.mark.skipif(not CONTROLLER_EXE.exists(), reason="controller script not installed"),
]

MASS, G = 0.247, 9.81  # params/controller.yaml: model.mass, model.gravity
RATE = 45.0
START = 15.0  # s, generous bound on process start + discovery


@pytest.fixture
def flying(tmp_path: Path, request: pytest.FixtureRequest) -> Any:
    """The node on the example params file (plus the test's overrides) and the rig, with
    poses of a vehicle hovering at ``pose_enu`` (default: exactly at the reference)."""
    overrides = getattr(request, "param", None) or {}
    domain = random_domain()
    params = write_params(tmp_path / "controller.yaml", overrides)
    with rig(domain) as r, controller_process(params, domain) as proc:
        r.proc = proc
        yield r


def start_poses(r: Any, pose_enu: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> None:
    r.pose_enu = pose_enu
    r.publish_poses = True
    n = r.wrench.count()
    wait_until(lambda: r.wrench.count() > n + 2, START, "wrench commands", r.proc)


def next_status(r: Any, timeout: float = 3.0, **want: str) -> dict[str, str]:
    """The first status published from now on whose values match ``want``."""
    return status_where(r, timeout, **want)


def set_param(r: Any, name: str, value: Any) -> Any:
    wait_until(r.params.services_are_ready, START, "parameter services", r.proc)
    res = r.call(r.params.set_parameters([Parameter(name, value=value)]), 5.0,
                 f"set_parameters {name}")
    return res.results[0]


def get_param(r: Any, name: str) -> Any:
    res = r.call(r.params.get_parameters([name]), 5.0, f"get_parameters {name}")
    return parameter_value_to_python(res.values[0])


def call_srv(r: Any, client: Any, request: Any) -> Any:
    wait_until(client.service_is_ready, START, f"service {client.srv_name}", r.proc)
    return r.call(client.call_async(request), 5.0, client.srv_name)


@pytest.mark.parametrize("flying", [{"trigger": "pose"}], indirect=True)
def test_pose_trigger_computes_each_command_on_a_fresh_pose_at_45_hz(flying: Any) -> None:
    import numpy as np

    r = flying
    start_poses(r)
    n0 = r.wrench.count()
    wait_until(lambda: r.wrench.count() >= n0 + 135, 10.0, "3 s of commands", r.proc)
    got = r.wrench.since(n0)
    stamps = np.array([m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
                       for _, m in got])
    rate = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) * 1e-9)
    poses = np.array(r.stream_stamps_ns)
    newest = poses[np.searchsorted(poses, stamps, side="right") - 1]
    age_ms = (stamps - newest) * 1e-6
    print(f"\ntrigger pose: {rate:.2f} Hz; command - newest pose: median "
          f"{np.median(age_ms):.2f} ms, {np.mean(age_ms < 3.0):.0%} within 3 ms")
    assert abs(rate - RATE) <= 1.0
    # a timer-driven command waits 0-10 ms for its tick (about 30 % within 3 ms); these
    # follow their pose by the transport and compute time
    assert np.mean(age_ms < 3.0) >= 0.7
    v = next_status(r, publishing="true")
    assert v["trigger"] == "pose"
    # the node's own part of it: from taking the pose to the return of the wrench publish
    assert 0.0 < float(v["pose_to_command_median_s"]) <= float(v["pose_to_command_p99_s"])
    assert float(v["pose_to_command_median_s"]) < 0.005


def test_hover_commands_at_45_hz_with_hover_thrust_and_full_status(flying: Any) -> None:
    r = flying
    # given the node is up but no pose has arrived: it says so and commands nothing
    v = next_status(r, timeout=START, publishing="false")
    assert v["estimate"] == "none yet"
    assert r.wrench.count() == 0
    # when poses of a vehicle hovering at the reference arrive at 100 Hz
    start_poses(r)
    n0 = r.wrench.count()
    wait_until(lambda: r.wrench.count() >= n0 + 90, 5.0, "2 s of commands", r.proc)
    got = r.wrench.since(n0)
    # then commands arrive at 45 +- 2 Hz with T = m g within 5 %
    rate = (len(got) - 1) / (got[-1][0] - got[0][0])
    stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for _, m in got]
    stamp_rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])
    print(f"command rate: {rate:.2f} Hz (arrivals), {stamp_rate:.2f} Hz (stamps)")
    assert abs(rate - RATE) <= 2.0 and abs(stamp_rate - RATE) <= 2.0
    thrust = [m.wrench.force.z for _, m in got]
    assert all(abs(T - MASS * G) <= 0.05 * MASS * G for T in thrust)
    assert all(m.header.frame_id == "base_link" for _, m in got)
    # the reference and the disturbance estimate go out with the same stamps
    ref = r.reference.last()
    assert ref.pose.position.z == pytest.approx(1.0) and ref.header.frame_id == "world"
    assert r.disturbance.count() > 0
    # and the status reports everything over the last second
    v = next_status(r, publishing="true", estimate="valid")
    assert abs(float(v["mocap_rate_hz"]) - 100.0) <= 10.0
    assert v["stale"] == "false" and v["controller"] == "nn" and v["law"] == "nn"
    assert float(v["loop_period_mean_s"]) == pytest.approx(1.0 / RATE, rel=0.1)
    assert float(v["loop_period_max_s"]) < 0.1
    assert 0.0 < float(v["compute_time_mean_s"]) <= float(v["compute_time_max_s"]) < 1.0 / RATE
    for key in ("rejected.nonfinite", "rejected.quat_norm", "rejected.out_of_order",
                "rejected.duplicate", "rejected.outlier_position", "rejected.outlier_attitude",
                "resets.gap", "resets.time_jump_back"):
        assert v[key] == "0"
    assert parse_list(v["theta_bounds"]) == [0.25, 0.25, 0.25]
    assert len(parse_list(v["theta_norms"])) == 3 and float(v["psi_bound"]) == 2.0
    assert v["adaptation_frozen"] == "false" and v["projection_active"] == "false"
    assert v["failsafe.mode"] == "nominal" and v["failsafe.transitions"] == "0"
    assert v["rejected.stamp_offset"] == "0" and v["resets.clock_jump_back"] == "0"
    assert v["saturation.ticks"] == "0" and v["guard.substituted_commands"] == "0"
    # when the mocap stops: stale, then the failsafe holds with a descent command (which keeps
    # going out at the command rate)
    r.publish_poses = False
    v = next_status(r, **{"stale": "true", "failsafe.mode": "hold"})
    assert "HOLD" in r.status.last().status[0].message or v["failsafe.mode"] == "hold"
    n1 = r.wrench.count()
    wait_until(lambda: r.wrench.count() > n1 + 5, 2.0, "commands while stale", r.proc)
    hold = [m for _, m in r.wrench.since(n1)]
    assert all(0.9 * MASS * G < m.wrench.force.z < MASS * G for m in hold)


def test_rejected_poses_are_counted_per_reason(flying: Any) -> None:
    r = flying
    start_poses(r)
    r.pose_enu = (float("nan"), 0.0, 1.0)
    v = wait_until(lambda: (s := r.status.last()) is not None
                   and int(status_values(s)["rejected.nonfinite"]) >= 20
                   and status_values(s), 3.0, "nonfinite rejections", r.proc)
    assert v["rejected.duplicate"] == "0"


BAD_FILES = [
    pytest.param({"gains": {"beta": 1}}, "gains.beta", "expected a double", id="wrong_type"),
    pytest.param({"control_rate": 45}, "control_rate", "expected a double", id="node_type"),
    pytest.param({"model": {"mass": -0.2}}, "model.mass", "outside (0, inf)", id="out_of_range"),
    pytest.param({"estimator": {"max_speed": 0.0}}, "estimator.max_speed", "outside",
                 id="estimator_range"),
    pytest.param({"gains": {"K_q": [1.0, 1.0, 1.0]}}, "gains.K_q", "unknown parameter",
                 id="unknown_key"),
    pytest.param({"reference": {"radius": 1.0}}, "reference.radius", "unknown parameter",
                 id="unknown_reference_key"),
    pytest.param({"gains": {"beta": 2.0}}, "gains.beta", "beta^2 < lambda_min(K_p)",
                 id="unstable_beta"),
    pytest.param({"gnn": {"gains": {"c1": 5.0}}}, "gnn.gains.c1", "Lee 2010",
                 id="unstable_gnn"),
    pytest.param({"reference": {"type": "spiral"}}, "reference.type", "not one of",
                 id="bad_reference_type"),
    pytest.param({"reference": {"position": [0.0, 1.0]}}, "reference.position",
                 "3 doubles", id="bad_vector_length"),
    pytest.param({"gains": {"K_p": [3.8, 3, 3.8]}}, "gains.K_p", "mixes types",
                 id="mixed_list"),
    pytest.param({"failsafe": {"disarm_timeout": 0.05}}, "failsafe.disarm_timeout",
                 "must exceed failsafe.stale_timeout", id="failsafe_order"),
    pytest.param({"failsafe": {"recover_frames": 0}}, "failsafe.recover_frames", "outside",
                 id="failsafe_range"),
    pytest.param({"limits": {"torque_max": [0.1, 0.1]}}, "limits.torque_max", "3 doubles",
                 id="limits_length"),
    pytest.param({"limits": {"thrust_max": 0.0}}, "limits.thrust_max", "outside",
                 id="limits_range"),
    pytest.param({"max_stamp_offset": 1}, "max_stamp_offset", "expected a double",
                 id="stamp_offset_type"),
    pytest.param({"stale_timeout": 0.2, "failsafe": {"stale_timeout": 0.3}}, "stale_timeout",
                 "deprecated alias", id="stale_alias_conflict"),
]


@pytest.mark.parametrize(("overrides", "name", "fragment"), BAD_FILES)
def test_bad_params_file_exits_2_with_one_line_naming_the_parameter(
        tmp_path: Path, overrides: dict[str, Any], name: str, fragment: str) -> None:
    params = write_params(tmp_path / "bad.yaml", overrides)
    res = run_controller_to_exit(params)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 2, res.stderr
    assert len(lines) == 1, res.stderr
    assert f"'{name}'" in lines[0] and fragment in lines[0]
    assert "Traceback" not in res.stderr + res.stdout


def test_shipped_params_file_alone_starts_with_node_defaults(tmp_path: Path) -> None:
    domain = random_domain()
    params = write_params(tmp_path / "shipped.yaml", node_params=False)
    with rig(domain) as r, controller_process(params, domain) as proc:
        r.proc = proc
        start_poses(r)
        v = next_status(r, publishing="true")
        assert v["reference"] == "hover" and v["controller"] == "nn"


def test_live_unstable_beta_is_refused_and_valid_changes_apply(flying: Any) -> None:
    r = flying
    start_poses(r)
    # when an unstable beta is set live: refused with a reason naming it, still flying
    res = set_param(r, "gains.beta", 2.0)
    assert not res.successful
    assert "gains.beta" in res.reason and "beta^2 < lambda_min(K_p)" in res.reason
    n = r.wrench.count()
    wait_until(lambda: r.wrench.count() > n + 10, 3.0, "commands after the refusal", r.proc)
    assert get_param(r, "gains.beta") == 0.5
    # an int for a double is refused by the descriptor
    assert not set_param(r, "gains.beta", 1).successful
    # failsafe timeouts in the wrong order are refused, valid limits and timeouts apply
    res = set_param(r, "failsafe.disarm_timeout", 0.05)
    assert not res.successful and "must exceed failsafe.stale_timeout" in res.reason
    assert set_param(r, "failsafe.stale_timeout", 0.2).successful
    assert set_param(r, "limits.torque_max", [0.1, 0.1, 0.02]).successful
    assert not set_param(r, "limits.thrust_max", -1.0).successful
    # the topic names are read-only interface parameters: declared, not changeable live
    assert get_param(r, "topics.pose") == ifc.POSE.name
    assert not set_param(r, "topics.pose", "/elsewhere").successful
    # a valid gain change is accepted and keeps the adaptive state
    res = set_param(r, "gains.K_p", [4.0, 4.0, 4.0])
    assert res.successful, res.reason
    assert list(get_param(r, "gains.K_p")) == [4.0, 4.0, 4.0]
    v = next_status(r, publishing="true")
    assert v["adaptive_resets"] == "0"
    # a structural change is accepted and resets it
    assert set_param(r, "network.n", 512).successful
    v = next_status(r, adaptive_resets="1")
    # a reference change rebuilds the trajectory (ENU z = 2 m up)
    assert set_param(r, "reference.position", [0.0, 0.0, -2.0]).successful
    wait_until(lambda: r.reference.last().pose.position.z == pytest.approx(2.0), 2.0,
               "the new reference", r.proc)
    # the law can be switched live (a structural change), and the command rate
    assert set_param(r, "controller", "gnn").successful
    next_status(r, law="gnn", adaptive_resets="2")
    assert not set_param(r, "controller", "pid").successful
    assert set_param(r, "control_rate", 90.0).successful
    wait_until(lambda: (s := r.status.last()) is not None and abs(
        float(status_values(s)["loop_period_mean_s"]) - 1.0 / 90.0) < 1e-3, 4.0,
        "the 90 Hz loop period", r.proc)
    n = r.wrench.count()
    wait_until(lambda: r.wrench.count() > n + 10, 3.0, "commands after the changes", r.proc)


def test_set_adaptation_false_freezes_weights_and_reset_zeroes_them(flying: Any) -> None:
    from std_srvs.srv import SetBool, Trigger

    r = flying
    # given a vehicle held 0.3 m off the reference, so the weights adapt
    start_poses(r, (0.3, 0.0, 1.0))

    def norms_above(x: float) -> bool:
        s = r.status.last()
        return s is not None and max(parse_list(status_values(s)["theta_norms"])) > x

    wait_until(lambda: norms_above(1e-4), 5.0, "adapting weights", r.proc)
    # when adaptation is frozen: the norms stop changing over a second of status
    res = call_srv(r, r.adapt_client, SetBool.Request(data=False))
    assert res.success and "frozen" in res.message
    first = next_status(r, adaptation_frozen="true")
    later = [next_status(r) for _ in range(3)]
    assert all(v["theta_norms"] == first["theta_norms"] for v in later)
    assert all(v["psi_norm"] == first["psi_norm"] for v in later)
    # when reset while frozen: the weights are zero and stay zero, commands continue
    res = call_srv(r, r.reset_client, Trigger.Request())
    assert res.success
    v = next_status(r, theta_norms="[0, 0, 0]", publishing="true")
    assert v["psi_norm"] == "0"
    n = r.wrench.count()
    wait_until(lambda: r.wrench.count() > n + 5, 2.0, "commands after the reset", r.proc)
    # when unfrozen: the weights move again
    assert call_srv(r, r.adapt_client, SetBool.Request(data=True)).success
    wait_until(lambda: norms_above(1e-4), 3.0, "adaptation running again", r.proc)


@pytest.mark.parametrize("flying", [{"controller": "gnn"}, {"controller": "ia"}],
                         indirect=True, ids=["gnn", "ia"])
def test_other_laws_hover_at_hover_thrust(flying: Any) -> None:
    r = flying
    start_poses(r)
    n = r.wrench.count()
    wait_until(lambda: r.wrench.count() >= n + 20, 3.0, "commands", r.proc)
    assert all(abs(m.wrench.force.z - MASS * G) <= 0.05 * MASS * G
               for _, m in r.wrench.since(n))


def test_sim_time_drives_the_timer_and_the_command_stamps(tmp_path: Path) -> None:
    domain = random_domain()
    params = write_params(tmp_path / "sim.yaml")
    with rig(domain, sim_clock=True) as r, controller_process(
            params, domain, ("-p", "use_sim_time:=true")) as proc:
        r.proc = proc
        start_poses(r)
        n = r.wrench.count()
        wait_until(lambda: r.wrench.count() >= n + 30, 5.0, "commands on sim time", proc)
        got = [m for _, m in r.wrench.since(n)]
        stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in got]
        # stamps are the sim clock (started at 1 s), spaced by the 45 Hz period of sim time
        assert all(0.5 < t < r.sim_time_ns * 1e-9 + 1e-6 for t in stamps)
        mean_step = (stamps[-1] - stamps[0]) / (len(stamps) - 1)
        assert mean_step == pytest.approx(1.0 / RATE, abs=0.003)
        assert not any(math.isnan(m.wrench.force.z) for m in got)
