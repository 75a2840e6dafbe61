"""Output guards (quadnn_core.guards): clamping, saturation flags, the non-finite substitute and
the guarded law step (anti-windup)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from quadnn_core.config import ConfigError, from_mapping
from quadnn_core.controllers.registry import make_controller
from quadnn_core.failsafe import FailsafeParams
from quadnn_core.guards import (
    THRUST_MAX_DEFAULT,
    TORQUE_MAX_DEFAULT,
    OutputLimits,
    first_nonfinite,
    guard_command,
    guarded_step,
    hold_substitute,
)
from quadnn_core.types import Command, ReferenceSample, VehicleState

LIMITS = OutputLimits()


def test_default_limits_are_those_of_the_x_layout() -> None:
    # 4 rotors of 1.363 N; roll/pitch arm 0.1 / sqrt(2) m on two rotors; yaw k_m = 0.016 m
    t_i = 2.25 * 0.247 * 9.81 / 4.0
    assert THRUST_MAX_DEFAULT == pytest.approx(4 * 1.363, abs=1e-3)
    assert TORQUE_MAX_DEFAULT[0] == pytest.approx(2 * 0.1 / math.sqrt(2.0) * t_i)
    assert TORQUE_MAX_DEFAULT[0] == pytest.approx(0.193, abs=5e-4)
    assert TORQUE_MAX_DEFAULT[1] == TORQUE_MAX_DEFAULT[0]
    assert TORQUE_MAX_DEFAULT[2] == pytest.approx(2 * 0.016 * t_i)
    assert TORQUE_MAX_DEFAULT[2] == pytest.approx(0.0436, abs=1e-4)


def test_a_command_inside_the_limits_passes_unchanged() -> None:
    cmd = Command(2.4, np.array([0.01, -0.02, 0.003]))
    g = guard_command(cmd, LIMITS)
    assert g.command.T == 2.4 and np.array_equal(g.command.tau, cmd.tau)
    assert not g.clamped and g.nonfinite == "" and g.substituted == ""


@pytest.mark.parametrize(
    ("T", "tau", "T_out", "tau_out", "flags"),
    [
        (-1.0, (0.0, 0.0, 0.0), 0.0, (0.0, 0.0, 0.0), (True, False, False, False)),
        (9.0, (0.0, 0.0, 0.0), THRUST_MAX_DEFAULT, (0.0, 0.0, 0.0), (True, False, False, False)),
        (2.0, (1.0, -1.0, 0.01), 2.0, (TORQUE_MAX_DEFAULT[0], -TORQUE_MAX_DEFAULT[1], 0.01),
         (False, True, True, False)),
        (2.0, (0.0, 0.0, -5.0), 2.0, (0.0, 0.0, -TORQUE_MAX_DEFAULT[2]),
         (False, False, False, True)),
        (1e308, (-1e308, 1e308, 1e308), THRUST_MAX_DEFAULT,
         (-TORQUE_MAX_DEFAULT[0], TORQUE_MAX_DEFAULT[1], TORQUE_MAX_DEFAULT[2]),
         (True, True, True, True)),
    ],
    ids=["negative_thrust", "thrust_above_max", "roll_pitch", "yaw", "huge"],
)
def test_out_of_range_components_are_clamped_and_flagged(
        T: float, tau: tuple[float, ...], T_out: float, tau_out: tuple[float, ...],
        flags: tuple[bool, ...]) -> None:
    g = guard_command(Command(T, np.array(tau)), LIMITS)
    assert g.command.T == T_out
    assert g.command.tau.tolist() == list(tau_out)
    assert (g.thrust_clamped, *g.torque_clamped) == flags
    assert g.clamped and g.nonfinite == ""


@pytest.mark.parametrize(
    ("T", "tau", "what"),
    [(math.nan, (0.0, 0.0, 0.0), "T = nan"), (math.inf, (0.0, 0.0, 0.0), "T = inf"),
     (2.0, (0.0, -math.inf, 0.0), "tau[1] = -inf"), (2.0, (0.0, 0.0, math.nan), "tau[2] = nan")],
)
def test_a_nonfinite_command_is_replaced_by_the_clamped_substitute(
        T: float, tau: tuple[float, ...], what: str) -> None:
    cmd = Command(T, np.array(tau))
    assert first_nonfinite(cmd) == what
    sub = Command(9.0, np.array([0.0, 0.0, 0.0]))  # above thrust_max: clamped as well
    g = guard_command(cmd, LIMITS, sub, "hold")
    assert g.nonfinite == what and g.substituted == "hold"
    assert g.command.T == THRUST_MAX_DEFAULT and not g.clamped  # a substitute is not saturation


def test_a_nonfinite_substitute_or_none_gives_zero() -> None:
    bad = Command(math.nan, np.zeros(3))
    for sub in (None, Command(math.inf, np.zeros(3))):
        g = guard_command(bad, LIMITS, sub, "hold")
        assert g.substituted == "zero" and g.command.T == 0.0
        assert g.command.tau.tolist() == [0.0, 0.0, 0.0]


def test_a_torque_of_the_wrong_shape_is_a_value_error() -> None:
    with pytest.raises(ValueError, match=r"\(3,\) torque"):
        guard_command(Command(1.0, np.zeros(4)), LIMITS)


def test_hold_substitute_is_the_failsafe_descent_or_zero() -> None:
    p = FailsafeParams(descent_fraction=0.1)
    cmd, name = hold_substitute(p, 2.0)
    assert name == "hold" and cmd.T == pytest.approx(1.8) and not cmd.tau.any()
    for unknown in (math.nan, math.inf, -1.0):
        cmd, name = hold_substitute(p, unknown)
        assert name == "zero" and cmd.T == 0.0


def test_limits_are_validated_like_every_parameter_set() -> None:
    assert from_mapping(OutputLimits, {"thrust_max": 4.0}).thrust_max == 4.0
    with pytest.raises(ConfigError, match=r"torque_max\[2\]"):
        from_mapping(OutputLimits, {"torque_max": [0.1, 0.1, 0.0]})
    with pytest.raises(ConfigError, match="thrust_max"):
        from_mapping(OutputLimits, {"thrust_max": -1.0})


class _Raising:
    """A law that fails the way nn_adaptive does on absurd inputs."""

    name = "raising"

    def __init__(self) -> None:
        self.pending: int | None = 1  # an update left by an earlier sample
        self.discarded = 0

    def step(self, state: object, reference: object, dt: float | None) -> Command:
        self.pending = None  # integrated (or dropped) before the command is computed
        raise OverflowError("(34, 'Numerical result out of range')")

    def discard_pending(self) -> None:
        self.pending = None
        self.discarded += 1


def _nn_held_off_the_reference() -> tuple[Any, VehicleState, ReferenceSample]:
    ctrl = make_controller("nn", {})
    x = VehicleState.at_rest(np.array([0.3, 0.0, -1.0]))  # 0.3 m off: the weights would move
    return ctrl, x, ReferenceSample(np.array([0.0, 0.0, -1.0]))


def test_an_unclamped_step_keeps_its_update_and_the_next_one_integrates_it() -> None:
    ctrl, x, ref = _nn_held_off_the_reference()
    step = guarded_step(ctrl, x, ref, None, LIMITS)
    assert step.kept and not step.guarded.clamped
    assert not ctrl.state.theta_hat_T.any() and ctrl.state.pending is not None
    guarded_step(ctrl, x, ref, 0.02, LIMITS)
    assert np.abs(ctrl.state.theta_hat_T).max() > 0.0


def test_a_clamped_step_does_not_wind_up_and_reports_the_kept_state() -> None:
    ctrl, x, ref = _nn_held_off_the_reference()
    low = OutputLimits(thrust_max=2.0)  # below m g = 2.42 N: every step saturates
    for _ in range(5):
        step = guarded_step(ctrl, x, ref, 0.02, low)
        assert step.guarded.clamped and not step.kept and step.guarded.command.T == 2.0
        assert ctrl.state.pending is None
    assert not ctrl.state.theta_hat_T.any() and not ctrl.state.psi_hat.any()
    assert ctrl.diagnostics().weight_norms.tolist() == [0.0, 0.0, 0.0]


def test_frozen_adaptation_evaluates_the_law_without_keeping_its_update() -> None:
    ctrl, x, ref = _nn_held_off_the_reference()
    for _ in range(3):
        step = guarded_step(ctrl, x, ref, 0.02, LIMITS, adapt=False)
        assert not step.kept and step.guarded.command.T > 0.0
    assert not ctrl.state.theta_hat_T.any()


def test_a_law_that_raises_is_substituted_and_keeps_no_update() -> None:
    law = _Raising()
    sub = Command(2.3, np.zeros(3))
    step = guarded_step(law, VehicleState.at_rest(np.zeros(3)),  # type: ignore[arg-type]
                        ReferenceSample(np.zeros(3)), 0.02, LIMITS, substitute=sub,
                        substitute_name="hold")
    g = step.guarded
    assert not step.kept and law.pending is None and law.discarded == 1
    assert g.substituted == "hold" and g.command.T == 2.3
    assert g.nonfinite.startswith("the law raised OverflowError")
