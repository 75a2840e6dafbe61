"""``quadnn tune`` on a tiny budget: bad ranges refused, the result loads, the plot is written,
a rerun resumes, and no gain that breaks a stability condition is ever the result."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import yaml

from quadnn_core.config import ConfigError
from quadnn_core.controllers.registry import controller_config
from quadnn_tools.cli import main
from quadnn_tools.params_files import load_scenario, resolve_run
from quadnn_tools.tune import make_problem, open_study, parse_range, spec_of

# clelia_mass cut to 3 s (the steady-state window then starts at 1.5 s), two training seeds
TINY = ["tune", "--scenario", "clelia_mass", "--controller", "nn", "--duration", "3",
        "--set", "sim.estimator.kind=kalman", "--param", "adaptation.K_theta=0.05:0.3",
        "--param", "gains.beta=0.3:2.5", "--seeds", "2", "--ask", "2", "--workers", "1",
        "--holdout-seeds", "10-10"]


def trials_of(out: Path) -> list[dict[str, str]]:
    with open(out / "trials.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize(("param", "fragment"), [
    ("gains.K_p", "expected KEY=LO:HI"),
    ("gains.K_p=2:x", "must be numbers"),
    ("gains.K_p=5:2", "expected LO < HI"),
    ("gains.K_p=2:2", "expected LO < HI"),
    ("gains.K_p=0:2:log", "LO > 0"),
    ("gains.K_p=1:2:3", "expected LO:HI or LO:HI:log"),
])
def test_a_malformed_range_is_refused_with_its_key(param: str, fragment: str) -> None:
    with pytest.raises(ConfigError, match=fragment):
        parse_range(param)


@pytest.mark.parametrize(("param", "fragment"), [
    ("gains.Kp=1:2", "unknown controller parameter"),
    ("gnn.gains.k_x=1:2", "not a parameter of controller 'nn'"),
    ("gains.damping=1:2", "not a number"),
    ("sim.duration=1:2", "tune controller parameters"),
])
def test_a_range_on_a_key_the_law_cannot_tune_is_refused(param: str, fragment: str,
                                                          capsys: pytest.CaptureFixture[str],
                                                          tmp_path: Path) -> None:
    code = main(["tune", "--scenario", "clelia_mass", "--param", param, "--trials", "1",
                 "--out", str(tmp_path / "t")])
    assert code == 2
    err = capsys.readouterr().err
    assert fragment in err and param.split("=")[0] in err
    assert not (tmp_path / "t").exists()  # refused before anything was written


def test_a_tiny_tune_writes_a_loadable_overlay_and_a_plot_then_resumes(tmp_path: Path) -> None:
    out = tmp_path / "tune"
    spec = spec_of(_args([*TINY, "--trials", "4", "--out", str(out)]))
    # given: the first asks pinned, one gain pair breaking beta^2 < lambda_min(K_p) = 3.8
    out.mkdir()
    study = open_study(out, spec)
    study.enqueue_trial({"adaptation.K_theta": 0.2, "gains.beta": 2.4})
    study.enqueue_trial({"adaptation.K_theta": 0.1, "gains.beta": 0.5})
    del study
    # when
    assert main([*TINY, "--trials", "4", "--out", str(out)]) == 0
    # then: the unstable pair is refused with its reason and is not the result
    rows = trials_of(out)
    assert len(rows) == 4
    assert rows[0]["state"] == "PRUNED" and "beta^2 < lambda_min(K_p)" in rows[0]["reason"]
    summary = json.loads((out / "summary.json").read_text())
    best = summary["best"]
    assert best["trial"] != 0 and all(r["state"] in ("COMPLETE", "PRUNED") for r in rows)
    done = [r for r in rows if r["state"] == "COMPLETE"]
    assert {r["engine"] for r in done} == {"batch"}  # the filter flies on the batch
    assert float(best["train_mean_m"]) == min(float(r["value_m"]) for r in done)
    assert best["holdout_seeds"] == [10] and best["holdout_mean_m"] > 0.0
    # the overlay sets the --set key and the tuned keys only, and loads over the scenario
    doc = yaml.safe_load((out / "tuned.yaml").read_text())
    run = resolve_run(load_scenario("clelia_mass"), overlays=(out / "tuned.yaml",))
    cfg = controller_config("nn", run.controller_params, source=run.controller_source)
    assert cfg.gains.beta == pytest.approx(best["params"]["gains.beta"])
    assert cfg.adaptation.K_theta == pytest.approx(best["params"]["adaptation.K_theta"])
    assert run.sim.estimator.kind == "kalman"
    assert doc["/**/quadnn_controller"]["ros__parameters"] == {
        "adaptation": {"K_theta": best["params"]["adaptation.K_theta"]},
        "gains": {"beta": best["params"]["gains.beta"]}}
    assert doc["/**/quadnn_sim"]["ros__parameters"] == {"sim": {"estimator": {"kind": "kalman"}}}
    assert (out / "convergence.png").stat().st_size > 10_000
    # when: rerun with a larger budget in the same directory
    assert main([*TINY, "--trials", "6", "--out", str(out)]) == 0
    # then: the four trials are kept, two more flown
    again = trials_of(out)
    assert len(again) == 6 and again[:4] == rows
    assert json.loads((out / "summary.json").read_text())["trials_this_run"] == 2
    # and a different definition in the same directory is refused
    assert main([*TINY[:-2], "--seeds", "3", "--trials", "6", "--out", str(out)]) == 2


def test_a_kalman_tune_is_flown_by_the_batch(tmp_path: Path) -> None:
    # given the tiny tune's definition (sim.estimator.kind=kalman), when the problem is made
    problem = make_problem(spec_of(_args([*TINY, "--trials", "2", "--out", str(tmp_path)])))
    # then its trials are rows of simulate_batch calls, with the filter
    assert problem.engine == "batch" and problem.fallback == ""
    run = problem.runs({"adaptation.K_theta": 0.1, "gains.beta": 0.5}, [0])[0]
    assert run.sim.estimator.kind == "kalman"


def test_a_law_the_batch_refuses_is_tuned_run_by_run_and_says_so(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["tune", "--scenario", "clelia_mass", "--controller", "gnn", "--duration", "2",
            "--param", "gnn.gains.k_x=1.0:2.0", "--seeds", "1", "--trials", "2", "--ask", "2",
            "--workers", "1", "--holdout-seeds", "10-10", "--out", str(tmp_path / "g")]
    assert make_problem(spec_of(_args(args))).engine == "sequential"
    assert main(args) == 0
    assert "engine sequential" in capsys.readouterr().err
    assert {r["engine"] for r in trials_of(tmp_path / "g")} == {"sequential"}


def _args(argv: list[str]) -> object:
    from quadnn_tools.cli import build_parser

    return build_parser().parse_args(argv)


@pytest.mark.parametrize("scenario", ["clelia_mass_wind", "clelia_mass", "fan_hover",
                                      "ground_effect"])
def test_the_tuned_45hz_profile_overlays_the_experimental_scenarios(scenario: str) -> None:
    from quadnn_tools.params_files import params_dir

    profile = params_dir() / "profiles" / "tuned_45hz.yaml"
    plain = resolve_run(load_scenario(scenario))
    run = resolve_run(load_scenario(scenario), overlays=(profile,))
    cfg = controller_config("nn", run.controller_params, source=run.controller_source)
    base = controller_config("nn", plain.controller_params)
    # the estimator for both the sim and the node; the bound in m/s^2; the rest the scenario's
    assert run.sim.estimator.kind == "kalman"
    assert run.controller_params["estimator"]["kind"] == "kalman"
    assert cfg.adaptation.max_disturbance > 0.0 and cfg.theta_bound() > base.theta_bound()
    assert cfg.network == base.network and cfg.model == base.model
    assert run.airframe == plain.airframe


@pytest.mark.parametrize("law", ["ia", "gnn"])
def test_each_comparison_profile_gives_its_law_the_filter_and_its_own_tuned_gains(
        law: str) -> None:
    from quadnn_tools.params_files import params_dir

    profile = params_dir() / "profiles" / f"tuned_45hz_{law}.yaml"
    plain = resolve_run(load_scenario("clelia_mass_wind"))
    run = resolve_run(load_scenario("clelia_mass_wind"), overlays=(profile,))
    # the same estimator as the NN's profile, for the sim and the node; gains that validate
    assert run.sim.estimator.kind == "kalman"
    assert run.controller_params["estimator"]["kind"] == "kalman"
    cfg = controller_config(law, run.controller_params, source=str(profile))
    assert cfg != controller_config(law, plain.controller_params)
    assert run.airframe == plain.airframe


def test_dotted_keys_under_a_new_section_nest_in_the_overlay() -> None:
    from quadnn_tools.params_files import deep_merge

    # given keys of one section that does not exist yet (a gnn tune's overlay), when merged
    merged = deep_merge({}, {"gnn.gains.k_x": 2.0, "gnn.gains.k_v": 1.0,
                             "gnn.force_network.gamma_W": 0.5})
    # then every dotted key is nested, none kept as "gains.k_x"
    assert merged == {"gnn": {"gains": {"k_x": 2.0, "k_v": 1.0},
                              "force_network": {"gamma_W": 0.5}}}
