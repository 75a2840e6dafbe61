"""The ROS closed loop (controller + sim + recorder, separate processes) against the core.

The loop runs through :func:`quadnn_ros.closed_loop.run_closed_loop`, which starts the three
installed console scripts on a random ``ROS_DOMAIN_ID`` (the sim waits for matched endpoints,
never a fixed sleep) and always stops them. After every run no process of that domain may be
left.
"""

from __future__ import annotations

import ast
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ros_helpers_controller import random_domain

from msg_bridge import interfaces as ifc

pytestmark = pytest.mark.ros

pytest.importorskip("rclpy")

REPO = Path(__file__).resolve().parents[1]
CONTROLLER = Path(sys.executable).parent / "controller"


def controller_available() -> bool:
    return (REPO / "quadnn_ros" / "nodes" / "controller.py").is_file() and CONTROLLER.is_file()


needs_controller = pytest.mark.skipif(not controller_available(),
                                      reason="the controller node is not installed")


def live_processes_of_domain(domain: int) -> list[str]:
    """Command lines of running processes whose environment has ``ROS_DOMAIN_ID=domain``."""
    found = []
    tag = f"ROS_DOMAIN_ID={domain}".encode()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            env = (d / "environ").read_bytes().split(b"\0")
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = (d / "stat").read_text().split(")")[-1].split()[0]
        except OSError:
            continue
        if tag in env and "quadnn" in cmd and state != "Z":
            found.append(cmd)
    return found


@pytest.fixture(scope="module")
def clelia_mass_20s(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """One 20 s lockstep flight of clelia_mass (nn, seed 0) through the three console scripts:
    its output folder and metrics (shared: the tracking and the determinism tests read it)."""
    from quadnn_ros.closed_loop import run_closed_loop

    out = tmp_path_factory.mktemp("clelia_mass_20s")
    m = run_closed_loop("clelia_mass", out, duration=20.0, seed=0, controller="nn",
                        ss_start=10.0, domain=random_domain())
    return out, m


@pytest.mark.slow
@needs_controller
def test_ros_closed_loop_tracks_clelia_mass_like_the_core_only_run(
        clelia_mass_20s: tuple[Path, dict[str, Any]]) -> None:
    from quadnn_core.metrics import metrics_of
    from quadnn_tools.cli import run_scenario

    duration, seed, window = 20.0, 0, {"ss_start": 10.0}
    out, m = clelia_mass_20s
    core_log, _ = run_scenario("clelia_mass", "nn", seed, duration=duration)
    core = metrics_of(core_log, window)

    assert m["status"] == "completed"
    cl = m["closed_loop"]
    assert cl["sim"]["unanswered_startup_ticks"] == 0
    assert cl["rows"] == round(45 * duration) - 1  # ticks t_1 .. t_{N-1} carry a command
    err, ref = m["ss_mean_err_m"], core["ss_mean_err_m"]
    print(f"\nROS closed loop {100 * err:.2f} cm vs core-only {100 * ref:.2f} cm "
          f"(t >= 10 s); {duration:g} s in {cl['wall_time_s']:.1f} s wall "
          f"(x{cl['real_time_factor']:.2f}, sim loop x{cl['sim_loop_real_time_factor']:.2f})")
    assert abs(err - ref) <= max(0.10 * ref, 0.005)
    for name in ("metrics.json", "flight.mcap", "flight.png", "controller.yaml", "sim.yaml"):
        assert (out / name).stat().st_size > 0
    assert json.loads((out / "metrics.json").read_text())["ss_mean_err_m"] == err
    assert live_processes_of_domain(cl["domain_id"]) == []


@pytest.mark.slow
@needs_controller
def test_ros_closed_loop_is_deterministic_for_a_seed(
        clelia_mass_20s: tuple[Path, dict[str, Any]], tmp_path: Path) -> None:
    # lockstep: the sim publishes every frame stamped up to a tick before that tick's clock,
    # and the controller takes its whole pose queue at the tick (quadnn_core.control.loop), so the
    # commands are a function of the seed (replay --check relies on the same property): a
    # second, 4 s flight of the same seed is the first 4 s of the shared 20 s one, bit for bit
    # (the duration only says where the sim stops)
    from quadnn_ros.closed_loop import read_flight, run_closed_loop

    run_closed_loop("clelia_mass", tmp_path, duration=4.0, seed=0, domain=random_domain())
    a = read_flight(tmp_path / "flight.mcap")[0]
    full = read_flight(clelia_mass_20s[0] / "flight.mcap")[0]
    n = len(a.t)
    assert n >= round(45 * 4.0) - 1 and full.t[n - 1] < 4.0
    np.testing.assert_array_equal(a.t, full.t[:n])
    np.testing.assert_array_equal(a.p, full.p[:n])
    np.testing.assert_array_equal(a.d_hat, full.d_hat[:n])


def _failsafe_modes(bag: Path, topic: str) -> list[tuple[float, str, str]]:
    """(stamp s, failsafe.mode, failsafe.recent) of every controller status in the bag."""
    from msg_bridge.bag import open_bag

    b = open_bag(bag)
    out = []
    for m in b.messages([topic]):
        for st in b.decode(m).status:
            kv = {v.key: v.value for v in st.values}
            out.append((m.publish_time * 1e-9, kv["failsafe.mode"], kv["failsafe.recent"]))
    return out


@pytest.mark.slow
@needs_controller
def test_two_vehicles_fly_at_once_and_a_mocap_blackout_holds_only_its_own(
        clelia_mass_20s: tuple[Path, dict[str, Any]], tmp_path: Path) -> None:
    # Given one sim flying uav1 (seed 0) and uav2 (seed 1), each with its controller and
    # recorder under its namespace, and a 1 s mocap blackout on uav1 at t = 3 s
    from msg_bridge.bag import open_bag
    from quadnn_ros.closed_loop import read_flight, run_closed_loop

    m = run_closed_loop("clelia_mass", tmp_path, duration=6.0, seed=0, vehicles=2,
                        domain=random_domain(),
                        sim_extra={"uav1": {"faults": ["blackout:3.0:1.0"]}})
    fleet = m["vehicles"]
    assert set(fleet) == {"uav1", "uav2"}
    assert all(v["status"] == "completed" for v in fleet.values())
    status = {n: _failsafe_modes(tmp_path / n / "flight.mcap",
                                 ifc.resolve(ifc.STATUS.name, f"/{n}")) for n in fleet}
    # then uav1 went to HOLD during its blackout and came back, while uav2 stayed nominal
    hold = [t for t, mode, _ in status["uav1"] if mode == "hold"]
    assert hold and all(3.0 < t < 4.5 for t in hold), status["uav1"]
    assert status["uav1"][-1][1] == "nominal" and "nominal->hold" in status["uav1"][-1][2]
    assert {mode for _, mode, _ in status["uav2"]} == {"nominal"}
    assert status["uav2"][-1][2] == "none"  # no transition at all
    # ... each bag holds its own vehicle's topics only (and the global clock and events)
    for n in fleet:
        topics = set(open_bag(tmp_path / n / "flight.mcap").topics())
        assert all(t.startswith(f"/{n}/") or t in (ifc.CLOCK.name, ifc.PARAMETER_EVENTS.name)
                   for t in topics), topics
    # ... and the vehicles do not disturb each other: before its blackout, uav1 flew exactly
    # the single-vehicle flight of its seed
    one = read_flight(clelia_mass_20s[0] / "flight.mcap")[0]
    a = read_flight(tmp_path / "uav1" / "flight.mcap")[0]
    n = int(np.searchsorted(a.t, 3.0))
    assert n > 100
    np.testing.assert_array_equal(a.t[:n], one.t[:n])
    np.testing.assert_array_equal(a.p[:n], one.p[:n])
    # ... and replay --check finds the namespaced controller's parameters and topics
    from quadnn_tools.replay import check_bag

    report = check_bag(tmp_path / "uav2" / "flight.mcap")
    assert report.ok and report.topic == ifc.resolve(ifc.WRENCH.name, "/uav2"), report.text()
    assert live_processes_of_domain(m["closed_loop"]["domain_id"]) == []


@pytest.mark.slow
@needs_controller
def test_interrupting_the_runner_stops_every_node_and_keeps_the_bag_readable(
        tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader

    domain = random_domain()
    bag = tmp_path / "flight.mcap"
    cmd = [sys.executable, "-m", "quadnn_ros.closed_loop", "--scenario", "clelia_mass",
           "--duration", "60", "--out", str(tmp_path), "--domain", str(domain)]
    runner = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # mid-flight: the recorder has closed a chunk (flush_period 1 s) with ground truth in
        # it. The 60 s flight runs in lockstep, so however loaded the machine the runner is
        # still flying when the chunk lands; the limits below only catch a hang.
        hang_s = 600.0
        deadline = time.monotonic() + hang_s
        while not (bag.exists() and bag.stat().st_size > 30_000):
            assert runner.poll() is None, runner.communicate()
            assert time.monotonic() < deadline, f"no recorder chunk after {hang_s} s: hung?"
            time.sleep(0.05)
        runner.send_signal(signal.SIGINT)
        _, err = runner.communicate(timeout=hang_s)
    finally:
        if runner.poll() is None:
            runner.kill()
            runner.communicate()
    assert runner.returncode == 130, err
    assert live_processes_of_domain(domain) == []
    with AnyReader([bag]) as r:  # summary written: the recorder closed it on SIGINT
        n = sum(1 for _ in r.messages())
        topics = {c.topic for c in r.connections}
    assert n > 0
    want = (ifc.POSE, ifc.GROUND_TRUTH, ifc.WRENCH, ifc.CLOCK)
    assert {ifc.resolve(t.name) for t in want} <= topics


def test_closed_loop_params_files_resolve_the_scenario(tmp_path: Path) -> None:
    import yaml

    from quadnn_ros.closed_loop import LoopFiles, write_params_files
    from quadnn_tools.params_files import load_scenario, resolve_run

    run = resolve_run(load_scenario("clelia_mass"), sim_overrides={"duration": 7.0})
    files = LoopFiles(tmp_path)
    write_params_files(run, files, controller="nn", seed=4)
    ctrl = yaml.safe_load(files.controller_yaml.read_text())[ifc.params_key(ifc.CONTROLLER_NODE)][
        "ros__parameters"]
    sim = yaml.safe_load(files.sim_yaml.read_text())[ifc.params_key(ifc.SIM_NODE)][
        "ros__parameters"]
    assert ctrl["use_sim_time"] is True
    assert ctrl["control_rate"] == sim["sim"]["control_rate"] == 45.0
    assert ctrl["reference"] == {"type": "clelia", "speed": 1.0}
    assert ctrl["model"]["mass"] == sim["nominal"]["mass"] == 0.1976  # believed
    assert sim["airframe"]["mass"] == 0.247  # true
    assert ctrl["network"]["n"] == 512 and ctrl["gains"]["damping"] == "onboard"
    assert sim["sim"]["duration"] == 7.0 and sim["seed"] == 4 and sim["mode"] == "lockstep"
    assert sim["sim"]["sensing"] == "mocap" and sim["airframe"]["board"]["enabled"] is True


def test_launch_file_starts_the_three_nodes() -> None:
    src = (REPO / "launch" / "closed_loop.launch.py").read_text()
    tree = ast.parse(src)
    execs = {kw.value.value for node in ast.walk(tree) if isinstance(node, ast.Call)
             for kw in node.keywords if kw.arg == "executable"}
    assert execs == {"controller", "sim", "recorder"}
    pytest.importorskip("launch_ros")  # not installed here; on a ROS machine, build it too
    import importlib.util

    spec = importlib.util.spec_from_file_location("closed_loop_launch",
                                                  REPO / "launch" / "closed_loop.launch.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert len(mod.generate_launch_description().entities) >= 3
