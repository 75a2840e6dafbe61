"""colcon builds the package and the installed executable is what `ros2 run` would start."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)


def _copy_sources(dst: Path) -> None:
    files = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True,
                           check=True).stdout.split()
    for f in files:
        target = dst / f
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / f, target)


@pytest.mark.ros
@pytest.mark.slow
def test_colcon_build_installs_the_executables_and_ros2_run_finds_them(tmp_path: Path) -> None:
    colcon = VENV / "bin" / "colcon"
    if not colcon.exists():
        pytest.skip("colcon is not installed in this environment")
    _copy_sources(tmp_path / "src" / "quadnn_ros")
    env = {**os.environ, "VIRTUAL_ENV": str(VENV), "AMENT_PREFIX_PATH": str(VENV),
           "PATH": f"{VENV / 'bin'}:{os.environ['PATH']}"}
    build = subprocess.run([str(colcon), "build", "--base-paths", "src"], cwd=tmp_path, env=env,
                           capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stdout + build.stderr
    install = tmp_path / "install"
    exe = install / "quadnn_ros" / "lib" / "quadnn_ros" / "controller"
    params = install / "quadnn_ros" / "share" / "quadnn_ros" / "params" / "controller.yaml"
    for name in ("controller", "sim", "recorder", "replay", "quadnn"):
        assert (exe.parent / name).exists(), name
    assert params.exists()
    # ros2 run's lookup: <prefix of the package in the ament index>/lib/<package>/<executable>
    lookup = (
        "import os; from ament_index_python.packages import get_package_prefix as g; "
        "print(os.path.join(g('quadnn_ros'), 'lib', 'quadnn_ros', 'controller'))"
    )
    sourced = f"set +u; . {install / 'setup.sh'}; "
    found = subprocess.run(["bash", "-c", sourced + f"python -c \"{lookup}\""], env=env,
                           capture_output=True, text=True, timeout=60, check=True)
    assert found.stdout.strip() == str(exe)
    # and it runs with the installed params file, on an isolated domain
    from ros_helpers_controller import random_domain

    env_run = {**env, "ROS_DOMAIN_ID": str(random_domain()),
               "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    proc = subprocess.Popen(["bash", "-c", sourced + f"exec {exe} --ros-args --params-file "
                             f"{params}"], env=env_run, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 30.0
        out = ""
        assert proc.stdout is not None
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            out += line
            if "controller nn at 45 Hz" in line or proc.poll() is not None:
                break
        assert "controller nn at 45 Hz" in out, out
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
