"""Suite-wide pytest configuration.

``make test`` runs pytest-xdist workers (one more than cores), each test file on one worker
(``--dist loadfile``); the files are handed out in collection order, so the ones that take
longest (measured with ``--durations``, about 30-60 s of CPU each on the 2-core machine) go
first and the short ones fill in at the end: the workers then finish together instead of one
waiting for a long file started last. Within a file the order is unchanged.
"""

from __future__ import annotations

import pytest

#: The longest files first (``make test PYTEST_ARGS=--durations=0``); the rest keep their order.
LONGEST_FIRST = (
    "test_closed_loop.py",
    "test_bags.py",
    "test_batch_sim.py",
    "test_closed_loop_ros.py",
    "test_faults_failsafe.py",
    "test_sweep.py",
    "test_geometric_nn.py",
    "test_sim_node.py",
    "test_airframe.py",
)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: keeps the rest
