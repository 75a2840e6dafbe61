"""Property tests: random, malformed and extreme inputs to the estimator, the four control laws,
the node's guarded command path and the message bridge.

What must hold (the documented contract):

- the estimator raises only ``ValueError`` (wrong array shapes); anything else is rejected or
  used with a reason code, a rejected sample changes nothing but the counts, and an accepted
  estimate is finite with ``|v| <= max_speed`` and ``|Omega| <= max_rate``;
- the laws, on any state inside a physical envelope or with NaN/inf in it, raise at most the
  documented ``ValueError`` (only the geometric law does, on its singular set; a non-finite
  yaw reference gives it a non-finite command, like any other non-finite input) and give finite
  commands on physical states; the NN and IA laws on absurd finite states (~1e300 m) or dt
  (1e300 s) give a finite command and keep their weights inside the radial guards' bounds;
- the node's guarded path (:func:`quadnn_core.guards.guarded_step`) never raises and never
  returns a NaN, inf or out-of-limit command, whatever the state and dt, and leaves the adaptive
  state untouched unless it integrated;
- the bridge converts any message field (NaN, inf, huge) without raising, round-trips finite
  values exactly, and refuses only stamps a ``builtin_interfaces/Time`` cannot hold (non-finite,
  or outside its int32 seconds) with a ``ValueError`` that says which.
"""

from __future__ import annotations

import dataclasses
import math
from functools import cache

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from msg_bridge.interfaces import CONTROLLER_NODE
from quadnn_core.config import ConfigError
from quadnn_core.controllers.base import Controller
from quadnn_core.controllers.registry import CONTROLLERS, make_controller
from quadnn_core.estimation import (
    REASONS,
    RESET_REASONS,
    EstimatorParams,
    EstimatorState,
    estimator_step,
)
from quadnn_core.failsafe import FailsafeParams
from quadnn_core.guards import OutputLimits, guard_command, guarded_step, hold_substitute
from quadnn_core.so3 import quat_to_rot
from quadnn_core.types import Command, ReferenceSample, VehicleState
from quadnn_tools.params_files import load_params_file, params_dir

try:
    from geometry_msgs.msg import PoseStamped

    from msg_bridge import messages as bridge
except ImportError:  # no ROS messages: the bridge properties are skipped
    bridge = None

needs_msgs = pytest.mark.skipif(bridge is None, reason="geometry_msgs not importable")

FAST = settings(max_examples=150, deadline=None,
                suppress_health_check=[HealthCheck.too_slow])
LIMITS = OutputLimits()
NONFINITE = st.sampled_from([math.nan, math.inf, -math.inf])
ANY = st.floats(width=64)  # NaN, +-inf, subnormals and +-1.8e308 included
HUGE = st.one_of(st.floats(1e150, 1e308), st.floats(-1e308, -1e150))


def vec(elem: st.SearchStrategy[float], n: int = 3) -> st.SearchStrategy[np.ndarray]:
    return st.lists(elem, min_size=n, max_size=n).map(lambda xs: np.array(xs, dtype=float))


def unit_quat() -> st.SearchStrategy[np.ndarray]:
    return vec(st.floats(-1.0, 1.0), 4).filter(lambda q: float(q @ q) > 1e-6).map(
        lambda q: q / math.sqrt(float(q @ q)))


@cache
def controller(kind: str) -> Controller:
    """One law per kind on the shipped gains (reset before each use)."""
    block = load_params_file(params_dir() / "controller.yaml", CONTROLLER_NODE)
    return make_controller(kind, block, source="controller.yaml")


def fresh(kind: str) -> Controller:
    ctrl = controller(kind)
    ctrl.reset()
    return ctrl


# -- estimator --------------------------------------------------------------------------------
@st.composite
def pose_stream(draw: st.DrawFn) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """Mostly plausible 100 Hz poses, with every kind of bad sample mixed in."""
    n = draw(st.integers(1, 25))
    t = draw(st.floats(-1e6, 1e6))
    p = draw(vec(st.floats(-10.0, 10.0)))
    out = []
    for _ in range(n):
        kind = draw(st.sampled_from(["good", "good", "good", "dt", "p", "q", "nonfinite"]))
        dt, p_k, q_k = 0.01, p + draw(vec(st.floats(-0.05, 0.05))), draw(unit_quat())
        if kind == "dt":
            dt = draw(st.one_of(st.floats(-1.0, 1.0), st.sampled_from([0.0, 5e-5, 1e9]),
                                NONFINITE))
        elif kind == "p":
            p_k = draw(vec(st.one_of(st.floats(-1e3, 1e3), HUGE)))
        elif kind == "q":
            q_k = draw(st.one_of(st.just(q_k * draw(st.floats(0.0, 3.0))), vec(ANY, 4)))
        elif kind == "nonfinite":
            p_k = draw(vec(st.one_of(st.floats(-10.0, 10.0), NONFINITE)))
        t = t + dt
        if math.isfinite(t) and all(np.isfinite(p_k)):
            p = p_k
        out.append((t, p_k, q_k))
        if not math.isfinite(t):
            t = draw(st.floats(-1e6, 1e6))
    return out


@FAST
@given(pose_stream())
def test_estimator_rejects_or_uses_any_stream_and_keeps_a_physical_estimate(
        stream: list[tuple[float, np.ndarray, np.ndarray]]) -> None:
    params = EstimatorParams()
    state = EstimatorState()
    for k, (stamp, p, q) in enumerate(stream, 1):
        new, res = estimator_step(params, state, stamp, p, q)
        if res.reason is not None:
            assert res.reason in REASONS and new.counts[res.reason] == state.counts[res.reason] + 1
        if not res.accepted:  # a rejected sample changes the counts only
            assert res.reason is not None and res.reason not in RESET_REASONS and res.detail
            assert dataclasses.replace(new, counts=state.counts) == state
        else:
            x = res.state
            assert x is not None and new.stamp == stamp
            for a in (x.p, x.v, x.R, x.Omega):
                assert np.isfinite(a).all()
            assert np.allclose(x.R.T @ x.R, np.eye(3), atol=1e-9)
            if res.velocity_valid:
                assert np.linalg.norm(x.v) <= params.max_speed * (1 + 1e-9)
                assert np.linalg.norm(x.Omega) <= params.max_rate * (1 + 1e-9)
            else:
                assert not x.v.any() and not x.Omega.any()
        rejected = sum(v for r, v in new.counts.items() if r not in RESET_REASONS)
        assert new.n_accepted + rejected == k
        state = new


@FAST
@given(st.integers(0, 6).filter(lambda n: n != 3), st.integers(0, 6).filter(lambda n: n != 4))
def test_estimator_refuses_wrong_shapes_with_a_value_error(n_p: int, n_q: int) -> None:
    with pytest.raises(ValueError, match="expected p"):
        estimator_step(EstimatorParams(), EstimatorState(), 0.0, np.zeros(n_p), np.ones(n_q))


def test_estimator_params_out_of_range_are_config_errors() -> None:
    with pytest.raises(ConfigError, match="min_dt"):
        EstimatorParams(min_dt=0.2, max_dt=0.1)


# -- the laws ---------------------------------------------------------------------------------
PHYSICAL = st.floats(-1e3, 1e3)
WEIRD = st.one_of(st.floats(-1e6, 1e6), NONFINITE)


@st.composite
def sample(draw: st.DrawFn, elem: st.SearchStrategy[float]) -> tuple[VehicleState,
                                                                      ReferenceSample]:
    R = quat_to_rot(draw(unit_quat())) if draw(st.booleans()) else draw(vec(elem, 9)).reshape(
        3, 3)
    x = VehicleState(draw(vec(elem)), draw(vec(elem)), R, draw(vec(elem)))
    ref = ReferenceSample(draw(vec(elem)), draw(vec(elem)), draw(vec(elem)), draw(vec(elem)),
                          draw(vec(elem)), yaw=draw(elem), yaw_rate=draw(elem),
                          yaw_acc=draw(elem))
    return x, ref


@FAST
@given(st.sampled_from(CONTROLLERS), sample(PHYSICAL), st.sampled_from([0.0, 1e-9, 0.022, 0.5]))
def test_every_law_gives_a_finite_command_on_physical_states(
        kind: str, xr: tuple[VehicleState, ReferenceSample], dt: float) -> None:
    x, ref = xr
    ctrl = fresh(kind)
    x = dataclasses.replace(x, R=quat_to_rot(np.array([0.1, -0.2, 0.3, 0.9]) / math.sqrt(0.95)))
    try:
        for _ in range(3):
            cmd = ctrl.step(x, ref, dt)
    except ValueError as exc:  # documented: Lee's singular set
        assert kind == "gnn" and "singular" in str(exc)
        return
    assert math.isfinite(cmd.T) and np.isfinite(cmd.tau).all()


@FAST
@given(st.sampled_from(CONTROLLERS), sample(WEIRD),
       st.one_of(st.sampled_from([0.0, 0.022, 1.0]), NONFINITE))
def test_every_law_raises_at_most_the_documented_error_on_nonfinite_states(
        kind: str, xr: tuple[VehicleState, ReferenceSample], dt: float) -> None:
    ctrl = fresh(kind)
    try:
        with np.errstate(all="ignore"):
            ctrl.step(*xr, dt)
    except ValueError as exc:  # the documented one: the geometric law's singular set
        assert kind == "gnn" and ("singular" in str(exc) or "near-zero" in str(exc))


@pytest.mark.parametrize("yaw", [math.inf, -math.inf, math.nan])
def test_a_nonfinite_yaw_reference_gives_the_geometric_law_a_nonfinite_command_not_an_error(
        yaw: float) -> None:
    # given a hovering vehicle and a reference whose heading is not a number
    x = VehicleState.at_rest(np.array([0.0, 0.0, -1.0]))
    ref = ReferenceSample(np.array([0.0, 0.0, -1.0]), yaw=yaw)
    # when the raw law steps: a non-finite torque, no exception
    with np.errstate(all="ignore"):
        cmd = fresh("gnn").step(x, ref, 0.02)
    assert not np.isfinite(cmd.tau).all()
    # and the guarded path replaces it by the failsafe's descent
    substitute, name = hold_substitute(FailsafeParams(), 2.4)
    step = guarded_step(fresh("gnn"), x, ref, 0.02, LIMITS, adapt=True, substitute=substitute,
                        substitute_name=name)
    assert step.guarded.substituted == "hold" and not step.kept
    assert step.guarded.command.T == pytest.approx(0.97 * 2.4)


def test_the_nn_yaw_hold_on_an_infinite_yaw_reference_gives_a_nonfinite_command() -> None:
    ctrl = make_controller("nn", {"gains": {"yaw_hold": True}})
    cmd = ctrl.step(VehicleState.at_rest(np.array([0.0, 0.0, -1.0])),
                    ReferenceSample(np.array([0.0, 0.0, -1.0]), yaw=math.inf), 0.02)
    assert math.isfinite(cmd.T) and not math.isfinite(float(cmd.tau[2]))


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(CONTROLLERS), sample(st.one_of(st.floats(-10.0, 10.0), ANY, HUGE)),
       st.one_of(st.floats(0.0, 0.5), st.sampled_from([1e-300, 1e3, 1e300]), NONFINITE),
       st.booleans(), st.one_of(st.floats(0.0, 3.0), NONFINITE))
def test_the_guarded_path_never_raises_and_never_returns_a_nonfinite_command(
        kind: str, xr: tuple[VehicleState, ReferenceSample], dt: float, adapt: bool,
        hover: float) -> None:
    ctrl = fresh(kind)
    x0 = VehicleState.at_rest(np.array([0.2, 0.0, -1.0]))  # off the reference: an update
    for _ in range(2):
        ctrl.step(x0, ReferenceSample(np.array([0.0, 0.0, -1.0])), 0.02)
    substitute, name = hold_substitute(FailsafeParams(), hover)
    step = guarded_step(ctrl, *xr, dt, LIMITS, adapt=adapt, substitute=substitute,
                        substitute_name=name)
    cmd = step.guarded.command
    assert math.isfinite(cmd.T) and 0.0 <= cmd.T <= LIMITS.thrust_max
    assert np.isfinite(cmd.tau).all()
    assert (np.abs(cmd.tau) <= np.array(LIMITS.torque_max)).all()
    if step.guarded.nonfinite:
        assert step.guarded.substituted in ("hold", "zero")
    after = ctrl.snapshot()
    if step.kept:
        assert adapt and not step.guarded.clamped and not step.guarded.nonfinite
    else:
        assert after.pending is None
    weights = [v for v in vars(after).values() if isinstance(v, np.ndarray)]
    assert all(np.isfinite(w).all() for w in weights)


@pytest.mark.parametrize("kind", ["nn", "ia"])
@pytest.mark.parametrize(("p_x", "dt"), [(1e300, 0.02), (-1e300, 0.02), (1.0, 1e300),
                                         (1e300, 1e300)],
                         ids=["huge_p", "huge_negative_p", "huge_dt", "huge_p_and_dt"])
def test_the_raw_nn_law_on_absurd_inputs_gives_finite_commands_and_bounded_weights(
        kind: str, p_x: float, dt: float) -> None:
    ctrl = fresh(kind)
    ac = ctrl.config.adaptation  # type: ignore[attr-defined]
    x = VehicleState.at_rest(np.array([p_x, 0.0, -1.0]))
    ref = ReferenceSample(np.array([0.0, 0.0, -1.0]))
    for _ in range(3):  # the later steps use the weights the absurd step produced
        with np.errstate(all="ignore"):  # the RBF of a 1e300 m input underflows to 0
            cmd = ctrl.step(x, ref, dt)
        assert math.isfinite(cmd.T) and np.isfinite(cmd.tau).all()
        st_ = ctrl.snapshot()
        assert np.isfinite(st_.theta_hat_T).all() and np.isfinite(st_.psi_hat).all()
        # the radial guards' spheres (module docstring of nn_adaptive)
        assert (np.linalg.norm(st_.theta_hat_T, axis=1)
                <= (ac.theta_B + ac.theta_eps1) * (1 + 1e-12)).all()
        assert np.linalg.norm(st_.psi_hat) <= (ac.psi_B + ac.psi_eps1) * (1 + 1e-12)


# -- the output guard -------------------------------------------------------------------------
@settings(max_examples=400, deadline=None)
@given(ANY, vec(ANY), st.one_of(st.none(), st.tuples(ANY, vec(ANY))),
       st.floats(1e-3, 100.0), vec(st.floats(1e-4, 10.0)))
def test_the_guard_always_returns_a_finite_command_within_the_limits(
        T: float, tau: np.ndarray, sub: tuple[float, np.ndarray] | None, t_max: float,
        tau_max: np.ndarray) -> None:
    limits = OutputLimits(thrust_max=t_max, torque_max=tuple(float(x) for x in tau_max))
    substitute = None if sub is None else Command(*sub)
    g = guard_command(Command(T, tau), limits, substitute, "hold")
    c = g.command
    assert math.isfinite(c.T) and 0.0 <= c.T <= t_max
    assert np.isfinite(c.tau).all() and (np.abs(c.tau) <= tau_max).all()
    finite = math.isfinite(T) and np.isfinite(tau).all()
    assert bool(g.nonfinite) is not finite
    if finite and 0.0 <= T <= t_max and (np.abs(tau) <= tau_max).all():
        assert not g.clamped and c.T == T and np.array_equal(c.tau, tau)


# -- the bridge -------------------------------------------------------------------------------
@needs_msgs
@FAST
@given(st.integers(-(2**31), 2**31 - 1), st.integers(0, 10**9 - 1), vec(ANY), vec(ANY, 4),
       st.booleans())
def test_pose_from_msg_converts_any_field_without_raising(
        sec: int, nsec: int, p: np.ndarray, q: np.ndarray, ned: bool) -> None:
    msg = PoseStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
    o, pos = msg.pose.orientation, msg.pose.position
    pos.x, pos.y, pos.z = (float(c) for c in p)
    o.x, o.y, o.z, o.w = (float(c) for c in q)
    stamp, p_c, q_c = bridge.pose_from_msg(msg, ned=ned)
    assert math.isfinite(stamp) and p_c.shape == (3,) and q_c.shape == (4,)
    s = np.array([1.0, 1.0, 1.0]) if ned else np.array([1.0, -1.0, -1.0])
    assert np.array_equal(p_c, s * p, equal_nan=True)
    assert np.array_equal(q_c, np.concatenate((s, [1.0])) * q, equal_nan=True)
    # and the estimator takes whatever came out (rejecting or using it)
    estimator_step(EstimatorParams(), EstimatorState(), stamp, p_c, q_c)


@needs_msgs
@FAST
@given(st.floats(-1e9, 1e9), vec(st.floats(-1e6, 1e6)), unit_quat(), st.floats(-1e3, 1e3),
       vec(st.floats(-10.0, 10.0)))
def test_finite_poses_wrenches_and_vectors_round_trip(
        t: float, p: np.ndarray, q: np.ndarray, T: float, tau: np.ndarray) -> None:
    R = quat_to_rot(q)
    stamp, p2, q2 = bridge.pose_from_msg(bridge.pose_to_msg(t, p, R))
    assert abs(stamp - t) <= 1e-9 * max(1.0, abs(t)) + 1e-9
    assert np.array_equal(p2, p) and np.allclose(quat_to_rot(q2), R, atol=1e-9)
    _, cmd = bridge.wrench_from_msg(bridge.wrench_to_msg(t, Command(T, tau)))
    assert cmd.T == T and np.array_equal(cmd.tau, tau)
    for body in (False, True):
        _, v = bridge.vector_from_msg(bridge.vector_to_msg(t, tau, body=body), body=body)
        assert np.array_equal(v, tau)


@needs_msgs
@FAST
@given(ANY, vec(ANY))
def test_nonfinite_commands_convert_and_only_unrepresentable_stamps_are_refused(
        x: float, tau: np.ndarray) -> None:
    msg = bridge.wrench_to_msg(0.0, Command(x, tau))  # the bridge converts; the guard decides
    assert np.array_equal([msg.wrench.force.z], [x], equal_nan=True)
    if not math.isfinite(x):
        with pytest.raises(ValueError, match="not finite"):
            bridge.time_msg(x)
    elif -(2.0**31) <= x < 2.0**31 - 1.0:  # Time.sec is an int32
        assert bridge.time_of(bridge.time_msg(x)) == pytest.approx(x, rel=1e-12, abs=1e-9)
    elif abs(x) > 2.0**31 + 1.0:
        with pytest.raises(ValueError, match="outside the range"):
            bridge.time_msg(x)


@needs_msgs
@pytest.mark.parametrize("t", [1e300, -1e300, 1.7976931348623157e308, 1e15, 2.0**31,
                               -(2.0**31) - 1.0])
def test_time_msg_of_an_absurd_finite_stamp_is_a_clear_value_error(t: float) -> None:
    with pytest.raises(ValueError) as err:
        bridge.time_msg(t)
    # names the value and the representable range
    assert repr(t) in str(err.value) and "[-2147483648, 2147483648) s" in str(err.value)
