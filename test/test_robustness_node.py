"""The controller node when things go wrong: stale mocap, bad poses, clock jumps, saturation,
absurd states and a pose flood, over real DDS.

The node runs as a subprocess (see :mod:`ros_helpers_controller`). The failsafe tests run it on
``use_sim_time`` with the rig as the ``/clock``: poses are published from the clock callback and
stamped with sim time, and every time asserted is the node's own sim-time record (the
``failsafe.*`` status fields, the command stamps), so the outcome does not depend on wall timing.
The flood runs on wall time, where load matters.
"""

from __future__ import annotations

import itertools
import json
import math
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

rclpy = pytest.importorskip("rclpy")

from ros_helpers_controller import (  # noqa: E402
    CONTROLLER_EXE,
    REPO,
    controller_process,
    parse_list,
    random_domain,
    rig,
    ros_env,
    status_values,
    status_where,
    wait_until,
    write_params,
)

pytestmark = [
    pytest.mark.ros,
    pytest.mark.skipif(not CONTROLLER_EXE.exists(), reason="controller script not installed"),
]

MASS, G = 0.247, 9.81
HOVER = MASS * G
TICK = 1.0 / 45.0
CLOCK_STEP = 0.002  # s of sim time per /clock message
START = 15.0  # s wall, process start + discovery
STALE, DISARM, RECOVER = 0.1, 2.0, 3  # the failsafe defaults
FLOODER = REPO / "bench" / "bench_controller_load.py"
SLACK = 2 * CLOCK_STEP  # a tick reads the clock of the message that fired it
EPS = 1e-6  # an age equal to the timeout up to rounding (4.6e9 ns * 1e-9 - 4.5 > 0.1) is stale


def stamp_s(msg: Any) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


@pytest.fixture
def sim_node(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[Any]:
    """The node on sim time driven by the rig's /clock, the rig streaming 100 Hz poses."""
    overrides = getattr(request, "param", None) or {}
    domain = random_domain()
    params = write_params(tmp_path / "controller.yaml", overrides)
    with rig(domain, sim_clock=True, clock_step=CLOCK_STEP) as r, controller_process(
            params, domain, ("-p", "use_sim_time:=true")) as proc:
        r.proc = proc
        r.log_path = params.with_suffix(".log")
        yield r


def fly(r: Any, pose_enu: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> None:
    r.pose_enu = pose_enu
    r.publish_poses = True
    n = r.wrench.count()
    wait_until(lambda: r.wrench.count() > n + 5, START, "wrench commands", r.proc)


def steady(r: Any, pose_enu: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> dict[str, str]:
    """Fly, let 0.3 s of sim time pass, and return a NOMINAL status as the baseline (poses can
    be lost while DDS discovery settles, so the counters need not start at zero)."""
    fly(r, pose_enu)
    wait_sim(r, 0.3)
    return status_where(r, **{"failsafe.mode": "nominal", "estimate": "valid"})


def wait_sim(r: Any, seconds: float) -> None:
    """Let ``seconds`` of sim time pass (wall deadline: 4x plus a margin)."""
    end = r.sim_time_ns + round(seconds * 1e9)
    wait_until(lambda: r.sim_time_ns >= end, 4.0 * seconds + 5.0, f"{seconds} s of sim time")


def stop_poses(r: Any) -> float:
    """Stop the stream; the stamp (s) of the last pose sent."""
    r.publish_poses = False
    wait_sim(r, 0.02)  # a callback in flight has finished
    return r.last_pose_stamp_ns * 1e-9


def wrenches_after(r: Any, t: float) -> list[Any]:
    return [m for _, m in r.wrench.since(0) if stamp_s(m) >= t - 1e-9]


def call_reset(r: Any) -> Any:
    from std_srvs.srv import Trigger

    wait_until(r.reset_client.service_is_ready, START, "~/reset", r.proc)
    return r.call(r.reset_client.call_async(Trigger.Request()), 5.0, "~/reset")


def test_stale_mocap_holds_within_a_tick_then_disarms_and_stays_disarmed_until_reset(
        sim_node: Any) -> None:
    r = sim_node
    v = base = steady(r)
    hover = float(v["failsafe.hover_thrust_n"])
    assert hover == pytest.approx(HOVER, rel=0.02)
    # when the poses stop
    t_last = stop_poses(r)
    v = status_where(r, **{"failsafe.mode": "hold"})
    t_hold = float(v["failsafe.last_transition_s"])
    # then HOLD within one tick of the stale timeout, in sim time
    assert STALE - EPS <= t_hold - t_last <= STALE + TICK + SLACK, (t_last, t_hold)
    assert "nominal->hold" in v["failsafe.last_transition"] and v["adaptation_frozen"] == "true"
    assert r.status.last().status[0].level == b"\x01"  # WARN
    # and a gentle descent: below hover thrust, zero torque
    wait_sim(r, 0.2)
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
    v = status_where(r, timeout=15.0, **{"failsafe.mode": "disarmed"})
    t_dis = float(v["failsafe.last_transition_s"])
    assert DISARM - EPS <= t_dis - t_last <= DISARM + TICK + SLACK, (t_last, t_dis)
    assert r.status.last().status[0].level == b"\x02"  # ERROR
    wait_sim(r, 0.1)
    assert all(m.wrench.force.z == 0.0 for m in wrenches_after(r, t_dis))
    # when the poses come back: still DISARMED (only ~/reset ends it), still zero thrust
    t_back = r.sim_time_ns * 1e-9
    r.publish_poses = True
    wait_sim(r, 0.5)
    v = status_where(r, **{"failsafe.mode": "disarmed", "stale": "false"})
    assert int(v["failsafe.transitions"]) == int(base["failsafe.transitions"]) + 2
    after = wrenches_after(r, t_back)
    assert len(after) >= 10 and all(m.wrench.force.z == 0.0 for m in after)
    # when the operator resets: NOMINAL again, the law flies at hover thrust
    res = call_reset(r)
    assert res.success and "was disarmed" in res.message
    v = status_where(r, **{"failsafe.mode": "nominal", "publishing": "true"})
    assert "disarmed->nominal (reset)" in v["failsafe.recent"]
    t_reset = r.sim_time_ns * 1e-9
    wait_sim(r, 0.2)
    flying = wrenches_after(r, t_reset)
    assert flying and all(m.wrench.force.z == pytest.approx(HOVER, rel=0.05) for m in flying)


def test_a_300ms_gap_holds_then_recovers_after_recover_frames(sim_node: Any) -> None:
    r = sim_node
    base = steady(r)
    n_tr = int(base["failsafe.transitions"])
    # when the mocap drops out for 300 ms
    t_last = stop_poses(r)
    wait_until(lambda: r.sim_time_ns * 1e-9 >= t_last + 0.3, 5.0, "the 300 ms gap")
    r.publish_poses = True
    v = status_where(r, **{"failsafe.mode": "nominal", "failsafe.transitions": str(n_tr + 2)})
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
    wait_sim(r, 0.1)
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
        wait_sim(r, 0.03)
    key = {reason: f"rejected.{reason}" for reason, _ in bad}
    want = {key[reason]: str(int(base[key[reason]]) + sum(1 for k, _ in bad if k == reason))
            for reason, _ in bad}
    v = status_where(r, **want, **{"failsafe.mode": "nominal"})
    for unchanged in ("rejected.outlier_attitude", "resets.gap", "resets.time_jump_back",
                      "failsafe.transitions"):
        assert v[unchanged] == base[unchanged]
    # nothing bad left the node: every command finite and at hover thrust
    assert all(m.wrench.force.z == pytest.approx(HOVER, rel=0.05) for _, m in r.wrench.since(n0))
    # and each reason was logged with the offending value
    def logged() -> bool:
        text = r.log_path.read_text()
        return all(f"({k})" in text for k, _ in bad) and "from the node clock" in text

    wait_until(logged, 5.0, "one log line per reason")
    text = r.log_path.read_text()
    assert "q_xyzw norm 1.5" in text and "p[0] = nan" in text


def test_a_backwards_clock_jump_resets_the_estimator_and_the_reference(sim_node: Any) -> None:
    r = sim_node
    base = steady(r)
    t_before, n_jump = r.sim_time_ns * 1e-9, r.wrench.count()
    # when the sim restarts at 0.1 s (a bag loop does the same)
    r.jump_clock(100_000_000)
    v = status_where(r, **{"resets.clock_jump_back": "1", "estimate": "valid",
                           "failsafe.mode": "nominal"})
    # then the node says so and keeps flying on the new time line
    wait_until(lambda: "node clock jumped back" in r.log_path.read_text(), 5.0, "the log line")
    assert v["resets.time_jump_back"] == base["resets.time_jump_back"]
    assert v["failsafe.transitions"] == base["failsafe.transitions"]
    wait_sim(r, 0.3)
    later = [m for _, m in r.wrench.since(n_jump) if stamp_s(m) < t_before - 0.5]
    assert len(later) >= 10
    assert all(m.wrench.force.z == pytest.approx(HOVER, rel=0.05) for m in later)
    assert r.reference.last().pose.position.z == pytest.approx(1.0)


@pytest.mark.parametrize("sim_node", [{"limits": {"thrust_max": 2.0}}], indirect=True)
def test_saturated_commands_are_clamped_and_do_not_wind_up_the_weights(sim_node: Any) -> None:
    r = sim_node
    # given a thrust limit below the hover thrust and a vehicle 0.3 m off the reference
    fly(r, (0.3, 0.0, 1.0))
    wait_sim(r, 1.0)
    v = status_where(r, **{"estimate": "valid"})
    # then every command is clamped, counted, and the adaptive laws do not move
    assert all(m.wrench.force.z == 2.0 for _, m in r.wrench.since(0))
    ticks = int(v["saturation.ticks"])
    assert ticks >= 40 and int(v["saturation.thrust"]) == ticks
    assert int(v["saturation.adaptation_skipped"]) >= ticks - 2
    assert parse_list(v["theta_norms"]) == [0.0, 0.0, 0.0] and v["psi_norm"] == "0"
    # when the limit is raised live: no saturation, the weights adapt again
    from rclpy.parameter import Parameter

    wait_until(r.params.services_are_ready, START, "parameter services", r.proc)
    res = r.call(r.params.set_parameters([Parameter("limits.thrust_max", value=5.0)]), 5.0,
                 "set limits.thrust_max")
    assert res.results[0].successful
    wait_until(lambda: max(parse_list(status_values(r.status.last())["theta_norms"])) > 1e-4,
               10.0, "adaptation after the limit was raised", r.proc)


def test_an_absurd_first_pose_never_lets_a_nonfinite_command_out(sim_node: Any) -> None:
    r = sim_node
    # given a first pose 1e300 m away (the first sample after a reset cannot be gated)
    wait_until(lambda: r.status.count() > 0 and r.pose_pub.get_subscription_count() > 0,
               START, "the node", r.proc)
    r.inject(pos=(1e300, 0.0, 1.0))
    status_where(r, poses_accepted="1")
    fly(r)
    # then the law's answer to it is clamped (or, were it not finite, replaced), reported,
    # and flight resumes on the good poses
    wait_until(lambda: (s := r.status.last()) is not None
               and (int(status_values(s)["guard.substituted_commands"])
                    + int(status_values(s)["saturation.ticks"])) >= 1,
               10.0, "a clamped or substituted command", r.proc)
    status_where(r, timeout=10.0, **{"failsafe.mode": "nominal", "estimate": "valid"})
    wait_sim(r, 0.3)
    cmds = [m for _, m in r.wrench.since(0)]
    for m in cmds:
        w = m.wrench
        assert all(math.isfinite(x) for x in (w.force.z, w.torque.x, w.torque.y, w.torque.z))
        assert 0.0 <= w.force.z <= 5.452
    assert cmds[-1].wrench.force.z == pytest.approx(HOVER, rel=0.05)
    log = r.log_path.read_text()
    assert "command replaced" in log or "command saturated" in log


def test_a_1khz_pose_flood_with_a_burst_keeps_45_hz_commands(tmp_path: Path) -> None:
    """Wall time: the node's own clock; the flooder of bench/bench_controller_load.py in its
    own process sends 1 kHz for 5 s with one 10,000-pose burst 2 s in."""
    domain = random_domain()
    params = write_params(tmp_path / "flood.yaml")
    flood_cmd = [sys.executable, str(FLOODER), "--flood-child", "--rate", "1000", "--burst",
                 "10000", "--burst-first", "2", "--duration", "5"]
    with rig(domain) as r, controller_process(params, domain) as proc:
        r.proc = proc
        fly(r)  # the rig's 100 Hz stream until the node commands
        flooder = subprocess.Popen(flood_cmd, env=ros_env(domain), stdout=subprocess.PIPE,
                                   text=True)
        try:
            assert flooder.stdout is not None
            assert flooder.stdout.readline().strip() == "flooding"
            r.publish_poses = False
            n0, s0, w0 = r.wrench.count(), r.status.count(), time.monotonic()
            out, _ = flooder.communicate(timeout=20.0)
            got = r.wrench.since(n0)
            during = [status_values(m) for t, m in r.status.since(s0) if t < w0 + 4.8]
        finally:
            if flooder.poll() is None:
                flooder.kill()
                flooder.wait()
    flood = json.loads(out.splitlines()[-1])
    arrivals = [t for t, _ in got]
    stamps = [stamp_s(m) for _, m in got]
    rate = (len(got) - 1) / (arrivals[-1] - arrivals[0])
    stamp_rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])
    gaps = [b - a for a, b in itertools.pairwise(stamps)]
    print(f"flood {flood['stream_rate_hz']:.0f} Hz + {flood['bursts']} burst: commands "
          f"{rate:.2f} Hz (arrivals), {stamp_rate:.2f} Hz (stamps), largest stamp gap "
          f"{max(gaps) * 1e3:.1f} ms, node mocap rate "
          f"{', '.join(v['mocap_rate_hz'] for v in during)} Hz")
    assert flood["stream_rate_hz"] > 900.0 and flood["bursts"] == 1
    assert abs(rate - 45.0) <= 1.0 and abs(stamp_rate - 45.0) <= 1.0
    assert max(gaps) < 4 * TICK  # no stall (an unbounded event queue stalls ~0.4 s here)
    assert len(during) >= 8
    assert all(v["failsafe.mode"] == "nominal" for v in during)
    assert all(float(v["mocap_rate_hz"]) > 500.0 for v in during[2:])  # it took the poses
