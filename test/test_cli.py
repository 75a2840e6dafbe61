"""The ``quadnn`` command line as a user meets it: version, help, pipes, notes, progress."""

from __future__ import annotations

import fcntl
import json
import os
import pty
import struct
import subprocess
import sys
import termios
from pathlib import Path

import pytest

from quadnn_tools.cli import main

QUADNN = Path(sys.executable).parent / "quadnn"
GOLDEN_NN = Path(__file__).resolve().parent / "data" / "golden_nn.mcap"


def test_version_is_the_installed_package_metadata(capsys: pytest.CaptureFixture[str]) -> None:
    from importlib.metadata import version

    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out.strip() == f"quadnn {version('quadnn_ros')}"


def test_sweep_help_is_argparse_help_not_a_docstring(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    out = capsys.readouterr().out
    assert out.startswith("usage: quadnn sweep")
    assert "files in --out DIR:" in out and "--preset {fig3}" in out
    assert "``" not in out and ":func:" not in out  # no reST from the module docstring


@pytest.mark.parametrize(("argv", "wanted"), [
    (["metrics", "--help"], ["--ss-start S", "start of the steady-state window",
                             "--pose-topic TOPIC", "--wrench-topic TOPIC", "--namespace NS"]),
    (["bag", "--help"], ["info", "recover", "params", "rewrite the intact part"]),
    (["bag", "info", "--help"], ["rosbag2 folder", "--pose-topic TOPIC"]),
    (["bag", "recover", "--help"], ["the damaged MCAP file", "the complete MCAP file"]),
    (["compare", "--help"], ["--ss-start S", "--quiet"]),
    (["sim", "--help"], ["--ss-start S", "--quiet"]),
])
def test_every_option_and_bag_action_has_help(argv: list[str], wanted: list[str],
                                               capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(argv)
    out = " ".join(capsys.readouterr().out.split())  # argparse wraps at the terminal width
    for w in wanted:
        assert w in out, (w, out)


def test_a_reader_that_closes_the_pipe_ends_the_command_quietly() -> None:
    # `quadnn metrics BAG | head -0`: the reader is gone before the JSON is written
    p = subprocess.Popen([str(QUADNN), "metrics", str(GOLDEN_NN)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE)
    assert p.stdout is not None and p.stderr is not None
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) == 141  # as a process killed by SIGPIPE (cat, grep)
    assert "Traceback" not in err and "BrokenPipeError" not in err, err


def test_a_run_shorter_than_the_window_says_why_the_steady_state_is_null(
        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "--scenario", "clelia_mass", "--duration", "2"]) == 0
    out = capsys.readouterr()
    assert "steady-state mean error n/a" in out.out
    assert "window starts at 30 s (the default) and the flight ends at 2.0 s" in out.err
    assert "--ss-start S" in out.err
    assert main(["sim", "--scenario", "clelia_mass", "--duration", "2", "--ss-start", "1"]) == 0
    out = capsys.readouterr()
    assert "steady-state mean error n/a" not in out.out and "note:" not in out.err


def test_compare_of_short_runs_notes_the_window_and_ss_start_moves_it(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    base = ["compare", "--scenario", "clelia_mass", "--seeds", "1", "--controllers", "nn",
            "--duration", "2", "--workers", "1"]
    assert main(base) == 0
    out = capsys.readouterr()
    assert "| nn | n/a |" in out.out
    assert "the ss_* columns are n/a; --ss-start S moves it" in out.err
    js = tmp_path / "r.json"
    assert main([*base, "--ss-start", "1", "--json", str(js)]) == 0
    out = capsys.readouterr()
    assert "| nn | n/a |" not in out.out and "note:" not in out.err
    assert json.loads(js.read_text())["nn"][0]["ss_start_s"] == 1.0


def test_metrics_of_a_short_bag_note_the_window(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["metrics", str(GOLDEN_NN)]) == 0
    out = capsys.readouterr()
    m = json.loads(out.out)
    assert m["ss_mean_err_m"] is None and len(m["notes"]) == 1
    assert "starts at 30 s (the default) and the flight ends at 10.0 s" in out.err
    assert main(["metrics", str(GOLDEN_NN), "--ss-start", "5"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["ss_mean_err_m"] is not None and m["notes"] == []


def _stderr_on_a_terminal(*args: str) -> str:
    """What ``quadnn ARGS`` writes to stderr when stderr is a terminal (an 80-column pty)."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    try:
        p = subprocess.Popen([str(QUADNN), *args], stdout=subprocess.DEVNULL, stderr=slave,
                             stdin=subprocess.DEVNULL)
        os.close(slave)
        chunks = []
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:  # EIO: the child closed the terminal
                break
            if not data:
                break
            chunks.append(data)
        assert p.wait(timeout=120) == 0
    finally:
        os.close(master)
    return b"".join(chunks).decode(errors="replace")


@pytest.mark.parametrize("command", [
    ["sim", "--scenario", "clelia_mass", "--duration", "1.5", "--ss-start", "1"],
    ["compare", "--scenario", "clelia_mass", "--seeds", "1", "--controllers", "nn",
     "--duration", "1.5", "--workers", "1", "--ss-start", "1"],
])
def test_sim_and_compare_draw_a_progress_bar_on_a_terminal_only(
        command: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    shown = _stderr_on_a_terminal(*command)
    assert f"{command[0]}: 100%" in shown, shown
    assert "100%" not in _stderr_on_a_terminal(*command, "--quiet")
    assert main(command) == 0  # stderr not a terminal (captured): no bar
    assert "100%" not in capsys.readouterr().err
