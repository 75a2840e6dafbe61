"""The control stack's pose gates that the node's tests cannot reach exactly: the frame check
and the time-base hint of a stamp_offset refusal (quadnn_core.control.loop)."""

from __future__ import annotations

import numpy as np
import pytest

from quadnn_core.control.loop import ControlLoop
from quadnn_core.control.settings import WORLD_FRAME, settings_from_values

P, Q = np.array([0.0, 0.0, -1.0]), np.array([0.0, 0.0, 0.0, 1.0])


def loop(**node: object) -> ControlLoop:
    """The node's stack with its defaults (hover reference) and ``node`` set."""
    return ControlLoop.from_settings(settings_from_values(node))


def test_a_pose_in_another_frame_is_rejected_and_counted() -> None:
    lp = loop()
    assert lp.on_pose(1.0, 1.0, P, Q, WORLD_FRAME).accepted
    out = lp.on_pose(1.01, 1.01, P, Q, "map_ned")
    assert not out.accepted and out.reason == "frame_id" and "'map_ned'" in out.detail
    assert lp.status(1.02).values["rejected.frame_id"] == 1
    # ... '' accepts any frame, and a runner that knows no frame (None) is not checked
    anyf = loop(frame_id="")
    assert anyf.on_pose(1.0, 1.0, P, Q, "map_ned").accepted
    assert lp.on_pose(1.02, 1.02, P, Q, None).accepted


@pytest.mark.parametrize(("stamp", "now", "fix"), [
    (3.0, 1.797e9, "use_sim_time:=true"),  # sim-time poses, a wall-clock node
    (1.797e9, 3.0, "use_sim_time:=false"),  # wall-clock poses, a sim-time node
    (3.0, 10.0, None),  # same base, merely late: no hint
])
def test_a_stamp_on_another_time_base_is_refused_with_the_fix_named(
        stamp: float, now: float, fix: str | None) -> None:
    out = loop().on_pose(now, stamp, P, Q, WORLD_FRAME)
    assert not out.accepted and out.reason == "stamp_offset"
    assert (fix in out.detail) if fix else "use_sim_time" not in out.detail


def test_the_status_counts_command_age_from_the_last_commanded_tick() -> None:
    lp = loop()
    assert np.isnan(lp.status(1.0).values["command_age_s"])  # nothing commanded yet
    lp.on_pose(1.0, 1.0, P, Q, WORLD_FRAME)
    assert lp.tick(1.0) is not None
    assert lp.status(1.25).values["command_age_s"] == pytest.approx(0.25)
    assert lp.params.frame_id == WORLD_FRAME
