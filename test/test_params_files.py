"""The shipped parameter files load, every scenario resolves, and bad files fail clearly."""

from __future__ import annotations

from pathlib import Path

import pytest

from msg_bridge.interfaces import CONTROLLER_NODE
from quadnn_core.config import ConfigError
from quadnn_core.controllers.registry import CONTROLLERS, make_controller
from quadnn_tools.cli import main
from quadnn_tools.params_files import (
    load_params_file,
    load_scenario,
    params_dir,
    resolve_run,
    scenario_names,
)


@pytest.mark.parametrize("scenario", scenario_names())
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_every_shipped_scenario_resolves_for_every_controller(scenario: str,
                                                              controller: str) -> None:
    run = resolve_run(load_scenario(scenario))
    ctrl = make_controller(controller, run.controller_params, source=run.controller_source)
    assert ctrl.name == controller
    assert run.sim.duration > 0.0


def test_controller_file_holds_table1() -> None:
    p = load_params_file(params_dir() / "controller.yaml", CONTROLLER_NODE)
    assert p["gains"]["K_p"] == [3.8, 3.8, 3.8] and p["gains"]["beta"] == 0.5
    assert p["network"]["n"] == 1024 and p["network"]["sigma"] == 7.07


def write(tmp_path: Path, text: str) -> Path:
    f = tmp_path / "controller.yaml"
    f.write_text(text)
    return f


@pytest.mark.parametrize(
    ("body", "fragment"),
    [
        (f"{CONTROLLER_NODE}:\n  ros__parameters:\n    model:\n      mass: 1\n",
         "model.mass': expected a double, got the integer 1 (write 1.0)"),
        (f"{CONTROLLER_NODE}:\n  ros__parameters:\n    gains:\n      betta: 0.5\n",
         "gains.betta': unknown parameter"),
        (f"{CONTROLLER_NODE}:\n  ros__parameters:\n    gains:\n      beta: 3.0\n",
         "beta^2 < lambda_min(K_p)"),
        (f"{CONTROLLER_NODE}:\n  ros__parameters:\n    model:\n      mass: 2.0e9\n",
         ""),  # a valid double: 2.0e9 has no sign, so YAML 1.1 reads a string
        (f"{CONTROLLER_NODE}: [1, 2\n", "invalid YAML"),
        ("other_node:\n  ros__parameters: {}\n", f"no parameters for node '{CONTROLLER_NODE}'"),
    ],
)
def test_bad_controller_file_is_refused_with_file_and_key(tmp_path: Path, body: str,
                                                          fragment: str) -> None:
    f = write(tmp_path, body)
    with pytest.raises(ConfigError) as err:
        make_controller("nn", load_params_file(f, CONTROLLER_NODE), source=str(f))
    assert str(f) in str(err.value) or CONTROLLER_NODE in str(err.value)
    assert fragment in str(err.value)
    if "2.0e9" in body:
        assert "write 1.0e+9" in str(err.value)


def test_missing_params_file_is_one_clear_line(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nope.yaml"
    code = main(["sim", "--scenario", "hover", "--duration", "1",
                 "--controller-params", str(missing)])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1
    assert str(missing) in err and "cannot read" in err


def test_unknown_scenario_lists_the_known_ones(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "--scenario", "moon_landing"]) == 2
    err = capsys.readouterr().err
    assert "unknown scenario 'moon_landing'" in err and "clelia_wind" in err


def test_a_config_error_survives_pickling_with_its_fields() -> None:
    # a worker process's error (compare, sweep, the benches' pools) reaches the parent whole
    import pickle

    from quadnn_core.config import ConfigError

    err = pickle.loads(pickle.dumps(ConfigError("f.yaml", "gains.K_p", "expected 3 numbers")))
    assert (err.source, err.key, err.message) == ("f.yaml", "gains.K_p", "expected 3 numbers")
    assert str(err) == "f.yaml: parameter 'gains.K_p': expected 3 numbers"
