"""A commanded flight through the real nodes over DDS (``make run``'s path, a shorter mission).

The controller, sim, recorder and mission runner run as separate processes
(:func:`quadnn_ros.closed_loop.run_closed_loop` with ``mission`` and ``make run``'s overlay,
the Kalman estimator): from rest on the floor the
runner arms, takes off, sends a go-to goal, starts the named Clelia trajectory, lands and the
controller disarms on touchdown; the bag it leaves recomputes exactly (``replay --check``).
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from ros_helpers_controller import random_domain

pytestmark = [pytest.mark.ros, pytest.mark.timeout(400)]

pytest.importorskip("rclpy")

#: A short mission over the clelia_mass vehicle (its start is at x = 1 m, y = 0).
STEPS = [{"do": "wait", "seconds": 0.5}, {"do": "arm"}, {"do": "wait", "seconds": 0.5},
         {"do": "takeoff", "height": 1.0}, {"do": "wait", "seconds": 1.0},
         {"do": "goto", "goal": [1.0, 0.5, -1.0]}, {"do": "wait", "seconds": 0.5},
         {"do": "track", "trajectory": "clelia", "duration": 3.0},
         {"do": "land"}]
FLIGHT = ["armed", "takeoff", "hover", "track", "land"]
#: make run's estimator for a commanded flight
KALMAN = Path(__file__).resolve().parents[1] / "params" / "profiles" / "kalman.yaml"


def _fly(tmp_path: Path, mode: str) -> tuple[dict[str, Any], Path]:
    from quadnn_ros.closed_loop import run_closed_loop

    mission = tmp_path / "mission.yaml"
    mission.write_text(yaml.safe_dump({"steps": STEPS, "phases": {"takeoff_speed": 0.5}}))
    out = tmp_path / mode
    # The steps take about 28 s from the runner's first one; that first step waits for the
    # runner to see the controller's quadnn/tick, a DDS discovery the lockstep sim does not
    # wait for: 0.04 s of sim time alone, 4.2 s in a suite on 3 workers. 36 s leaves room.
    m = run_closed_loop("clelia_mass", out, duration=36.0, mission=mission,
                        domain=random_domain(), mode=mode, overlays=(KALMAN,))
    return m, out


def _check(m: dict[str, Any], out: Path, track_bound: float | None) -> None:
    from quadnn_tools.flight_bag import read_flight
    from quadnn_tools.replay import check_bag

    assert m["mission"]["done"], m["mission"]
    assert m["status"] == "completed"
    assert list(m["phases"]) == FLIGHT
    sent = [step for _t, step, _ok, _msg in m["mission"]["log"] if step != "wait"]
    assert sent == ["arm", "takeoff", "goto", "track", "land"]
    log, _counts = read_flight(out / "flight.mcap")
    # it started at rest on the floor (the contact carries it 0.5 mm deep) and ended there,
    # disarmed (IDLE sends zero thrust)
    assert 0.0 <= log.p[0, 2] < 1e-3 and np.linalg.norm(log.v[0]) < 1e-6
    assert abs(log.p[-1, 2]) < 0.01 and log.phase[-1] == 0 and log.T[-1] == 0.0
    if track_bound is not None:
        assert m["phases"]["track"]["mean_err_m"] < track_bound
    report = check_bag(out / "flight.mcap")
    if not report.ok and report.input_gap is not None:  # a starved node dropped poses from
        # its keep-last queue (or the recorder lost some): the inputs differ from that tick on,
        # and the filter uses every pose; the replay is exact up to there
        assert report.first is not None and report.first.stamp >= report.input_gap, report.text()
        warnings.warn(f"replay --check exact until t = {report.input_gap:.2f} s, where the "
                      f"node's poses and the bag's differ ({report.text().splitlines()[-1]})",
                      stacklevel=2)
        return
    lagged = _clock_lag_rejections(out / "flight.mcap")
    if not report.ok and lagged:  # the node's clock fell > 0.5 s behind the poses (a starved
        # machine): it rejected poses the replay, on the recorder's clock, may have taken; the
        # replay is still exact up to the status before the first such rejection
        clean_until = _last_status_without_lag(out / "flight.mcap")
        assert report.first is not None and report.first.stamp >= clean_until, report.text()
        warnings.warn(f"replay --check exact until t = {clean_until:.2f} s, then {lagged} poses "
                      f"rejected for stamp_offset ({report.text().splitlines()[-1]})",
                      stacklevel=2)
        return
    assert report.ok, report.text()
    assert any("recorded request(s)" in n for n in report.notes)


def _no_command_step_at_a_switch(bag_path: Path) -> None:
    """At every phase switch and the new goal, and between any two consecutive commands from
    the arming to the disarming: no thrust step above 10 % of hover thrust and no torque step
    above 20 % of the torque limit (the filter's flight: on raw differences the law's own
    tick-to-tick noise exceeds 20 %, test_flight_phases.py)."""
    from msg_bridge.bag import open_bag
    from msg_bridge.commands import request_from_msg
    from msg_bridge.interfaces import REQUESTS, resolve
    from quadnn_core.guards import TORQUE_MAX_DEFAULT
    from quadnn_tools.flight_bag import read_flight

    log, _ = read_flight(bag_path)
    bag = open_bag(bag_path)
    goals = [request_from_msg(bag.decode(m)) for m in bag.messages([resolve(REQUESTS.name)])]
    switches = [int(i) + 1 for i in np.flatnonzero(np.diff(log.phase))]
    switches += [int(np.searchsorted(log.t, r.t)) for r in goals if r.action == "goto"]
    assert len(switches) >= 7
    hover_T, limit = 0.247 * 9.81, np.array(TORQUE_MAX_DEFAULT)
    dT = np.abs(np.diff(log.T))
    dtau = (np.abs(np.diff(log.tau, axis=0)) / limit).max(axis=1)
    for i in switches:
        window = slice(max(i - 1, 0), i + 2)
        assert dT[window].max() <= 0.10 * hover_T, (log.t[i], dT[window].max() / hover_T)
        assert dtau[window].max() <= 0.20, (log.t[i], dtau[window].max())
    flown = np.flatnonzero(log.phase > 0)
    steps = slice(flown[0], flown[-1] + 1)  # from the first armed command to the disarming
    assert dT[steps].max() <= 0.10 * hover_T and dtau[steps].max() <= 0.20, (
        dT[steps].max() / hover_T, dtau[steps].max())


def _stamp_offset_counts(bag_path: Path) -> list[tuple[float, int]]:
    """Per recorded status: its node-clock stamp (s) and the poses rejected for
    ``stamp_offset`` so far."""
    from msg_bridge.bag import open_bag
    from msg_bridge.interfaces import STATUS, resolve

    bag = open_bag(bag_path)
    out = []
    for msg in bag.messages([resolve(STATUS.name)]):
        st = bag.decode(msg)
        values = {v.key: v.value for v in st.status[0].values}
        out.append((st.header.stamp.sec + 1e-9 * st.header.stamp.nanosec,
                    int(values["rejected.stamp_offset"])))
    return out


def _last_status_without_lag(bag_path: Path) -> float:
    """Node-clock time (s) of the last status before the first ``stamp_offset`` rejection."""
    clean = 0.0
    for t, n in _stamp_offset_counts(bag_path):
        if n > 0:
            break
        clean = t
    return clean


def _clock_lag_rejections(bag_path: Path) -> int:
    counts = _stamp_offset_counts(bag_path)
    assert counts
    return counts[-1][1]


def test_the_mission_flies_from_the_floor_through_the_services_and_replays_exactly(
        tmp_path: Path) -> None:
    m, out = _fly(tmp_path, "lockstep")
    _check(m, out, 0.05)
    _no_command_step_at_a_switch(out / "flight.mcap")
    assert _clock_lag_rejections(out / "flight.mcap") == 0  # lockstep: the clock waits
    assert (out / "flight.png").stat().st_size > 10_000


def test_the_mission_flies_in_real_time_and_replays_exactly(tmp_path: Path) -> None:
    # how well it tracks in real time depends on the machine's load (bench/, the README's
    # realtime table); that it flies every step and replays exactly does not
    m, out = _fly(tmp_path, "realtime")
    _check(m, out, None)
