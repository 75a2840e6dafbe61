"""quadnn compare: every controller on the same seeds, tables, JSON and the overlay plot."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from quadnn_tools.cli import compare_table, main

KEYS = {"ss_mean_err_m", "ss_std_err_m", "ss_mean_err_xy_m", "rmse_m", "max_err_m", "diverged"}


def test_compare_writes_table_json_and_plot(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    out, js, png = tmp_path / "t.md", tmp_path / "r.json", tmp_path / "e.png"
    code = main(["compare", "--scenario", "fan_hover", "--seeds", "2", "--duration", "25",
                 "--controllers", "nn", "ia", "--workers", "2", "--out", str(out),
                 "--json", str(js), "--plot", str(png)])
    assert code == 0
    results = json.loads(js.read_text())
    assert set(results) == {"nn", "ia"}
    for runs in results.values():
        assert [m["seed"] for m in runs] == [0, 1]
        for m in runs:
            assert KEYS <= set(m)
            assert "fan_off_ss_mean_err_m" in m and "fan_on_ss_mean_err_m" in m
    table = out.read_text()
    assert "| nn |" in table and "| ia |" in table and "fan_on_ss_mean_err" in table
    assert png.stat().st_size > 10_000
    assert "| nn |" in capsys.readouterr().out


def test_same_seed_gives_the_same_run_in_a_worker() -> None:
    from quadnn_tools.cli import _compare_job

    a = _compare_job(("ground_effect", "nn_off", 3, 8.0, None, ()))["metrics"]
    b = _compare_job(("ground_effect", "nn_off", 3, 8.0, None, ()))["metrics"]
    assert a["ss_mean_err_m"] == b["ss_mean_err_m"]


def test_compare_table_reports_mean_and_std_in_cm() -> None:
    runs = [{"ss_mean_err_m": 0.01, "ss_mean_err_xy_m": 0.01, "ss_std_err_m": 0.0,
             "rmse_m": 0.01, "max_err_m": 0.02, "diverged": False, "saturation_time_s": 0.0,
             "wall_time_s": 1.0},
            {"ss_mean_err_m": 0.03, "ss_mean_err_xy_m": 0.01, "ss_std_err_m": 0.0,
             "rmse_m": 0.01, "max_err_m": 0.02, "diverged": False, "saturation_time_s": 0.0,
             "wall_time_s": 1.0}]
    table = compare_table({"nn": runs})
    assert "| nn | 2.00 ± 1.00 |" in table
    assert "0/2" in table
