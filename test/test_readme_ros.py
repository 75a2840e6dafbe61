"""The README's "On a ROS 2 Jazzy machine" commands, read from the README and run as written.

The first ``sh`` block of that section is the script: the only change is ``ros2 run
quadnn_ros X`` -> ``install/quadnn_ros/lib/quadnn_ros/X`` (no ``ros2`` command on PyPI; that is
the file ``ros2 run`` starts). It runs in a copy of the repository on a random domain, builds
with colcon, flies ``clelia_mass`` in real time and prints the bag's metrics.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)
SECTION = "## On a ROS 2 Jazzy machine"


def readme_script() -> list[str]:
    """The command lines of the section's first ``sh`` block (README text, not a copy)."""
    text = (REPO / "README.md").read_text()
    body = text[text.index(SECTION):]
    block = re.search(r"```sh\n(.*?)```", body, re.S)
    assert block is not None, f"no sh block under {SECTION!r}"
    return [ln for ln in block.group(1).splitlines() if ln.strip()]


def translated(lines: list[str]) -> str:
    return "\n".join(ln.replace("ros2 run quadnn_ros ", "install/quadnn_ros/lib/quadnn_ros/")
                     for ln in lines) + "\n"


def test_the_readme_block_builds_flies_records_and_measures() -> None:
    # the commands the test below runs: what the README promises, not a paraphrase
    lines = readme_script()
    assert lines[0].startswith("colcon build --packages-select quadnn_ros")
    assert any("sim " in ln and "mode:=realtime" in ln and "sim.duration:=30.0" in ln
               for ln in lines)
    assert sum(ln.startswith("ros2 run quadnn_ros ") for ln in lines) == 4
    assert "ros2" not in translated(lines).replace("ros2_", "")


def test_the_clelia_mass_params_files_are_the_resolved_scenario(tmp_path: Path) -> None:
    from quadnn_ros.closed_loop import write_scenario_params

    for path in write_scenario_params("clelia_mass", tmp_path):
        committed = REPO / "params" / "clelia_mass" / path.name
        assert yaml.safe_load(committed.read_text()) == yaml.safe_load(path.read_text()), (
            f"{committed} is stale: python -m quadnn_ros.closed_loop --scenario clelia_mass "
            "--write-params params/clelia_mass")


def test_an_overlay_reaches_the_written_params_files_and_a_missing_one_is_named(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from quadnn_ros.closed_loop import main

    kalman = REPO / "params" / "profiles" / "kalman.yaml"
    assert main(["--scenario", "clelia_mass", "--overlay", str(kalman),
                 "--write-params", str(tmp_path)]) == 0
    ctrl = yaml.safe_load((tmp_path / "controller.yaml").read_text())
    (params,) = ctrl.values()
    assert params["ros__parameters"]["estimator"]["kind"] == "kalman"
    assert f"--overlay {kalman}" in (tmp_path / "controller.yaml").read_text()
    missing = tmp_path / "nope.yaml"
    assert main(["--scenario", "clelia_mass", "--overlay", str(missing),
                 "--write-params", str(tmp_path / "x")]) == 2
    assert str(missing) in capsys.readouterr().err


@pytest.mark.ros
@pytest.mark.slow
def test_the_readme_commands_fly_clelia_mass_for_30_s_in_real_time(tmp_path: Path) -> None:
    from ros_helpers_controller import random_domain

    from quadnn_core.metrics import metrics_of
    from quadnn_tools.cli import run_scenario

    if not (VENV / "bin" / "colcon").exists():
        pytest.skip("colcon is not installed in this environment")
    ws = tmp_path / "quadnn"
    files = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True,
                           check=True).stdout.split()
    for f in files:
        (ws / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / f, ws / f)
    script = ws / "readme.sh"
    script.write_text(translated(readme_script()))
    env = {**os.environ, "VIRTUAL_ENV": str(VENV), "AMENT_PREFIX_PATH": str(VENV),
           "PATH": f"{VENV / 'bin'}:{os.environ['PATH']}", "PYTHONUNBUFFERED": "1",
           "ROS_DOMAIN_ID": str(random_domain()), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    res = subprocess.run(["bash", str(script)], cwd=ws, env=env, capture_output=True,
                         text=True, timeout=240, start_new_session=True)
    out = res.stdout + res.stderr
    assert res.returncode == 0, out[-4000:]
    # the sim flew the whole 30 s in real time
    done = re.search(r"done: 30\.00 s simulated in ([\d.]+) s wall", out)
    assert done is not None, out[-4000:]
    assert float(done.group(1)) >= 30.0 - 0.01
    assert "stamp_offset" not in out
    # the metrics the last command printed (its JSON is the end of stdout)
    m = json.loads(res.stdout[res.stdout.rindex("\n{") + 1:])
    assert m["status"] == "completed" and m["ss_start_s"] == 20.0
    log, _run = run_scenario("clelia_mass", "nn", 0, duration=30.0)
    core = metrics_of(log, {"ss_start": 20.0})["ss_mean_err_m"]
    print(f"\nREADME real-time flight: {100 * m['ss_mean_err_m']:.2f} cm over t >= 20 s "
          f"(core-only {100 * core:.2f} cm), {done.group(1)} s wall")
    # it flew: alone it matches the core (1.67 cm both, seen); beside the rest of the suite on
    # 2 cores a real-time loop flies worse (8.8 cm seen), so the 2x-lockstep bound under load
    # is bench/bench_realtime_loop.py's (README, "Real time"), and this asserts only a flight
    # that tracked (well inside the 10 m divergence stop)
    assert m["ss_mean_err_m"] < max(2.0 * core, 0.15)
