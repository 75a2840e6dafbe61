"""Suite-wide pytest configuration.

``make test`` runs pytest-xdist workers (one more than cores), each test file on one worker
(``--dist loadfile``); the files are handed out in collection order, so the ones that take
longest (measured with ``--durations``, about 30-60 s of CPU each on the 2-core machine) go
first and the short ones fill in at the end: the workers then finish together instead of one
waiting for a long file started last. Within a file the order is unchanged.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import signal
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

#: The longest files first (wall seconds per file from ``make test PYTEST_ARGS=--durations=0``,
#: summed by file); the rest keep their order.
LONGEST_FIRST = (
    "test_mission_ros.py",
    "test_px4_output.py",
    "test_sim_node.py",
    "test_bags.py",
    "test_closed_loop.py",
    "test_stack_links_ros.py",
    "test_closed_loop_ros.py",
    "test_readme_ros.py",
    "test_batch_sim.py",
    "test_commanded_ros.py",
    "test_flight_phases.py",
    "test_sweep.py",
    "test_geometric_nn.py",
    "test_vehicle_profiles.py",
    "test_controller_node.py",
    "test_stack_links.py",
    "test_faults_failsafe.py",
    "test_robustness_node.py",
    "test_real_bags.py",
    "test_airframe.py",
    "test_property_inputs.py",
    "test_cli.py",
)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: keeps the rest


def pytest_configure(config: pytest.Config) -> None:
    # Tests interrupt the processes they start with SIGINT, as Ctrl-C would. A shell starts a
    # background job (``make test &`` in a script, ``nohup``) with SIGINT ignored, and an ignored
    # signal stays ignored across fork and exec: the sweep under test then finished instead of
    # stopping. Handled here, it is reset to the default in every process the suite starts.
    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(scope="session")
def wrench_reference(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., dict[str, Any]]:
    """``wrench_reference(profile, **kw)``: the metrics of ``run_closed_loop`` flying the vehicle
    profile on the wrench path (the reference an output is compared with), flown once per
    session for the same arguments and shared by every file and pytest-xdist worker that asks
    (the flight is a deterministic lockstep run, and two files compare outputs against the same
    x500 flight). A worker that asks while another flies it waits for that result."""
    base = tmp_path_factory.getbasetemp()
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base  # this session's

    def fly(profile: Path, **kw: Any) -> dict[str, Any]:
        from ros_helpers_controller import random_domain

        from quadnn_ros.closed_loop import run_closed_loop

        key = hashlib.sha256(json.dumps([str(profile), kw], sort_keys=True).encode())
        out = root / f"wrench_reference_{key.hexdigest()[:12]}"
        with open(out.with_suffix(".lock"), "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
            done = out / "reference.json"
            if not done.exists():
                res = run_closed_loop("", out, profile=profile, domain=random_domain(), **kw)
                tmp = done.with_suffix(".tmp")
                tmp.write_text(json.dumps(res))
                tmp.replace(done)
            result: dict[str, Any] = json.loads(done.read_text())
            return result

    return fly
