"""simulate() and the controller node fly one control stack: the same poses, the same commands.

simulate() is run on the experimental path (clelia_mass: 100 Hz mocap with noise, finite
differences, 45 Hz commands); every pose it hands its ControlLoop and every tick time are
recorded. A second loop, built the way the node builds its own (the params file the closed-loop
runner writes for the controller, through the node's settings builder), is fed the same stream:
its commands equal the simulation's bit for bit. Through the message bridge (ENU PoseStamped with
nanosecond stamps, as the sim node publishes them) they agree to the replay check's tolerance.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from msg_bridge.interfaces import CONTROLLER_NODE, TOPICS_PREFIX, params_key
from msg_bridge.messages import pose_from_msg, pose_to_msg
from quadnn_core.config import flatten
from quadnn_core.control.loop import ControlLoop
from quadnn_core.control.settings import settings_from_values
from quadnn_core.so3 import quat_to_rot
from quadnn_core.types import Command
from quadnn_ros.closed_loop import LoopFiles, write_params_files
from quadnn_tools.cli import run_scenario
from quadnn_tools.params_files import load_scenario, resolve_run

DURATION = 6.0

Event = tuple[str, float, Any]


@pytest.fixture(scope="module", params=["nn", "gnn"])
def flown(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
          ) -> tuple[str, list[Event], list[Command], Path]:
    """(controller, the stream simulate() fed its loop, its commands, the node's params file)."""
    controller = str(request.param)
    events: list[Event] = []
    on_pose, tick = ControlLoop.on_pose, ControlLoop.tick
    commands: list[Command] = []

    def rec_pose(self: ControlLoop, now: float, stamp: float, p: Any, q: Any) -> Any:
        events.append(("pose", now, (stamp, p.copy(), q.copy())))
        return on_pose(self, now, stamp, p, q)

    def rec_tick(self: ControlLoop, now: float) -> Any:
        out = tick(self, now)
        events.append(("tick", now, None))
        if out is not None:
            commands.append(out.command)
        return out

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(ControlLoop, "on_pose", rec_pose)
        mp.setattr(ControlLoop, "tick", rec_tick)
        log, _run = run_scenario("clelia_mass", controller, 3, duration=DURATION)
    assert len(commands) == len(log.t) and len(commands) > 40 * DURATION
    np.testing.assert_array_equal(np.array([c.T for c in commands]), log.T)
    out = tmp_path_factory.mktemp(f"stack_{controller}")
    run = resolve_run(load_scenario("clelia_mass"), sim_overrides={"duration": DURATION})
    files = LoopFiles(out)
    write_params_files(run, files, controller=controller, seed=3)
    return controller, events, commands, files.controller_yaml


def node_loop(params_file: Path) -> ControlLoop:
    """The controller node's stack from its params file (as the node builds it)."""
    params = yaml.safe_load(params_file.read_text())[params_key(CONTROLLER_NODE)][
        "ros__parameters"]
    values = {k: v for k, v in flatten(params).items() if not k.startswith(TOPICS_PREFIX)}
    return ControlLoop.from_settings(settings_from_values(values))


def replay(loop: ControlLoop, events: list[Event], *, bridge: bool) -> list[Command]:
    out: list[Command] = []
    for kind, now, data in events:
        if kind == "pose":
            stamp, p, q = data
            if bridge:  # what the sim node publishes and the node's callback converts
                stamp, p, q = pose_from_msg(pose_to_msg(stamp, p, quat_to_rot(q)))
            loop.on_pose(now, stamp, p, q)
        else:
            res = loop.tick(now)
            if res is not None:
                out.append(res.command)
    return out


def test_the_node_stack_gives_the_commands_of_simulate_for_the_same_poses(
        flown: tuple[str, list[Event], list[Command], Path]) -> None:
    controller, events, commands, params_file = flown
    loop = node_loop(params_file)
    assert loop.controller.name == controller
    got = replay(loop, events, bridge=False)
    assert len(got) == len(commands)
    for i, (a, b) in enumerate(zip(got, commands, strict=True)):
        assert a.T == b.T and np.array_equal(a.tau, b.tau), f"command #{i} differs"


def test_through_the_message_bridge_the_commands_agree_to_the_replay_tolerance(
        flown: tuple[str, list[Event], list[Command], Path]) -> None:
    _controller, events, commands, params_file = flown
    got = replay(node_loop(params_file), events, bridge=True)
    assert len(got) == len(commands)
    a = np.array([[c.T, *c.tau] for c in got])
    b = np.array([[c.T, *c.tau] for c in commands])
    worst = float(np.max(np.abs(a - b) / (1e-9 + 1e-9 * np.abs(b))))
    print(f"largest difference through the bridge: {np.max(np.abs(a - b)):.3g} "
          f"({worst:.3g} of the tolerance)")
    assert worst <= 1.0


def test_each_command_carries_the_board_damping_the_vehicle_must_apply(
        flown: tuple[str, list[Event], list[Command], Path]) -> None:
    # given the node's stack for the experimental path (damping on the flight board)
    _controller, events, _commands, params_file = flown
    loop = node_loop(params_file)
    out = None
    for kind, now, data in events[:20]:
        if kind == "pose":
            loop.on_pose(now, *data)
        else:
            out = loop.tick(now) or out
    assert out is not None
    # then the damping it leaves to the board is the simulated board's (the split is exact)
    board = resolve_run(load_scenario("clelia_mass")).airframe.board
    assert board.enabled
    np.testing.assert_allclose(out.board_damping, board.rate_damping, rtol=1e-12)
    assert out.board_damping == loop.controller.board_damping
