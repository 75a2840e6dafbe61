"""Commanded flight in the core: planned segments, the phase machine, a whole mission.

The mission flies the experimental setting (``clelia_mass``: 100 Hz mocap, 45 Hz commands, a
20 % mass error) from the floor: arm, take off to 1 m, Clelia for 20 s, land.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from quadnn_core.airframe import Airframe
from quadnn_core.control.mission import Step, parse_mission
from quadnn_core.control.phases import Commander, Phase, PhaseParams
from quadnn_core.controllers.registry import make_controller
from quadnn_core.guards import TORQUE_MAX_DEFAULT
from quadnn_core.sim import simulate
from quadnn_core.sim.log import SimLog
from quadnn_core.trajectories import Figure8, make_trajectory
from quadnn_core.trajectories.segments import SampledPath, Segment, State, plan
from quadnn_core.types import VehicleState
from quadnn_tools.cli import mission_airframe
from quadnn_tools.params_files import deep_merge, load_scenario, resolve_run

HOVER_T = 0.247 * 9.81  # N, the true vehicle's weight
MISSION = Path(__file__).resolve().parent.parent / "params/missions/clelia.yaml"
PHASES = list(Phase)


def _state(rng: np.random.Generator) -> State:
    return State(rng.normal(size=3), rng.normal(size=3), rng.normal(size=3), rng.normal(size=3),
                 float(rng.normal()), float(rng.normal()))


@pytest.mark.parametrize("seed", range(3))
def test_a_segment_meets_both_states_in_p_v_a_j(seed: int) -> None:
    rng = np.random.default_rng(seed)
    a, b = _state(rng), _state(rng)
    seg = Segment(a, b, 1.7)
    for tau, s in ((0.0, a), (1.7 - 1e-12, b)):
        r = seg.sample(tau)
        for got, want in ((r.p, s.p), (r.v, s.v), (r.a, s.a), (r.j, s.j)):
            np.testing.assert_allclose(got, want, atol=1e-9)
        assert r.yaw == pytest.approx(s.yaw, abs=1e-9)
        assert r.yaw_rate == pytest.approx(s.yaw_rate, abs=1e-9)
    # each derivative is the time derivative of the one before (central differences)
    h, tau = 1e-5, 0.6
    lo, mid, hi = seg.sample(tau - h), seg.sample(tau), seg.sample(tau + h)
    for low, high, d in ((lo.p, hi.p, mid.v), (lo.v, hi.v, mid.a), (lo.a, hi.a, mid.j),
                         (lo.j, hi.j, mid.s)):
        np.testing.assert_allclose((high - low) / (2 * h), d, rtol=1e-6, atol=1e-6)


def test_a_new_plan_mid_segment_is_continuous_in_p_v_a_j() -> None:
    first = plan(State.rest([0.0, 0.0, -1.0]), State.rest([1.0, 0.0, -1.0]), 1.5, 2.0)
    at = 0.4 * first.T
    here = State.of(first.sample(at))
    second = plan(here, State.rest([0.0, 1.0, -1.2]), 1.5, 2.0)
    r0, r1 = first.sample(at), second.sample(0.0)
    for x, y in ((r0.p, r1.p), (r0.v, r1.v), (r0.a, r1.a), (r0.j, r1.j)):
        np.testing.assert_allclose(x, y, atol=1e-12)


@pytest.mark.parametrize("distance", [0.1, 1.0, 5.0])
def test_a_planned_segment_keeps_the_speed_and_acceleration_limits(distance: float) -> None:
    seg = plan(State.rest([0.0, 0.0, 0.0]), State.rest([distance, 0.0, 0.0]), 1.0, 2.0)
    v, a = seg.peaks(512)
    assert v <= 1.0 + 1e-6 and a <= 2.0 + 1e-6
    assert max(v / 1.0, a / 2.0) > 0.85 or seg.T == pytest.approx(0.2)  # not needlessly slow


def _vehicle(p: list[float], v: list[float] | None = None) -> VehicleState:
    return VehicleState(np.array(p), np.array(v or [0.0, 0.0, 0.0]), np.eye(3), np.zeros(3))


def test_arming_needs_a_fresh_estimate_and_a_vehicle_at_rest() -> None:
    cm = Commander(PhaseParams(), HOVER_T)
    assert not cm.arm(0.0, None, False).ok
    reply = cm.arm(0.0, _vehicle([0.0, 0.0, 0.0], [0.3, 0.0, 0.0]), True)
    assert not reply.ok and "0.300 m/s" in reply.message
    assert not cm.arm(0.0, _vehicle([0.0, 0.0, 0.0]), False).ok
    assert cm.phase is Phase.IDLE
    assert cm.arm(0.0, _vehicle([0.0, 0.0, 0.0]), True).ok and cm.phase is Phase.ARMED


def test_the_at_rest_test_sees_through_the_noise_of_a_single_difference() -> None:
    # a vehicle at rest whose finite-difference velocity is mocap noise (0.05 m/s rms, with a
    # 0.12 m/s sample at the arming tick) arms; one moving at 0.3 m/s does not
    rng = np.random.default_rng(3)
    cm = Commander(PhaseParams(), HOVER_T)
    for k in range(100):
        cm.update(k / 45, _vehicle([0.0, 0.0, 0.0], rng.normal(0.0, 0.028, 3).tolist()))
    cm.update(100 / 45, _vehicle([0.0, 0.0, 0.0], [0.12, 0.0, 0.0]))
    assert cm.arm(100 / 45, _vehicle([0.0, 0.0, 0.0], [0.12, 0.0, 0.0]), True).ok
    moving = Commander(PhaseParams(), HOVER_T)
    for k in range(100):
        moving.update(k / 45, _vehicle([0.3 * k / 45, 0.0, 0.0], [0.3, 0.0, 0.0]))
    reply = moving.arm(100 / 45, _vehicle([0.3, 0.0, 0.0], [0.3, 0.0, 0.0]), True)
    assert not reply.ok and "0.300 m/s" in reply.message


def test_a_goal_outside_the_fence_is_refused_with_the_reason_and_the_vehicle_holds() -> None:
    cm = Commander(PhaseParams(fence_max=(2.0, 2.0, 0.5)), HOVER_T)
    cm.arm(0.0, _vehicle([0.0, 0.0, 0.0]), True)
    cm.takeoff(0.0, 1.0)
    cm.update(10.0, _vehicle([0.0, 0.0, -1.0]))
    assert cm.phase is Phase.HOVER
    before = cm.reference(10.0)
    reply = cm.goto(10.0, np.array([3.0, 0.0, -1.0]))
    assert not reply.ok and "outside the fence" in reply.message and "3.0" in reply.message
    assert cm.phase is Phase.HOVER
    after = cm.reference(11.0)
    assert before is not None and after is not None
    np.testing.assert_array_equal(before.p, after.p)


def test_requests_out_of_order_are_refused_naming_the_phase() -> None:
    cm = Commander(PhaseParams(), HOVER_T)
    for reply in (cm.takeoff(0.0), cm.land(0.0), cm.goto(0.0, np.zeros(3)),
                  cm.track(0.0, "clelia")):
        assert not reply.ok and "idle" in reply.message


def _fly(steps: list[dict[str, Any]], *, scenario: str = "clelia_mass", duration: float = 80.0,
         start_height: float = 0.0, extra: list[Any] | None = None,
         estimator: str = "differences", mocap_noise: bool = True) -> SimLog:
    """Fly ``steps`` over the shipped mission's floor (its ``airframe`` block: the
    thrust-scaled ground effect) with the scenario's sensing and ``estimator`` (without
    ``mocap_noise``: the poses exact)."""
    sc = load_scenario(scenario)
    sc = replace(sc, airframe=deep_merge(sc.airframe, mission_airframe(MISSION)))
    spec = dict(sc.trajectory)
    traj = make_trajectory(str(spec.pop("type")), spec)
    p0 = traj.sample(0.0).p
    run = resolve_run(sc, sim_overrides={
        "duration": duration, "initial_position": [float(p0[0]), float(p0[1]), -start_height],
        "estimator": {"kind": estimator},
        **({} if mocap_noise else {"mocap": {"position_noise": 0.0, "attitude_noise": 0.0}})})
    ctrl = make_controller("nn", run.controller_params, source=run.controller_source)
    mission = parse_mission(steps) + (extra or [])
    return simulate(Airframe(run.airframe), ctrl, traj, run.sim, np.random.default_rng(0),
                    mission=mission)


def _transitions(log: SimLog) -> dict[tuple[str, str], float]:
    out: dict[tuple[str, str], float] = {}
    for t, old, new, _ in log.meta["phase_transitions"]:  # type: ignore[attr-defined]
        out.setdefault((old, new), t)
    return out


MISSION_STEPS: list[dict[str, Any]] = [
    {"do": "wait", "seconds": 0.5}, {"do": "arm"}, {"do": "wait", "seconds": 0.5},
    {"do": "takeoff", "height": 1.0}, {"do": "wait", "seconds": 2.0},
    {"do": "goto", "goal": [1.0, 0.5, -1.0]}, {"do": "wait", "seconds": 0.5},
    {"do": "track", "trajectory": "clelia", "duration": 20.0},
    {"do": "wait", "seconds": 1.0}, {"do": "land"}]


@pytest.fixture(scope="module")
def mission() -> SimLog:
    return _fly(MISSION_STEPS)


@pytest.fixture(scope="module")
def mission_kalman() -> SimLog:
    """The same mission with the stack's Kalman estimator instead of raw differences."""
    return _fly(MISSION_STEPS, estimator="kalman")


@pytest.fixture(scope="module")
def mission_exact() -> SimLog:
    """The same mission on exact poses: the commands' steps are the switches' own."""
    return _fly(MISSION_STEPS, mocap_noise=False)


def test_the_mission_flies_every_phase_in_order(mission: SimLog) -> None:
    assert mission.meta["mission"]["done"], mission.meta["mission"]  # type: ignore[index]
    seq = [(old, new) for _, old, new, _ in mission.meta["phase_transitions"]  # type: ignore[attr-defined]
           if old != new]
    assert seq == [("idle", "armed"), ("armed", "takeoff"), ("takeoff", "hover"),
                   ("hover", "track"), ("track", "hover"), ("hover", "track"),
                   ("track", "hover"), ("hover", "land"), ("land", "idle")]


@pytest.mark.parametrize("which", ["mission", "mission_kalman"])
def test_take_off_reaches_1_m_within_3_cm_and_overshoots_at_most_3_cm(
        which: str, request: pytest.FixtureRequest) -> None:
    mission: SimLog = request.getfixturevalue(which)
    tr = _transitions(mission)
    t, h, h_d = mission.t, -mission.p[:, 2], -mission.p_d[:, 2]
    end = tr[("takeoff", "hover")]
    after = (t >= end + 1.0) & (t < tr[("hover", "track")])
    assert np.abs(h - h_d)[after].max() < 0.03
    assert h[(t >= tr[("armed", "takeoff")]) & (t < tr[("hover", "track")])].max() <= 1.03
    spooled = (t >= tr[("armed", "takeoff")] + 0.1) & (t < tr[("hover", "track")])
    assert not mission.saturated[spooled].any()


@pytest.mark.parametrize("which", ["mission", "mission_kalman"])
def test_landing_touches_down_slowly_without_a_bounce_and_disarms(
        which: str, request: pytest.FixtureRequest) -> None:
    log: SimLog = request.getfixturevalue(which)
    tr = _transitions(log)
    # the simulator's touchdown: the one floor contact after the take-off, in the landing
    contacts = log.meta["floor_contacts"]
    assert len(contacts) == 1, contacts  # type: ignore[arg-type]
    t_c, vz_c = contacts[0]  # type: ignore[index]
    assert tr[("hover", "land")] < t_c < tr[("land", "idle")]
    assert 0.0 < vz_c <= 0.25  # NED: down is positive
    t, h = log.t, -log.p[:, 2]
    after = t >= t_c
    assert h[after].max() <= 0.02  # no bounce
    assert tr[("land", "idle")] - t_c <= 0.5
    # and the floor held it within the contact's stated depth (1 cm backstop, ~0.5 mm at rest)
    assert -h.min() < 2e-3


@pytest.mark.parametrize("which", ["mission", "mission_kalman"])
def test_the_weights_do_not_change_on_the_floor(which: str,
                                               request: pytest.FixtureRequest) -> None:
    mission: SimLog = request.getfixturevalue(which)
    tr = _transitions(mission)
    t, norms = mission.t, mission.theta_norms
    floor = (t > tr[("idle", "armed")]) & (t < tr[("armed", "takeoff")] + 0.3)
    assert np.ptp(norms[floor], axis=0).max() == 0.0
    after = t > tr[("land", "idle")]
    assert after.sum() > 5 and np.ptp(norms[after], axis=0).max() == 0.0


def test_no_thrust_or_torque_step_over_the_whole_mission_with_the_kalman_estimator(
        mission_kalman: SimLog) -> None:
    # raw differences of the 0.2 mm mocap noise move the torque by up to a third of its limit
    # from one 45 Hz tick to the next in every airborne phase (docs/design.md 10); filtered,
    # every consecutive pair of commands from arm to disarm stays within the limits
    log = mission_kalman
    tr = _transitions(log)
    flown = (log.t >= tr[("idle", "armed")]) & (log.t <= tr[("land", "idle")] + 0.5)
    T, tau = log.T[flown], log.tau[flown]
    assert flown.sum() > 45 * 40
    assert np.abs(np.diff(T)).max() <= 0.10 * HOVER_T
    assert (np.abs(np.diff(tau, axis=0)) / np.array(TORQUE_MAX_DEFAULT)).max() <= 0.20


def _switch_steps(log: SimLog) -> list[tuple[float, float, float]]:
    """At each phase switch, go-to and trajectory start and the touchdown (a LAND -> LAND
    transition): the largest thrust step (fraction of hover thrust) and torque step (fraction
    of the torque limit) between consecutive commands from the one before it to the second
    after it."""
    limit = np.array(TORQUE_MAX_DEFAULT)
    out = []
    for t_switch, *_ in log.meta["phase_transitions"]:  # type: ignore[attr-defined]
        i = int(np.searchsorted(log.t, t_switch - 1e-9))
        window = slice(max(i - 1, 0), i + 3)
        dT = float(np.abs(np.diff(log.T[window])).max()) / HOVER_T
        dtau = float((np.abs(np.diff(log.tau[window], axis=0)) / limit).max())
        out.append((t_switch, dT, dtau))
    return out


def test_no_thrust_step_at_a_phase_switch_or_a_new_goal(mission: SimLog) -> None:
    steps = _switch_steps(mission)
    assert len(steps) == 10  # 9 phase switches (the go-to and the trajectory start), touchdown
    for t_switch, dT, _dtau in steps:
        assert dT <= 0.10, (t_switch, dT)


@pytest.mark.xfail(strict=True, reason=(
    "not met on the scenario's raw differences: the law's own tick-to-tick torque on the "
    "0.2 mm mocap noise differenced at 100 Hz (median 9 %, 99th percentile 25 % of the limit "
    "in every airborne phase, docs/design.md 10) puts 22.6 % at the go-to's end, a switch "
    "whose window holds 3.4 % on exact poses"))
def test_no_torque_step_at_a_phase_switch_or_a_new_goal_on_raw_differences(
        mission: SimLog) -> None:
    for t_switch, _dT, dtau in _switch_steps(mission):
        assert dtau <= 0.20, (t_switch, dtau)


def test_the_switches_themselves_move_the_command_by_a_few_percent(
        mission_exact: SimLog) -> None:
    # on exact poses what a switch adds is its own step: ramps (spool-up, the spool-down
    # from the last command sent) and plans continuous in p, v, a, j; at most a quarter of
    # the torque bound and half the thrust bound (the arming's idle thrust: 4 % of hover)
    steps = _switch_steps(mission_exact)
    assert len(steps) == 10
    for t_switch, dT, dtau in steps:
        assert dT <= 0.05 and dtau <= 0.05, (t_switch, dT, dtau)


def test_the_spool_down_ramps_the_last_command_sent_to_zero(mission: SimLog) -> None:
    (t_td,) = [t for t, old, new, _ in mission.meta["phase_transitions"]  # type: ignore[attr-defined]
               if old == new == "land"]
    t_idle = _transitions(mission)[("land", "idle")]
    i = int(np.searchsorted(mission.t, t_td - 1e-9))
    ramp = (mission.t >= t_td) & (mission.t < t_idle)
    # given the command sent before the touchdown, the spool-down's commands are it scaled
    # by 1 - (t - t_td) / spooldown_time: the law's noisy command on the floor is not followed
    k = 1.0 - (mission.t[ramp] - t_td) / PhaseParams().spooldown_time
    np.testing.assert_allclose(mission.T[ramp], k * mission.T[i - 1], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(mission.tau[ramp], k[:, None] * mission.tau[i - 1],
                               rtol=1e-9, atol=1e-12)


def test_go_to_1_m_sideways_takes_under_2_s_and_arrives_within_3_cm() -> None:
    goal = [1.0, 0.0, -1.0]
    log = _fly([{"do": "wait", "seconds": 0.5}, {"do": "arm"}, {"do": "takeoff", "height": 1.0},
                {"do": "wait", "seconds": 3.0},
                {"do": "goto", "goal": goal}, {"do": "wait", "seconds": 1.0}],
               scenario="hover", duration=25.0, start_height=0.0)
    assert log.meta["mission"]["done"], log.meta["mission"]  # type: ignore[index]
    (t_goto, reason), = [(t, r) for t, old, new, r in log.meta["phase_transitions"]  # type: ignore[attr-defined]
                         if new == "track"]
    t_end = _transitions(log)[("track", "hover")]
    assert t_end - t_goto <= 2.0, reason
    i = int(np.searchsorted(log.t, t_end))
    assert np.linalg.norm(log.p[i] - np.array(goal)) < 0.03


def test_a_new_goal_mid_segment_is_followed_continuously() -> None:
    cm = Commander(PhaseParams(), HOVER_T)
    cm.arm(0.0, _vehicle([0.0, 0.0, 0.0]), True)
    cm.takeoff(0.0, 1.0)
    cm.update(10.0, _vehicle([0.0, 0.0, -1.0]))
    assert cm.goto(10.0, np.array([1.0, 0.0, -1.0])).ok
    before = cm.reference(10.7)
    assert cm.goto(10.7, np.array([0.0, 1.0, -1.5])).ok
    after = cm.reference(10.7)
    assert before is not None and after is not None
    for x, y in ((before.p, after.p), (before.v, after.v), (before.a, after.a),
                 (before.j, after.j)):
        np.testing.assert_allclose(x, y, atol=1e-12)
    assert np.linalg.norm(before.v) > 0.3  # it was moving: a real mid-segment switch


def test_a_sampled_figure_8_trajectory_is_tracked_within_5_cm() -> None:
    """As a trajectory generator would publish it: knots every 0.1 s with p, v, a."""
    f8 = Figure8()
    knots = np.arange(0.0, 20.0 + 1e-9, 0.1)
    samples = [f8.sample(float(k)) for k in knots]
    path = SampledPath.from_points(knots, [r.p for r in samples], [r.v for r in samples],
                                   [r.a for r in samples])
    log = _fly([{"do": "wait", "seconds": 0.5}, {"do": "arm"}, {"do": "takeoff", "height": 1.0},
                {"do": "wait", "seconds": 1.0}],
               scenario="clelia_mass", duration=45.0,
               extra=[Step("track", {"trajectory": path}), Step("wait", {"seconds": 0.5})])
    assert log.meta["mission"]["done"], log.meta["mission"]  # type: ignore[index]
    started = next(t for t, _, new, _ in log.meta["phase_transitions"]  # type: ignore[attr-defined]
                   if new == "track")
    seg_T = float(next(r for _, _, new, r in log.meta["phase_transitions"]  # type: ignore[attr-defined]
                       if new == "track").split("after a ")[1].split(" s")[0])
    t = log.t
    on_path = (t >= started + seg_T + 1.0) & (t < started + seg_T + path.duration)
    assert on_path.sum() > 500
    assert float(log.error_norm[on_path].mean()) < 0.05


def test_quadnn_sim_flies_the_shipped_mission_file_and_reports_each_phase(
        tmp_path: Any, capsys: Any) -> None:
    from quadnn_tools.cli import main

    out = tmp_path / "m.json"
    rc = main(["sim", "--scenario", "clelia_mass", "--mission", "params/missions/clelia.yaml",
               "--duration", "70", "--json", str(out)])
    assert rc == 0
    import json

    m = json.loads(out.read_text())
    assert m["mission"]["done"] and m["mission"]["failed"] is None
    assert set(m["phases"]) == {"armed", "takeoff", "hover", "track", "land"}
    assert m["phases"]["track"]["mean_err_m"] < 0.03
    assert "track phase" in capsys.readouterr().out


def test_a_mission_file_with_an_unknown_action_is_refused_naming_the_step(tmp_path: Any) -> None:
    from quadnn_core.config import ConfigError
    from quadnn_tools.cli import load_mission

    bad = tmp_path / "bad.yaml"
    bad.write_text("steps:\n  - {do: arm}\n  - {do: fly, height: 2}\n")
    with pytest.raises(ConfigError, match=r"steps\[1\]\.do.*unknown action 'fly'"):
        load_mission(bad)


def test_a_vehicle_that_lifts_off_only_after_the_take_off_segment_still_adapts() -> None:
    cm = Commander(PhaseParams(), HOVER_T)
    cm.arm(0.0, _vehicle([0.0, 0.0, 0.0]), True)
    cm.takeoff(0.0, 1.0)
    cm.update(10.0, _vehicle([0.0, 0.0, 0.0]))  # segment over, still on the floor
    assert cm.phase is Phase.HOVER and not cm.airborne
    cm.update(10.1, _vehicle([0.0, 0.0, -0.2]))
    assert cm.airborne
