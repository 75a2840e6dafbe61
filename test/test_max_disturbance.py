"""The disturbance bound in physical units: ``adaptation.max_disturbance`` (m/s^2 per axis) sets
the projection bound ``theta_B`` from the network's activation norm (README, "The disturbance
bound")."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from quadnn_core.config import ConfigError, from_mapping
from quadnn_core.controllers import NNAdaptiveController, NNControllerConfig
from quadnn_core.controllers.nn_adaptive import adapt_constants
from quadnn_core.controllers.registry import controller_config
from quadnn_core.sim.batch import BatchRun, simulate_batch, simulate_run
from quadnn_core.trajectories import Clelia
from quadnn_core.types import ReferenceSample, VehicleState
from quadnn_tools.params_files import deep_merge, load_scenario, resolve_run


def config(n: int = 512, d_max: float = 0.0, **adaptation: object) -> NNControllerConfig:
    return from_mapping(NNControllerConfig, {"network": {"n": n}, "adaptation": {
        "max_disturbance": d_max, **adaptation}})


@pytest.mark.parametrize("n", [256, 512, 1024])
@pytest.mark.parametrize("d_max", [1.5, 6.0])
def test_max_disturbance_gives_theta_B_of_the_gaussian_closed_form(n: int, d_max: float
                                                                    ) -> None:
    # given: sum_i exp(-2 Delta_i^2 |c|^2 / sigma^2) ~ (n/2) sigma sqrt(pi/2) / |c| (the
    # Riemann sum of a Gaussian over Delta in [-1, 1), width << 1)
    cfg = config(n, d_max)
    net = cfg.network
    c_norm = float(np.linalg.norm(net.centre_direction()))
    w_norm = math.sqrt(n / 2 * net.sigma * math.sqrt(math.pi / 2) / c_norm)
    # then
    assert cfg.theta_bound() == pytest.approx(d_max / w_norm, rel=1e-6)
    assert adapt_constants(cfg).thB2 == pytest.approx((d_max / w_norm) ** 2, rel=1e-6)


def test_weights_on_the_bound_output_max_disturbance_at_the_origin() -> None:
    # given: each column of theta_hat on the sphere ||theta_i|| = B along W(0)
    c = NNAdaptiveController(config(512, 4.5))
    W0 = c.rbf(np.zeros(13))
    c.state.theta_hat_T[:] = c.config.theta_bound() * W0 / np.linalg.norm(W0)
    # when
    d_hat = c.state.theta_hat_T @ W0
    # then
    np.testing.assert_allclose(d_hat, [4.5, 4.5, 4.5], rtol=1e-12)
    assert c.diagnostics().weight_bounds == pytest.approx((c.config.theta_bound(),) * 3)


def test_zero_max_disturbance_keeps_the_papers_theta_B() -> None:
    paper = NNControllerConfig()
    assert paper.adaptation.max_disturbance == 0.0
    assert paper.theta_bound() == 0.25
    assert adapt_constants(paper) == adapt_constants(config(1024, 0.0))


def test_ia_keeps_its_own_bound_under_a_max_disturbance() -> None:
    ia = controller_config("ia", {"adaptation": {"max_disturbance": 6.0},
                                  "ia": {"B": 5.0}})
    assert ia.theta_bound() == 5.0


@pytest.mark.parametrize(("value", "fragment"), [
    (-1.0, "outside [0, inf) m/s^2"),
    (6, "write 6.0"),
    (math.inf, "not finite"),
    ("big", "expected a double"),
])
def test_a_bad_max_disturbance_is_refused_with_its_key(value: object, fragment: str) -> None:
    with pytest.raises(ConfigError) as err:
        from_mapping(NNControllerConfig, {"adaptation": {"max_disturbance": value}},
                     source="bad.yaml")
    assert "adaptation.max_disturbance" in str(err.value)
    assert fragment in str(err.value)
    with pytest.raises(ConfigError, match="max_disturbance"):  # built directly, too
        dataclasses.replace(NNControllerConfig().adaptation, max_disturbance=-1.0)


def test_gains_breaking_a_stability_condition_are_refused_with_a_max_disturbance() -> None:
    with pytest.raises(ConfigError, match="beta\\^2 < lambda_min"):
        from_mapping(NNControllerConfig, {"gains": {"beta": 2.0},
                                          "adaptation": {"max_disturbance": 6.0}})


def test_adaptation_keeps_weights_inside_the_derived_bound() -> None:
    # given: a held 1 m error on every axis, so e and W(nu) stay put and the weights grow
    c = NNAdaptiveController(config(512, 6.0))
    lim = c.config.theta_bound() + c.config.adaptation.theta_eps1
    x = VehicleState.at_rest(np.array([0.0, 0.0, -1.0]))
    r = ReferenceSample(p=np.array([-1.0, -1.0, -2.0]))
    peak = 0.0
    for _ in range(1500):
        c.step(x, r, 1.0 / 45.0)
        assert c.last.theta_norms.max() <= lim + 1e-12
        peak = max(peak, float(c.last.theta_norms.max()))
    assert peak > 0.3  # beyond the paper's B + eps1: the larger bound is what held it


def test_the_batch_flies_the_bound_max_disturbance_sets() -> None:
    # given: clelia_mass (20 % mass error, ~2.4 m/s^2 to absorb) with a bound below and one
    # above what it needs; the batch and simulate() get the same configs
    base = resolve_run(load_scenario("clelia_mass"), sim_overrides={"duration": 2.5})
    runs = []
    for d_max in (0.8, 6.0):
        params = deep_merge(base.controller_params, {"adaptation": {"max_disturbance": d_max}})
        runs.append(BatchRun(base.airframe, controller_config("nn", params), Clelia(),
                             base.sim, 3))
    # when
    batch = simulate_batch(runs)
    seq = [simulate_run(r) for r in runs]
    # then: equal to simulate(), and the small bound holds the weights at B + eps1
    for b, s in zip(batch, seq, strict=True):
        for name in ("p", "d_hat", "theta_norms"):
            np.testing.assert_allclose(getattr(b, name), getattr(s, name), rtol=0, atol=1e-9)
    small = runs[0].controller.theta_bound() + runs[0].controller.adaptation.theta_eps1
    assert batch[0].theta_norms.max() <= small + 1e-9
    assert batch[1].theta_norms.max() > small
