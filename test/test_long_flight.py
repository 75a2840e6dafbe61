"""A 600 s clelia_wind flight does not degrade and keeps its weights inside the bound."""

from __future__ import annotations

import pytest

from quadnn_core.metrics import window_mean_error
from quadnn_core.sim import ExitStatus
from quadnn_tools.cli import run_scenario


@pytest.mark.slow
def test_600s_flight_does_not_degrade_and_weights_stay_bounded() -> None:
    log, run = run_scenario("clelia_wind", "nn", seed=0, duration=600.0)
    assert log.status is ExitStatus.COMPLETED
    early = window_mean_error(log.t, log.p, log.p_d, 30.0, 90.0)
    late = window_mean_error(log.t, log.p, log.p_d, 540.0, 600.1)
    assert late <= 1.25 * early, (early, late)
    ac = run.controller_params["adaptation"]
    assert log.theta_norms.max() <= ac["theta_B"] + ac["theta_eps1"]
    assert log.psi_norm.max() <= ac["psi_B"] + ac["psi_eps1"]
