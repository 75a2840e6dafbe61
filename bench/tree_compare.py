"""What the side-by-side benches share (``bench_sim_speed.py``, ``bench_batch_vs.py``): a
worktree of the old commit, a snippet run in a fresh interpreter with a tree first on
``sys.path``, and the instructions callgrind counts for it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def tree_env(tree: Path, *, single_thread: bool) -> dict[str, str]:
    """This environment with ``tree`` on ``PYTHONPATH`` (and one BLAS thread if asked)."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    if single_thread:
        env["OPENBLAS_NUM_THREADS"] = "1"
    return env


def run_snippet(tree: Path, snippet: str, argv: Sequence[str], *,
                single_thread: bool = False) -> dict[str, float]:
    """Run ``snippet`` with ``tree`` and ``argv`` as its arguments; its last line's JSON."""
    out = subprocess.run([sys.executable, "-c", snippet, str(tree), *argv], cwd=tree,
                         env=tree_env(tree, single_thread=single_thread),
                         capture_output=True, text=True, check=True)
    result: dict[str, float] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def callgrind_count(tree: Path, snippet: str, argv: Sequence[str]) -> int:
    """Instructions callgrind counts for ``snippet`` run as :func:`run_snippet` would."""
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run(
            ["valgrind", "--tool=callgrind", "--trace-children=yes",
             f"--callgrind-out-file={tmp}/cg.%p", sys.executable, "-c", snippet, str(tree),
             *argv],
            cwd=tree, env=tree_env(tree, single_thread=True), capture_output=True, text=True,
            check=True)
    counts = [int(line.split("Collected :")[1]) for line in out.stderr.splitlines()
              if "Collected :" in line]
    return counts[-1]


@contextmanager
def old_worktree(rev: str) -> Iterator[Path]:
    """A temporary detached git worktree of ``rev``, removed afterwards."""
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "old"
        subprocess.run(["git", "worktree", "add", "--detach", "-q", str(tree), rev], cwd=ROOT,
                       check=True)
        try:
            yield tree
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT,
                           check=False)
