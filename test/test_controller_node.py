"""The controller node: rates, thrust, status, start-up validation, live changes.

The behaviour tests run the node in the test process on a sim clock the test steps
(:mod:`ros_inprocess`): rates, periods and stamps are the node's sim time, exact whatever the
machine's load. The installed console script is run as a subprocess where only that shows it
(a bad params file refused by the executable ``ros2 run`` would start, its exit code and its one
stderr line).
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.parameter import Parameter, parameter_value_to_python  # noqa: E402
from ros_helpers_controller import (  # noqa: E402
    CONTROLLER_EXE,
    parse_list,
    run_controller_to_exit,
    status_values,
    write_params,
)
from ros_inprocess import InProcessRig, inprocess_node, stamp_s  # noqa: E402

from msg_bridge import interfaces as ifc  # noqa: E402

pytestmark = pytest.mark.ros

MASS, G = 0.247, 9.81  # params/controller.yaml: model.mass, model.gravity
RATE = 45.0
CLOCK_STEP = 0.002  # s of sim time per /clock message (the rig's default)


@pytest.fixture
def flying(tmp_path: Path, request: pytest.FixtureRequest) -> Any:
    """The node on the example params file (plus the test's overrides) and its peer, poses of
    a vehicle hovering at ``pose_enu`` (default: exactly at the reference) once started."""
    with inprocess_node(tmp_path, getattr(request, "param", None) or {}) as r:
        yield r


def start_poses(r: InProcessRig, pose_enu: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> None:
    r.pose_enu = pose_enu
    r.publish_poses = True
    n = r.wrench.count()
    r.until(lambda: r.wrench.count() > n + 2, 1.0, "wrench commands")


def set_param(r: InProcessRig, name: str, value: Any) -> Any:
    res = r.call(r.params.set_parameters([Parameter(name, value=value)]),
                 f"set_parameters {name}")
    return res.results[0]


def get_param(r: InProcessRig, name: str) -> Any:
    res = r.call(r.params.get_parameters([name]), f"get_parameters {name}")
    return parameter_value_to_python(res.values[0])


def call_srv(r: InProcessRig, client: Any, request: Any) -> Any:
    assert client.service_is_ready(), client.srv_name
    return r.call(client.call_async(request), client.srv_name)


def rate_of(stamps: list[float]) -> float:
    return (len(stamps) - 1) / (stamps[-1] - stamps[0])


@pytest.mark.parametrize("flying", [{"trigger": "pose"}], indirect=True)
def test_pose_trigger_computes_each_command_on_a_fresh_pose_at_45_hz(flying: Any) -> None:
    r = flying
    start_poses(r)
    n0, k0 = r.wrench.count(), r.tick.count()
    r.advance(1.5)
    got = [m for _, m in r.wrench.since(n0)]
    stamps = [stamp_s(m) for m in got]
    used = [stamp_s_ref(m) for _, m in r.tick.since(k0)]
    poses = sorted(r.stream_stamps_ns)
    # then 45 Hz of the node clock, each command computed on the pose that had just arrived:
    # its stamp is that pose's (a timer tick waits up to a frame period, 10 ms, for its tick)
    assert abs(rate_of(stamps) - RATE) <= 0.5
    assert used == stamps and all(round(t * 1e9) in poses for t in stamps)
    v = r.status_where(publishing="true")
    assert v["trigger"] == "pose"
    # the node's own part of it (wall time, from taking the pose to the return of the wrench
    # publish; its size is bench/bench_realtime_latency.py's business)
    median, p99 = float(v["pose_to_command_median_s"]), float(v["pose_to_command_p99_s"])
    print(f"\ntrigger pose: {rate_of(stamps):.3f} Hz of sim time; in-node pose to command "
          f"median {1e3 * median:.2f} ms, p99 {1e3 * p99:.2f} ms (wall, this machine)")
    assert 0.0 < median <= p99


def stamp_s_ref(msg: Any) -> float:
    """``/quadnn/tick``'s ``time_ref`` (the newest pose a command used), s."""
    return msg.time_ref.sec + 1e-9 * msg.time_ref.nanosec


def test_hover_commands_at_45_hz_with_hover_thrust_and_full_status(flying: Any) -> None:
    r = flying
    # given the node is up but no pose has arrived: it says so and commands nothing
    v = r.status_where(publishing="false")
    assert v["estimate"] == "none yet"
    assert r.wrench.count() == 0
    # when poses of a vehicle hovering at the reference arrive at 100 Hz
    start_poses(r)
    n0 = r.wrench.count()
    r.advance(2.0)
    got = [m for _, m in r.wrench.since(n0)]
    # then commands come at 45 Hz of the node clock, one per tick, with T = m g within 5 %
    stamps = [stamp_s(m) for m in got]
    steps = {round(b - a, 6) for a, b in itertools.pairwise(stamps)}
    print(f"command rate: {rate_of(stamps):.3f} Hz (sim time), periods {sorted(steps)} s")
    assert len(got) == pytest.approx(2.0 * RATE, abs=1) and abs(rate_of(stamps) - RATE) <= 0.5
    # (each a period rounded up to the 2 ms /clock grid: the timer fires at the first clock
    # message at or after its due time)
    assert steps <= {0.022, 0.024}
    thrust = [m.wrench.force.z for m in got]
    assert all(abs(T - MASS * G) <= 0.05 * MASS * G for T in thrust)
    assert all(m.header.frame_id == "base_link" for m in got)
    # the reference and the disturbance estimate go out with the same stamps
    ref = r.reference.last()
    assert ref.pose.position.z == pytest.approx(1.0) and ref.header.frame_id == "world"
    assert stamp_s(ref) == stamps[-1] and stamp_s(r.disturbance.last()) == stamps[-1]
    # and the status reports everything over the last second
    v = r.status_where(publishing="true", estimate="valid")
    assert abs(float(v["mocap_rate_hz"]) - 100.0) <= 1.0
    assert v["stale"] == "false" and v["controller"] == "nn" and v["law"] == "nn"
    assert float(v["loop_period_mean_s"]) == pytest.approx(1.0 / RATE, abs=CLOCK_STEP / 4)
    assert float(v["loop_period_max_s"]) <= 1.0 / RATE + CLOCK_STEP
    # compute time is wall time (a loaded machine stretches it): measured, not bounded here
    print(f"compute time per tick: mean {1e3 * float(v['compute_time_mean_s']):.3f} ms, max "
          f"{1e3 * float(v['compute_time_max_s']):.3f} ms (wall, this machine)")
    assert 0.0 < float(v["compute_time_mean_s"]) <= float(v["compute_time_max_s"])
    for key in ("rejected.nonfinite", "rejected.quat_norm", "rejected.out_of_order",
                "rejected.duplicate", "rejected.outlier_position", "rejected.outlier_attitude",
                "resets.gap", "resets.time_jump_back"):
        assert v[key] == "0"
    # every pose sent before the status's step was taken and used
    assert int(v["poses_accepted"]) == r.poses_sent - r.poses_this_step
    assert parse_list(v["theta_bounds"]) == [0.25, 0.25, 0.25]
    assert len(parse_list(v["theta_norms"])) == 3 and float(v["psi_bound"]) == 2.0
    assert v["adaptation_frozen"] == "false" and v["projection_active"] == "false"
    assert v["failsafe.mode"] == "nominal" and v["failsafe.transitions"] == "0"
    assert v["rejected.stamp_offset"] == "0" and v["resets.clock_jump_back"] == "0"
    assert v["saturation.ticks"] == "0" and v["guard.substituted_commands"] == "0"
    # when the mocap stops: stale, then the failsafe holds with a descent command (which keeps
    # going out at the command rate)
    r.publish_poses = False
    v = r.status_where(**{"stale": "true", "failsafe.mode": "hold"})
    assert "HOLD" in r.status.last().status[0].message
    n1 = r.wrench.count()
    r.advance(0.5)
    hold = [m for _, m in r.wrench.since(n1)]
    assert len(hold) == pytest.approx(0.5 * RATE, abs=1)
    assert all(0.9 * MASS * G < m.wrench.force.z < MASS * G for m in hold)


def test_rejected_poses_are_counted_per_reason(flying: Any) -> None:
    r = flying
    start_poses(r)
    r.pose_enu = (float("nan"), 0.0, 1.0)
    n = r.poses_sent
    r.advance(0.3)
    v = r.status_where()
    # every one of them (100 Hz for 0.3 s and until the status's step) counted as nonfinite
    assert int(v["rejected.nonfinite"]) == r.poses_sent - r.poses_this_step - n >= 30
    assert v["rejected.duplicate"] == "0"


def test_poses_in_another_frame_are_rejected_and_counted_by_name(flying: Any) -> None:
    # Given a flying node, when the poses come in another frame (a NED mocap's map_ned)
    r = flying
    start_poses(r)
    r.pose_frame = "map_ned"
    n = r.poses_sent
    r.advance(0.3)
    v = r.status_where()
    # then every one of them is refused as frame_id and the failsafe holds
    assert int(v["rejected.frame_id"]) == r.poses_sent - r.poses_this_step - n >= 30
    assert v["failsafe.mode"] == "hold" and v["rejected.stamp_offset"] == "0"


def test_status_reports_the_age_of_the_newest_command_and_pose(flying: Any) -> None:
    # Given commands at 45 Hz on a 100 Hz pose stream, then both ages are within one period
    r = flying
    start_poses(r)
    v = r.status_where(publishing="true")
    assert 0.0 <= float(v["command_age_s"]) < 1.0 / RATE + 1e-9
    assert 0.0 <= float(v["last_pose_age_s"]) <= 0.01 + 1e-9
    # ... and when the poses stop, the pose age grows while HOLD keeps commanding
    r.publish_poses = False
    r.advance(0.5)
    v = r.status_where()
    assert float(v["last_pose_age_s"]) >= 0.5 and float(v["command_age_s"]) < 1.0 / RATE + 1e-9


def test_a_params_file_keyed_for_any_namespace_applies_under_one(tmp_path: Path) -> None:
    # Given the shipped layout (/**/quadnn_controller) and the node under -r __ns:=/uav1
    with inprocess_node(tmp_path, {"network": {"n": 512}},
                        extra_args=("-r", "__ns:=/uav1")) as r:
        node = r.node
        # then the file's values apply and every topic is the vehicle's
        assert node.get_fully_qualified_name() == f"/uav1/{ifc.CONTROLLER_NODE}"
        assert node.get_parameter("network.n").value == 512
        assert node._sub.topic_name == ifc.resolve(ifc.POSE.name, "/uav1")
        assert node._si_record.topic_name == ifc.resolve(ifc.WRENCH.name, "/uav1")
        start_poses(r)  # the rig's peer is under /uav1 too: it hears the vehicle's commands


@pytest.mark.parametrize(("text", "ns"), [
    pytest.param(f"{ifc.CONTROLLER_NODE}:\n  ros__parameters:\n    gains:\n      beta: 2.5\n",
                 "/uav1", id="root_key_under_a_namespace"),
    pytest.param("other_node:\n  ros__parameters:\n    gains:\n      beta: 0.5\n", "/",
                 id="another_node"),
    pytest.param("{}\n", "/", id="empty"),
    pytest.param(f"/**/{ifc.CONTROLLER_NODE}:\n  ros__parameters: {{}}\n", "/",
                 id="nothing_set"),
])
def test_a_params_file_that_sets_nothing_for_the_node_is_refused_naming_it(
        tmp_path: Path, capfd: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
        text: str, ns: str) -> None:
    from quadnn_ros.nodes.controller import main

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")
    params = tmp_path / "p.yaml"
    params.write_text(text)
    capfd.readouterr()
    code = main(["controller", "--ros-args", "-r", f"__ns:={ns}", "--params-file", str(params)])
    _out, err = capfd.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1, err
    fqn = ifc.fully_qualified(ifc.CONTROLLER_NODE, ns)
    assert str(params) in lines[0] and f"sets no parameter of node {fqn}" in lines[0]
    assert ifc.params_key(ifc.CONTROLLER_NODE) in lines[0]


@pytest.mark.parametrize("module", ["controller", "sim"])
def test_help_prints_usage_and_starts_no_node(module: str,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    import importlib

    main = importlib.import_module(f"quadnn_ros.nodes.{module}").main
    assert main([module, "--help"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: {module} ") and "--ros-args" in out and "__ns" in out
    assert not rclpy.ok()  # rclpy was never initialised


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
        tmp_path: Path, capfd: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
        overrides: dict[str, Any], name: str, fragment: str) -> None:
    """The console script's ``main()`` in this process (the installed script: below)."""
    from quadnn_ros.nodes.controller import main

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")
    params = write_params(tmp_path / "bad.yaml", overrides)
    capfd.readouterr()
    code = main(["controller", "--ros-args", "--params-file", str(params)])
    out, err = capfd.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2, err
    assert len(lines) == 1, err
    assert f"'{name}'" in lines[0] and fragment in lines[0]
    assert "Traceback" not in err + out


@pytest.mark.skipif(not CONTROLLER_EXE.exists(), reason="controller script not installed")
@pytest.mark.parametrize("case", ["wrong_type", "mixed_list"])
def test_the_installed_script_refuses_a_bad_params_file_in_one_line(
        tmp_path: Path, case: str) -> None:
    """What ``ros2 run`` starts: rcl's parser (wrong_type) and the pre-check before it
    (mixed_list), exit code 2 and one stderr line."""
    overrides, name, fragment = next(p.values for p in BAD_FILES if p.id == case)
    params = write_params(tmp_path / "bad.yaml", overrides)
    res = run_controller_to_exit(params)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 2, res.stderr
    assert len(lines) == 1, res.stderr
    assert f"'{name}'" in lines[0] and fragment in lines[0]
    assert "Traceback" not in res.stderr + res.stdout


def test_shipped_params_file_alone_starts_with_node_defaults(tmp_path: Path) -> None:
    with inprocess_node(tmp_path, node_params=False) as r:
        start_poses(r)
        v = r.status_where(publishing="true")
        assert v["reference"] == "hover" and v["controller"] == "nn"


def test_live_unstable_beta_is_refused_and_valid_changes_apply(flying: Any) -> None:
    r = flying
    start_poses(r)
    # when an unstable beta is set live: refused with a reason naming it, still flying
    res = set_param(r, "gains.beta", 2.0)
    assert not res.successful
    assert "gains.beta" in res.reason and "beta^2 < lambda_min(K_p)" in res.reason
    n = r.wrench.count()
    r.until(lambda: r.wrench.count() > n + 10, 0.5, "commands after the refusal")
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
    v = r.status_where(publishing="true")
    assert v["adaptive_resets"] == "0"
    # a structural change is accepted and resets it
    assert set_param(r, "network.n", 512).successful
    v = r.status_where(adaptive_resets="1")
    # a reference change rebuilds the trajectory (ENU z = 2 m up)
    assert set_param(r, "reference.position", [0.0, 0.0, -2.0]).successful
    r.until(lambda: r.reference.last().pose.position.z == pytest.approx(2.0), 0.1,
            "the new reference")
    # the law can be switched live (a structural change), and the command rate
    assert set_param(r, "controller", "gnn").successful
    r.status_where(law="gnn", adaptive_resets="2")
    assert not set_param(r, "controller", "pid").successful
    assert set_param(r, "control_rate", 90.0).successful
    r.until(lambda: (s := r.status.last()) is not None and abs(
        float(status_values(s)["loop_period_mean_s"]) - 1.0 / 90.0) < 1e-3, 2.0,
        "the 90 Hz loop period")
    n = r.wrench.count()
    r.advance(1.0)
    assert r.wrench.count() - n == pytest.approx(90, abs=1)  # 90 Hz of the node clock


def test_set_adaptation_false_freezes_weights_and_reset_zeroes_them(flying: Any) -> None:
    from std_srvs.srv import SetBool, Trigger

    r = flying
    # given a vehicle held 0.3 m off the reference, so the weights adapt
    start_poses(r, (0.3, 0.0, 1.0))

    def norms_above(x: float) -> bool:
        s = r.status.last()
        return s is not None and max(parse_list(status_values(s)["theta_norms"])) > x

    r.until(lambda: norms_above(1e-4), 2.0, "adapting weights")
    # when adaptation is frozen: the norms stop changing over a second of status
    res = call_srv(r, r.adapt_client, SetBool.Request(data=False))
    assert res.success and "frozen" in res.message
    first = r.status_where(adaptation_frozen="true")
    later = [r.status_where() for _ in range(3)]
    assert all(v["theta_norms"] == first["theta_norms"] for v in later)
    assert all(v["psi_norm"] == first["psi_norm"] for v in later)
    # when reset while frozen: the weights are zero and stay zero, commands continue
    res = call_srv(r, r.reset_client, Trigger.Request())
    assert res.success
    v = r.status_where(theta_norms="[0, 0, 0]", publishing="true")
    assert v["psi_norm"] == "0"
    n = r.wrench.count()
    r.until(lambda: r.wrench.count() > n + 5, 0.5, "commands after the reset")
    # when unfrozen: the weights move again
    assert call_srv(r, r.adapt_client, SetBool.Request(data=True)).success
    r.until(lambda: norms_above(1e-4), 2.0, "adaptation running again")


@pytest.mark.parametrize("flying", [{"controller": "gnn"}, {"controller": "ia"}],
                         indirect=True, ids=["gnn", "ia"])
def test_other_laws_hover_at_hover_thrust(flying: Any) -> None:
    r = flying
    start_poses(r)
    n = r.wrench.count()
    r.advance(0.5)
    got = r.wrench.since(n)
    assert len(got) >= 20
    assert all(abs(m.wrench.force.z - MASS * G) <= 0.05 * MASS * G for _, m in got)


def test_sim_time_drives_the_timer_and_the_command_stamps(flying: Any) -> None:
    r = flying
    start_poses(r)
    n = r.wrench.count()
    r.advance(1.0)
    got = [(t_ns, m) for t_ns, m in r.wrench.since(n)]
    # each command is stamped with the /clock time the tick ran at (the sim clock, started at
    # 1 s, in 2 ms steps), never a wall time, and the ticks are 45 Hz of sim time
    step_ns = r.clock_step_ns
    stamps_ns = [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for _, m in got]
    assert all(s == t_ns for s, (t_ns, _) in zip(stamps_ns, got, strict=True))
    assert all((s - 1_000_000_000) % step_ns == 0 for s in stamps_ns)
    assert len(got) == pytest.approx(RATE, abs=1)
    mean_step = (stamps_ns[-1] - stamps_ns[0]) * 1e-9 / (len(stamps_ns) - 1)
    assert mean_step == pytest.approx(1.0 / RATE, abs=step_ns * 1e-9 / len(stamps_ns) + 1e-9)
    assert not any(m.wrench.force.z != m.wrench.force.z for _, m in got)  # no NaN


def test_the_controller_process_serves_its_services_and_one_command_per_tick(
        tmp_path: Path) -> None:
    """The node as ``controller`` runs it (``spin_lean``: one wait set of its subscriptions,
    timers and services): parameter and node services answer while it flies, and every
    command has its own, later stamp (no tick runs twice)."""
    from ros_helpers_controller import controller_process, random_domain, rig, wait_until
    from std_srvs.srv import Trigger

    if not CONTROLLER_EXE.exists():
        pytest.skip("controller script not installed")
    params = tmp_path / "controller.yaml"
    params.write_text((Path(__file__).resolve().parent.parent / "params" / "controller.yaml")
                      .read_text())
    domain = random_domain()
    with rig(domain) as r, controller_process(params, domain) as proc:
        r.publish_poses = True
        wait_until(lambda: len(r.wrench.since(0)) >= 20, 60.0, "20 commands", proc)
        wait_until(r.reset_client.service_is_ready, 20.0, "the reset service", proc)
        answer = r.call(r.reset_client.call_async(Trigger.Request()), 20.0, "reset")
        assert answer.success and "reset" in answer.message
        got = r.call(r.params.get_parameters(["control_rate"]), 20.0, "get_parameters")
        assert parameter_value_to_python(got.values[0]) == 45.0
        n = len(r.wrench.since(0))
        wait_until(lambda: len(r.wrench.since(0)) >= n + 20, 60.0, "commands after the reset",
                   proc)
    stamps = [stamp_s(m) for _, m in r.wrench.since(0)]
    assert all(b > a for a, b in itertools.pairwise(stamps))
