"""quadnn sweep: table, heatmap, infeasible cells, kill-and-resume, Dask (issue 6, items 2-5)."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from quadnn_tools.cli import main
from quadnn_tools.sweep import parse_param

ROOT = Path(__file__).resolve().parents[1]
# 2 x 2 cells x 2 seeds x 1.5 s (the table's mechanics, not the flights, are under test);
# beta = 3.0 violates beta^2 < lambda_min(K_p) = 3.8
GRID = ["--param", "network.h_p=1.0,2.5", "--param", "gains.beta=0.5,3.0", "--seeds", "2",
        "--duration", "1.5", "--scenario", "clelia_wind", "--controller", "nn"]
# one run per batch (many appends), batched all the same
FAST = ["--batch", "1", "--min-batch", "1", "--workers", "1", "--quiet"]
HANG_S = 600.0  # s: a subprocess that takes longer is hung, not slow


def read(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def same_table(a: list[dict[str, str]], b: list[dict[str, str]]) -> None:
    """Equal row for row (floats to 1e-9 relative: batch composition moves the last bits)."""
    assert len(a) == len(b)
    for ra, rb in zip(a, b, strict=True):
        assert ra.keys() == rb.keys()
        for k in ra:
            if k == "runtime_s":
                continue
            x, y = ra[k], rb[k]
            try:
                fx, fy = float(x), float(y)
            except ValueError:
                assert x == y, (k, x, y)
            else:
                assert math.isclose(fx, fy, rel_tol=1e-9, abs_tol=1e-12), (k, x, y)


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ref")
    assert main(["sweep", *GRID, *FAST, "--out", str(out)]) == 0
    return out


def test_parse_param() -> None:
    assert parse_param("network.h_p=0.5:5:10") == (
        "network.h_p", [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0])
    assert parse_param("airframe.wind.enabled=true,false") == (
        "airframe.wind.enabled", [True, False])
    assert parse_param("gains.beta=0.5,3") == ("gains.beta", [0.5, 3])


def test_table_heatmap_and_infeasible(reference: Path) -> None:
    rows = read(reference / "results.csv")
    assert (reference / "heatmap.png").stat().st_size > 1000
    assert (reference / "sweep.json").exists()
    assert [(r["network.h_p"], r["gains.beta"], r["seed"]) for r in rows] == [
        (hp, b, s) for hp in ("1.0", "2.5") for b in ("0.5", "3.0") for s in ("0", "1")]
    for r in rows:
        if r["gains.beta"] == "3.0":
            assert r["infeasible"] == "true" and "stability condition" in r["reason"]
            assert r["ss_mean_err_m"] == ""
        else:
            assert r["infeasible"] == "false" and r["reason"] == ""
            assert r["diverged"] == "false" and r["status"] == "completed"
            assert 0.0 < float(r["ss_mean_err_m"]) < 1.0 and float(r["runtime_s"]) > 0.0
    # different seeds fly different wind; the same seed in another cell the same wind
    a, b = (r for r in rows if r["network.h_p"] == "1.0" and r["gains.beta"] == "0.5")
    assert a["ss_mean_err_m"] != b["ss_mean_err_m"]


def test_rerun_skips_and_refuses_other_grid(reference: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    before = (reference / "results.csv").read_bytes()
    assert main(["sweep", *GRID, *FAST, "--out", str(reference)]) == 0
    assert (reference / "results.csv").read_bytes() == before
    assert "0 batches" in capsys.readouterr().out
    other = [a if a != "gains.beta=0.5,3.0" else "gains.beta=0.5,1.0" for a in GRID]
    assert main(["sweep", *other, *FAST, "--out", str(reference)]) == 2
    assert "different sweep" in capsys.readouterr().err


def _start(out: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-m", "quadnn_tools.cli", "sweep", *GRID, *FAST,
                             "--out", str(out)], cwd=ROOT, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _interrupt_after(out: Path, rows: int, sig: int) -> subprocess.Popen[bytes]:
    """Start the sweep, wait until ``results.csv`` has ``rows`` rows, send ``sig``.

    The waits are hang guards only (HANG_S): a loaded machine may take long to import and fly
    the first runs; what is asserted is the rows the sweep wrote, not when."""
    p = _start(out)
    deadline = time.monotonic() + HANG_S
    path = out / "results.csv"
    while p.poll() is None:
        if path.exists() and len(read(path)) >= rows:
            break
        assert time.monotonic() < deadline, f"no {rows} rows after {HANG_S} s: hung?"
        time.sleep(0.02)
    assert p.poll() is None, "the sweep finished before it could be interrupted"
    os.killpg(p.pid, sig)  # the sweep and its worker processes (its own session)
    p.wait(timeout=HANG_S)
    return p


def test_kill_and_resume(reference: Path, tmp_path: Path) -> None:
    n_inf = 4  # infeasible rows are written first, then one row per batch
    p = _interrupt_after(tmp_path, n_inf + 1, signal.SIGINT)  # Ctrl-C
    assert p.returncode == 130, p.stderr.read() if p.stderr else b""
    first = read(tmp_path / "results.csv")
    assert n_inf + 1 <= len(first) < 8
    p = _interrupt_after(tmp_path, len(first) + 1, signal.SIGKILL)
    second = read(tmp_path / "results.csv")
    assert len(first) < len(second) < 8
    assert second[:len(first)] == first  # nothing finished was lost or rewritten
    assert main(["sweep", *GRID, *FAST, "--out", str(tmp_path)]) == 0
    final = read(tmp_path / "results.csv")
    keys = [(r["cell"], r["seed"]) for r in final]
    assert len(set(keys)) == len(keys) == 8
    same_table(final, read(reference / "results.csv"))
    for r in second:  # finished runs were not recomputed
        match = next(f for f in final if (f["cell"], f["seed"]) == (r["cell"], r["seed"]))
        assert match == r


def test_dask_local_cluster_same_table(reference: Path, tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        code = main(["sweep", *GRID, *FAST, "--out", str(tmp_path),
                     "--scheduler", cluster.scheduler_address])
    assert code == 0
    same_table(read(tmp_path / "results.csv"), read(reference / "results.csv"))
    assert (tmp_path / "heatmap.png").exists()


def test_diverged_runs_flagged(tmp_path: Path) -> None:
    # a 0.5 m divergence threshold: the start 1.5 m off the curve ends the run at once
    assert main(["sweep", "--param", "sim.divergence_error=0.5,10.0", "--duration", "3",
                 *FAST, "--out", str(tmp_path)]) == 0
    rows = read(tmp_path / "results.csv")
    assert [(r["sim.divergence_error"], r["diverged"], r["infeasible"]) for r in rows] == [
        ("0.5", "true", "false"), ("10.0", "false", "false")]
    assert rows[0]["ss_mean_err_m"] == "" and rows[0]["status"] != "completed"
    assert (tmp_path / "heatmap.png").exists()


# -- runs the batch does not cover: sequential simulate() in the same workers ---------------------

GNN = ["--scenario", "clelia_mass", "--controller", "gnn", "--param", "gains.k_R=0.3,0.7",
       "--seeds", "1", "--duration", "2"]


def _sequential_metrics(scenario: str, controller: str, seed: int, duration: float,
                        ctrl: dict[str, object] | None = None,
                        air: dict[str, object] | None = None, log_every: int = 1
                        ) -> dict[str, object]:
    """The metrics of one run flown directly by simulate(), as ``quadnn sim`` flies it, on the
    log thinned as the sweep thins it."""
    import dataclasses

    import numpy as np

    from quadnn_core.airframe import Airframe
    from quadnn_core.controllers.registry import make_controller
    from quadnn_core.metrics import metrics_of
    from quadnn_core.trajectories import make_trajectory
    from quadnn_tools.params_files import deep_merge, load_scenario, resolve_run

    sc = load_scenario(scenario)
    sc = dataclasses.replace(sc, airframe=deep_merge(sc.airframe, air or {}))
    run = resolve_run(sc, sim_overrides={"duration": duration})
    spec = dict(sc.trajectory)
    traj = make_trajectory(str(spec.pop("type")), spec)
    ctl = make_controller(controller, deep_merge(run.controller_params, ctrl or {}))
    from quadnn_core.sim import simulate
    from quadnn_core.sim.batch import thin_log

    log = simulate(Airframe(run.airframe), ctl, traj, run.sim, np.random.default_rng(seed))
    return metrics_of(thin_log(log, log_every), {"ss_start": duration / 2})


def test_a_controller_the_batch_refuses_runs_sequentially_and_resumes(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # given a gnn sweep on the experimental path (the batch flies the NN family only)
    assert main(["sweep", *GNN, *FAST, "--out", str(tmp_path)]) == 0
    assert "sequential because" in capsys.readouterr().out
    rows = read(tmp_path / "results.csv")
    # then every run was flown by simulate(), under the gnn section's key
    assert [(r["gnn.gains.k_R"], r["engine"], r["status"]) for r in rows] == [
        ("0.3", "sequential", "completed"), ("0.7", "sequential", "completed")]
    want = _sequential_metrics("clelia_mass", "gnn", 0, 2.0, {"gnn.gains.k_R": 0.3})
    assert float(rows[0]["ss_mean_err_m"]) == pytest.approx(want["ss_mean_err_m"], rel=1e-12)
    assert float(rows[0]["max_err_m"]) == pytest.approx(want["max_err_m"], rel=1e-12)
    # when the sweep was cut short after the first run, the rerun flies only the missing one
    path = tmp_path / "results.csv"
    lines = path.read_bytes().splitlines(keepends=True)
    path.write_bytes(b"".join(lines[:-1]))
    assert main(["sweep", *GNN, *FAST, "--out", str(tmp_path)]) == 0
    assert "1 batches" in capsys.readouterr().out
    again = read(path)
    assert again[0] == rows[0]
    same_table(again, rows)


def test_batched_and_sequential_runs_share_one_table(tmp_path: Path) -> None:
    # wind samples off the integrator grid are outside the batch: one cell batched, one
    # sequential, same metrics either way
    swept = "airframe.wind.sample_time"
    assert main(["sweep", "--param", f"{swept}=0.01,0.0015", "--duration",
                 "1", "--scenario", "clelia_wind", *FAST, "--out", str(tmp_path)]) == 0
    rows = read(tmp_path / "results.csv")
    assert [(r[swept], r["engine"]) for r in rows] == [("0.01", "batch"),
                                                        ("0.0015", "sequential")]
    for r in rows:
        # log_every = 10 on the 1 kHz path: the sweep's metrics use every 10th row
        want = _sequential_metrics("clelia_wind", "nn", 0, 1.0, air={
            "wind": {"sample_time": float(r[swept])}}, log_every=10)
        for key in ("ss_mean_err_m", "max_err_m", "saturation_time_s"):
            assert float(r[key]) == pytest.approx(want[key], rel=1e-9, abs=1e-12), key
        assert r["status"] == "completed"


def test_a_fault_and_motor_lag_sweep_is_batched(tmp_path: Path) -> None:
    assert main(["sweep", "--param", "airframe.rotors.time_constant=0.0,0.005", "--duration",
                 "1", "--scenario", "clelia_mass", "--fault", "blackout:0.5:0.05", *FAST,
                 "--out", str(tmp_path)]) == 0
    rows = read(tmp_path / "results.csv")
    assert [r["engine"] for r in rows] == ["batch", "batch"]
    assert json.loads((tmp_path / "sweep.json").read_text())["faults"] == ["blackout:0.5:0.05"]


def test_a_chunk_below_min_batch_flies_sequentially(tmp_path: Path) -> None:
    # two runs in chunks of one: a batch of one is slower than simulate(), which flies them
    assert main(["sweep", "--param", "network.h_p=1.0,2.0", "--duration", "0.2", "--batch", "1",
                 "--workers", "1", "--quiet", "--out", str(tmp_path)]) == 0
    assert [r["engine"] for r in read(tmp_path / "results.csv")] == ["sequential"] * 2


def test_a_results_table_without_engine_column_is_upgraded_on_resume(
        reference: Path, tmp_path: Path) -> None:
    import shutil

    old = tmp_path / "old"
    shutil.copytree(reference, old)
    rows = read(old / "results.csv")
    cols = [c for c in rows[0] if c != "engine"]
    with open(old / "results.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, lineterminator="\n", extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    assert main(["sweep", *GRID, *FAST, "--out", str(old)]) == 0
    assert read(old / "results.csv") == rows


@pytest.mark.parametrize(("controller", "param", "why"), [
    ("nn", "gnn.gains.k_R=0.3,0.5", "not a parameter of controller 'nn'"),
    ("gnn", "network.h_p=1.0,2.0", "not a parameter of controller 'gnn'"),
    ("nn", "estimator.max_dt=0.1,0.2", "not a parameter of controller 'nn'"),
    ("gnn", "gamma_W=0.1,0.2", "ambiguous"),
])
def test_a_key_the_controller_ignores_is_refused(
        controller: str, param: str, why: str, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sweep", "--controller", controller, "--param", param, *FAST,
                 "--out", str(tmp_path)]) == 2
    assert why in capsys.readouterr().err
