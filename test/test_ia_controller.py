"""The IA controller: the NN law with one constant neuron, i.e. integral action."""

from __future__ import annotations

import numpy as np

from quadnn_core.controllers import NNAdaptiveController
from quadnn_core.controllers.registry import make_controller
from quadnn_core.so3 import expm_so3
from quadnn_core.types import ReferenceSample, VehicleState


def state_ref(rng: np.random.Generator) -> tuple[VehicleState, ReferenceSample]:
    x = VehicleState(rng.normal(size=3), rng.normal(size=3), expm_so3(rng.normal(size=3) * 0.3),
                     rng.normal(size=3))
    return x, ReferenceSample(p=rng.normal(size=3), v=rng.normal(size=3))


def test_ia_estimate_integrates_beta_zp_plus_zv_with_leakage() -> None:
    rng = np.random.default_rng(0)
    ia = make_controller("ia", {"ia": {"k_I": 10.0, "k3": 0.01}})
    assert isinstance(ia, NNAdaptiveController) and ia.name == "ia"
    d_hat = np.zeros(3)
    dt = 1e-3
    e_prev = None
    for _ in range(50):
        x, r = state_ref(rng)
        if e_prev is not None:  # the previous sample's update, over dt (Proj = identity)
            d_hat = d_hat + dt * 10.0 * (e_prev - 0.01 * d_hat)
        e_prev = ia.bracket(x, r)[3]  # e does not depend on the estimate
        ia.step(x, r, dt)
        # the command used the estimate after integrating the previous sample's update
        np.testing.assert_allclose(ia.last.d_hat, d_hat, rtol=0, atol=1e-12)
        np.testing.assert_allclose(ia.state.theta_hat_T[:, 0], d_hat, rtol=0, atol=1e-12)


def test_ia_estimate_stays_within_its_bound() -> None:
    rng = np.random.default_rng(1)
    ia = make_controller("ia", {"ia": {"B": 1.0, "eps1": 0.1}})
    assert isinstance(ia, NNAdaptiveController)
    x = VehicleState.at_rest(np.zeros(3))
    for _ in range(2000):
        ia.step(x, ReferenceSample(p=rng.normal(size=3) * 100.0), 0.05)
        assert np.abs(ia.state.theta_hat_T).max() <= 1.1 + 1e-12


def test_ia_with_zero_estimate_commands_what_nn_off_commands() -> None:
    rng = np.random.default_rng(2)
    ia, off = make_controller("ia", {}), make_controller("nn_off", {})
    x, r = state_ref(rng)
    a, b = ia.step(x, r, 0.01), off.step(x, r, 0.01)
    assert a.T == b.T
    np.testing.assert_array_equal(a.tau, b.tau)
