"""Commanded-flight messages <-> core: goals, trajectories, request records, tick sources."""

from __future__ import annotations

import math

import numpy as np
import pytest

from msg_bridge import interfaces as ifc
from msg_bridge.commands import (
    RequestRecord,
    goal_from_msg,
    goal_to_msg,
    request_from_msg,
    request_to_msg,
    trajectory_from_msg,
    trajectory_to_msg,
)
from quadnn_core.trajectories.segments import SampledPath


def _path() -> SampledPath:
    t = np.linspace(0.0, 3.0, 31)
    p = np.c_[np.sin(t), np.cos(t) - 1.0, -1.0 - 0.1 * t]
    return SampledPath.from_points(t, p, yaw=0.3 * t)


def test_a_goal_round_trips_through_enu_with_its_yaw() -> None:
    goal = np.array([1.0, -2.0, -1.5])
    p, yaw = goal_from_msg(goal_to_msg(goal, 0.7))
    np.testing.assert_allclose(p, goal, atol=1e-12)
    assert yaw == pytest.approx(0.7, abs=1e-12)
    msg = goal_to_msg(goal)
    assert msg.pose.position.y == 2.0 and msg.pose.position.z == 1.5  # ENU: y, z flip
    assert goal_from_msg(msg)[1] is None  # a zero quaternion keeps the yaw


def test_a_non_finite_goal_is_refused_naming_the_values() -> None:
    msg = goal_to_msg(np.array([1.0, 0.0, -1.0]))
    msg.pose.position.x = math.nan
    with pytest.raises(ValueError, match="expected finite"):
        goal_from_msg(msg)


def test_a_sampled_path_round_trips_through_a_multidof_trajectory() -> None:
    path = _path()
    back = trajectory_from_msg(trajectory_to_msg(path))
    np.testing.assert_allclose(back.t, path.t, atol=1e-9)
    for key in ("p", "v", "a", "yaw"):
        np.testing.assert_allclose(getattr(back, key), getattr(path, key), atol=1e-12)


@pytest.mark.parametrize(("edit", "fragment"), [
    (lambda m: m.points.__setitem__(slice(1, None), []), "at least 2"),
    (lambda m: setattr(m.points[5].time_from_start, "nanosec", 0), "strictly increasing"),
    (lambda m: setattr(m.points[2].transforms[0].translation, "x", math.inf), "non-finite"),
    (lambda m: setattr(m.points[3], "transforms", []), "point 3: no transform"),
    (lambda m: setattr(m.points[3], "velocities", []), "velocities: given for 30 of 31"),
])
def test_a_malformed_trajectory_is_refused_naming_what_is_wrong(edit, fragment) -> None:  # type: ignore[no-untyped-def]
    msg = trajectory_to_msg(_path())
    edit(msg)
    with pytest.raises(ValueError, match=fragment):
        trajectory_from_msg(msg)


def test_a_request_record_round_trips_exactly() -> None:
    path = _path()
    rec = RequestRecord(4, 12.345678901234567, "track", {"trajectory": path, "duration": None},
                        True, "tracking sampled", 12_340_000_000)
    back = request_from_msg(request_to_msg(rec))
    assert (back.index, back.t, back.action, back.ok, back.message, back.pose_ns) == (
        4, rec.t, "track", True, "tracking sampled", 12_340_000_000)
    assert np.array_equal(back.args["trajectory"].p, path.p) and back.args["duration"] is None
    goto = request_from_msg(request_to_msg(RequestRecord(
        None, 1.0, "goto", {"goal": np.array([0.1, 0.2, -0.3])}, False, "refused")))
    assert goto.index is None and goto.args["goal"] == [0.1, 0.2, -0.3] and not goto.ok


def test_the_tick_source_counts_changes_requests_and_poses_and_names_the_phase() -> None:
    src = ifc.tick_source(ifc.CONTROLLER_NODE, 3, 7, "track")
    assert ifc.parse_tick_source(src) == (3, 7, "track", None)
    assert ifc.parse_tick_source(ifc.tick_source(ifc.CONTROLLER_NODE, 0)) == (0, 0, None, None)
    counted = ifc.parse_tick_source(ifc.tick_source(ifc.CONTROLLER_NODE, 1, 2, "hover", 905))
    assert counted == ifc.TickSource(config=1, requests=2, phase="hover", poses=905)
    # a bag of an older node
    assert ifc.parse_tick_source(f"{ifc.CONTROLLER_NODE} config 2") == (2, None, None, None)
