"""The controller node when things go wrong: stale mocap, bad poses, clock jumps, saturation,
absurd states and a pose burst.

The node runs in the test process on a sim clock the test steps (:mod:`ros_inprocess`): poses
are published right after each clock message and stamped with sim time, and every time asserted
is the node's own sim-time record (the ``failsafe.*`` status fields, the command stamps), so the
outcome does not depend on the machine's speed or load. A flood over DDS from another process
on the wall clock measures the machine as much as the node: ``bench/bench_controller_load.py``.
"""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

rclpy = pytest.importorskip("rclpy")

from ros_helpers_controller import parse_list, status_values  # noqa: E402
from ros_inprocess import InProcessRig, inprocess_node, stamp_s  # noqa: E402

pytestmark = pytest.mark.ros

MASS, G = 0.247, 9.81
HOVER = MASS * G
TICK = 1.0 / 45.0
CLOCK_STEP = 0.002  # s of sim time per /clock message
STALE, DISARM, RECOVER = 0.1, 2.0, 3  # the failsafe defaults
SLACK = 2 * CLOCK_STEP  # a tick reads the clock of the message that fired it
EPS = 1e-6  # an age equal to the timeout up to rounding (4.6e9 ns * 1e-9 - 4.5 > 0.1) is stale


@pytest.fixture
def sim_node(tmp_path: Path, request: pytest.FixtureRequest,
             capfd: pytest.CaptureFixture[str]) -> Iterator[Any]:
    """The node on sim time, the peer streaming 100 Hz poses once started; ``r.log()`` is
    what the node has logged so far (stderr)."""
    overrides = getattr(request, "param", None) or {}
    with inprocess_node(tmp_path, overrides, clock_step=CLOCK_STEP) as r:
        text: list[str] = []

        def log() -> str:
            text.append(capfd.readouterr().err)
            return "".join(text)

        r.log = log
        yield r


def fly(r: InProcessRig, pose_enu: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> None:
    r.pose_enu = pose_enu
    r.publish_poses = True
    n = r.wrench.count()
    r.until(lambda: r.wrench.count() > n + 5, 1.0, "wrench commands")


def steady(r: InProcessRig, pose_enu: tuple[float, float, float] = (0.0, 0.0, 1.0)
           ) -> dict[str, str]:
    """Fly, let 0.3 s of sim time pass, and return a NOMINAL status as the baseline."""
    fly(r, pose_enu)
    r.advance(0.3)
    return r.status_where(**{"failsafe.mode": "nominal", "estimate": "valid"})


def stop_poses(r: InProcessRig) -> float:
    """Stop the stream; the stamp (s) of the last pose sent."""
    r.publish_poses = False
    assert r.last_pose_stamp_ns is not None
    return r.last_pose_stamp_ns * 1e-9


def wrenches_after(r: InProcessRig, t: float) -> list[Any]:
    return [m for _, m in r.wrench.since(0) if stamp_s(m) >= t - 1e-9]


def call_reset(r: InProcessRig) -> Any:
    from std_srvs.srv import Trigger

    assert r.reset_client.service_is_ready()
    return r.call(r.reset_client.call_async(Trigger.Request()), "~/reset")


def test_stale_mocap_holds_within_a_tick_then_disarms_and_stays_disarmed_until_reset(
        sim_node: Any) -> None:
    r = sim_node
    v = base = steady(r)
    hover = float(v["failsafe.hover_thrust_n"])
    assert hover == pytest.approx(HOVER, rel=0.02)
    # when the poses stop
    t_last = stop_poses(r)
    v = r.status_where(**{"failsafe.mode": "hold"})
    t_hold = float(v["failsafe.last_transition_s"])
    # then HOLD within one tick of the stale timeout, in sim time
    assert STALE - EPS <= t_hold - t_last <= STALE + TICK + SLACK, (t_last, t_hold)
    assert "nominal->hold" in v["failsafe.last_transition"] and v["adaptation_frozen"] == "true"
    assert r.status.last().status[0].level == b"\x01"  # WARN
    # and a gentle descent: below hover thrust, zero torque
    r.advance(0.2)
    hold = wrenches_after(r, t_hold)
    assert len(hold) >= 5
    for m in hold:
        # the level hold dead-reckons from the last estimate: level and still here, so its
        # torque is ~0 and its thrust the descent fraction of hover (no tilt to make up for)
        assert m.wrench.force.z == pytest.approx(0.97 * float(v["failsafe.hover_thrust_n"]),
                                                 rel=1e-5)  # the status prints 6 digits
        assert 0.9 * HOVER < m.wrench.force.z < HOVER
        t = m.wrench.torque
        assert max(abs(t.x), abs(t.y), abs(t.z)) <= 1e-6
    # when the pose age passes disarm_timeout: DISARMED within a tick, zero thrust
    v = r.status_where(3.0, **{"failsafe.mode": "disarmed"})
    t_dis = float(v["failsafe.last_transition_s"])
    assert DISARM - EPS <= t_dis - t_last <= DISARM + TICK + SLACK, (t_last, t_dis)
    assert r.status.last().status[0].level == b"\x02"  # ERROR
    r.advance(0.1)
    assert all(m.wrench.force.z == 0.0 for m in wrenches_after(r, t_dis))
    # when the poses come back: still DISARMED (only ~/reset ends it), still zero thrust
    t_back = r.sim_time_ns * 1e-9
    r.publish_poses = True
    r.advance(0.5)
    v = r.status_where(**{"failsafe.mode": "disarmed", "stale": "false"})
    assert int(v["failsafe.transitions"]) == int(base["failsafe.transitions"]) + 2
    after = wrenches_after(r, t_back)
    assert len(after) >= 10 and all(m.wrench.force.z == 0.0 for m in after)
    # when the operator resets: NOMINAL again, the law flies at hover thrust
    res = call_reset(r)
    assert res.success and "was disarmed" in res.message
    v = r.status_where(**{"failsafe.mode": "nominal", "publishing": "true"})
    assert "disarmed->nominal (reset)" in v["failsafe.recent"]
    t_reset = r.sim_time_ns * 1e-9
    r.advance(0.2)
    flying = wrenches_after(r, t_reset)
    assert flying and all(m.wrench.force.z == pytest.approx(HOVER, rel=0.05) for m in flying)


def test_a_300ms_gap_holds_then_recovers_after_recover_frames(sim_node: Any) -> None:
    r = sim_node
    base = steady(r)
    n_tr = int(base["failsafe.transitions"])
    # when the mocap drops out for 300 ms
    t_last = stop_poses(r)
    r.until(lambda: r.sim_time_ns * 1e-9 >= t_last + 0.3, 1.0, "the 300 ms gap")
    r.publish_poses = True
    v = r.status_where(**{"failsafe.mode": "nominal", "failsafe.transitions": str(n_tr + 2)})
    # then HOLD within a tick of the stale timeout and NOMINAL after 3 fresh poses at 100 Hz
    (t_hold, _), (t_nom, reason) = [
        (float(part.split(" s ")[0]), part) for part in v["failsafe.recent"].split("; ")[-2:]]
    assert STALE - EPS <= t_hold - t_last <= STALE + TICK + SLACK
    t_back = t_last + 0.3  # the first pose after the gap (poses are on the 10 ms grid)
    first = (RECOVER - 1) * 0.01
    assert t_back + first - SLACK <= t_nom <= t_back + first + TICK + SLACK + 0.01, v
    fresh = re.search(r"hold->nominal \((\d+) fresh poses\)", reason)
    # a 45 Hz tick sees 2 or 3 of the 100 Hz poses: it recovers on the tick that reaches 3
    assert fresh is not None and RECOVER <= int(fresh.group(1)) <= RECOVER + 2, reason
    assert int(v["resets.gap"]) == int(base["resets.gap"]) + 1  # differencing restarted
    # and the law flies again (not the descent)
    r.advance(0.1)
    assert all(m.wrench.force.z == pytest.approx(HOVER, rel=0.05)
               for m in wrenches_after(r, t_nom + TICK))


def test_malformed_poses_are_rejected_and_counted_with_their_reason(sim_node: Any) -> None:
    r = sim_node
    base = steady(r)
    n0 = r.wrench.count()
    bad = [
        ("nonfinite", {"pos": (math.nan, 0.0, 1.0)}),
        ("nonfinite", {"q": (0.0, 0.0, math.inf, 1.0)}),
        ("quat_norm", {"q": (0.0, 0.0, 0.0, 1.5)}),
        ("quat_norm", {"q": (0.0, 0.0, 0.0, 0.0)}),
        ("out_of_order", {"offset": -0.05}),
        ("duplicate", {"offset": 0.0}),
        ("stamp_offset", {"offset": 10.0}),  # far future
        ("stamp_offset", {"offset": -3.0}),  # far past
        ("outlier_position", {"pos": (5.0, 0.0, 1.0), "offset": 0.005}),
    ]
    for _, kwargs in bad:  # one per pose instant, after that instant's good pose
        r.inject(**kwargs)
        r.advance(0.03)
    key = {reason: f"rejected.{reason}" for reason, _ in bad}
    want = {key[reason]: str(int(base[key[reason]]) + sum(1 for k, _ in bad if k == reason))
            for reason, _ in bad}
    v = r.status_where(**want, **{"failsafe.mode": "nominal"})
    for unchanged in ("rejected.outlier_attitude", "resets.gap", "resets.time_jump_back",
                      "failsafe.transitions"):
        assert v[unchanged] == base[unchanged]
    # nothing bad left the node: every command finite and at hover thrust
    assert all(m.wrench.force.z == pytest.approx(HOVER, rel=0.05) for _, m in r.wrench.since(n0))
    # and each reason was logged with the offending value
    text = r.log()
    assert all(f"({k})" in text for k, _ in bad) and "from the node clock" in text, text
    assert "q_xyzw norm 1.5" in text and "p[0] = nan" in text


def test_a_backwards_clock_jump_resets_the_estimator_and_the_reference(sim_node: Any) -> None:
    r = sim_node
    base = steady(r)
    t_before, n_jump = r.sim_time_ns * 1e-9, r.wrench.count()
    # when the sim restarts at 0.1 s (a bag loop does the same)
    r.jump_clock(100_000_000)
    v = r.status_where(**{"resets.clock_jump_back": "1", "estimate": "valid",
                           "failsafe.mode": "nominal"})
    # then the node says so and keeps flying on the new time line
    assert "node clock jumped back" in r.log()
    assert v["resets.time_jump_back"] == base["resets.time_jump_back"]
    assert v["failsafe.transitions"] == base["failsafe.transitions"]
    r.advance(0.3)
    later = [m for _, m in r.wrench.since(n_jump) if stamp_s(m) < t_before - 0.5]
    assert len(later) >= 10
    assert all(m.wrench.force.z == pytest.approx(HOVER, rel=0.05) for m in later)
    assert r.reference.last().pose.position.z == pytest.approx(1.0)


@pytest.mark.parametrize("sim_node", [{"limits": {"thrust_max": 2.0}}], indirect=True)
def test_saturated_commands_are_clamped_and_do_not_wind_up_the_weights(sim_node: Any) -> None:
    r = sim_node
    # given a thrust limit below the hover thrust and a vehicle 0.3 m off the reference
    fly(r, (0.3, 0.0, 1.0))
    r.advance(1.0)
    v = r.status_where(**{"estimate": "valid"})
    # then every command is clamped, counted, and the adaptive laws do not move
    assert all(m.wrench.force.z == 2.0 for _, m in r.wrench.since(0))
    ticks = int(v["saturation.ticks"])
    assert ticks >= 40 and int(v["saturation.thrust"]) == ticks
    assert int(v["saturation.adaptation_skipped"]) >= ticks - 2
    assert parse_list(v["theta_norms"]) == [0.0, 0.0, 0.0] and v["psi_norm"] == "0"
    # when the limit is raised live: no saturation, the weights adapt again
    from rclpy.parameter import Parameter

    res = r.call(r.params.set_parameters([Parameter("limits.thrust_max", value=5.0)]),
                 "set limits.thrust_max")
    assert res.results[0].successful
    r.until(lambda: max(parse_list(status_values(r.status.last())["theta_norms"])) > 1e-4,
            2.0, "adaptation after the limit was raised")


def test_an_absurd_first_pose_never_lets_a_nonfinite_command_out(sim_node: Any) -> None:
    r = sim_node
    # given a first pose 1e300 m away (the first sample after a reset cannot be gated)
    r.until(lambda: r.status.count() > 0, 1.0, "the node's first status")
    assert r.pose_pub.get_subscription_count() == 1
    r.inject(pos=(1e300, 0.0, 1.0))
    r.status_where(poses_accepted="1")
    fly(r)
    # then the law's answer to it is clamped (or, were it not finite, replaced), reported,
    # and flight resumes on the good poses
    r.until(lambda: (s := r.status.last()) is not None
            and (int(status_values(s)["guard.substituted_commands"])
                 + int(status_values(s)["saturation.ticks"])) >= 1,
            2.0, "a clamped or substituted command")
    r.status_where(3.0, **{"failsafe.mode": "nominal", "estimate": "valid"})
    r.advance(0.3)
    cmds = [m for _, m in r.wrench.since(0)]
    for m in cmds:
        w = m.wrench
        assert all(math.isfinite(x) for x in (w.force.z, w.torque.x, w.torque.y, w.torque.z))
        assert 0.0 <= w.force.z <= 5.452
    assert cmds[-1].wrench.force.z == pytest.approx(HOVER, rel=0.05)
    log = r.log()
    assert "command replaced" in log or "command saturated" in log


@pytest.mark.parametrize("burst_span", [0.25, 0.001], ids=["over_250ms", "within_1ms"])
def test_a_10000_pose_burst_in_a_1khz_stream_keeps_45_hz_commands_on_fresh_poses(
        tmp_path: Path, burst_span: float) -> None:
    """1 kHz of poses on the sim clock (1 ms steps) and, 0.2 s in, 10,000 poses in place of
    the stream, stamped as they are sent (as bench/bench_controller_load.py's flooder stamps
    them: spread over 0.25 s, about how long its burst takes to publish on an idle machine, or
    all within one clock step)."""
    burst, step_ns = 10_000, 1_000_000
    with inprocess_node(tmp_path, clock_step=0.001, pose_rate=1000.0) as r:
        fly(r)
        base = r.status_where(**{"failsafe.mode": "nominal", "estimate": "valid"})
        # (a status goes out before the poses of its own step)
        n0, k0, sent0 = r.wrench.count(), r.tick.count(), r.poses_sent - r.poses_this_step
        taken = 0  # what the node's keep-last-10 subscription holds at each spin
        r.advance(0.2)
        taken += r.poses_sent - sent0
        # the burst: the stream pauses while it is sent (one source), per clock step the
        # poses sent during that millisecond, stamped up to the step's time
        r.publish_poses = False
        steps = max(1, round(burst_span * 1e9 / step_ns))
        per = burst // steps
        for _ in range(steps):
            t_prev = r.sim_time_ns
            for k in range(1, per + 1):
                r.inject(stamp_ns=t_prev + k * step_ns // per)
            r.step()
            taken += min(per, 10)
        r.publish_poses = True
        sent1 = r.poses_sent
        r.advance(0.3)
        v = r.status_where(1.0)  # (published before the poses of its own step)
        taken += r.poses_sent - r.poses_this_step - sent1
        cmds = [m for _, m in r.wrench.since(n0)]
        used = [m for _, m in r.tick.since(k0)]
    stamps = [stamp_s(m) for m in cmds]
    periods = {round(b - a, 6) for a, b in itertools.pairwise(stamps)}
    span = stamps[-1] - stamps[0]
    accepted = int(v["poses_accepted"]) - int(base["poses_accepted"])
    rejected = {k: int(v[k]) - int(base[k]) for k in v if k.startswith(("rejected.", "resets."))}
    print(f"\nburst of {burst} over {burst_span:g} s: {len(cmds)} commands in {span:.3f} s of "
          f"sim time ({(len(cmds) - 1) / span:.2f} Hz), periods {sorted(periods)} s; the node "
          f"took {taken} poses: {accepted} used, {rejected['rejected.duplicate']} duplicates; "
          f"mocap rate {v['mocap_rate_hz']} Hz")
    # then a command at every 45 Hz tick of the node clock (its period rounded up to the 1 ms
    # clock grid), none missed during the burst
    assert periods <= {0.022, 0.023} and abs((len(cmds) - 1) / span - 45.0) <= 0.5
    # each computed on the newest pose, stamped at the tick's own clock time, or on one at
    # most estimator.min_dt (0.1 ms) before it (a pose closer to the last one used is a
    # duplicate): the tick ran before the pose callback (a ready timer first) and took the
    # queue itself, and the queue kept the newest ten of the step's poses. A tick that did not
    # take the queue would be a step (1 ms) behind, a queue that kept the oldest 0.75 ms.
    ages = [c.header.stamp.sec * 1_000_000_000 + c.header.stamp.nanosec
            - (u.time_ref.sec * 1_000_000_000 + u.time_ref.nanosec)
            for c, u in zip(cmds, used, strict=True)]
    assert 0 <= min(ages) and max(ages) <= 100_000, (min(ages), max(ages))
    # and never a HOLD: the failsafe saw fresh poses all along
    assert v["failsafe.mode"] == "nominal" and v["failsafe.transitions"] == "0"
    # every pose the bounded queue let through was taken and counted: used, or a duplicate
    # of one (the burst's stamps are closer than estimator.min_dt), nothing else
    assert accepted + rejected["rejected.duplicate"] == taken
    assert all(n == 0 for k, n in rejected.items() if k != "rejected.duplicate"), rejected
    assert rejected["rejected.duplicate"] > 0
