"""The model-based estimator (estimator.kind: kalman): closed forms of the filter, the gate it
shares with the finite differences, and the latency/jitter case it exists for."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from quadnn_core.airframe import Airframe
from quadnn_core.controllers.registry import make_controller
from quadnn_core.estimation import EstimatorParams, PoseEstimator
from quadnn_core.faults import FaultSchedule
from quadnn_core.kalman import KalmanEstimator, KalmanModel
from quadnn_core.sim.simulate import simulate
from quadnn_core.so3 import rot_to_quat
from quadnn_core.trajectories import make_trajectory
from quadnn_core.types import Command
from quadnn_tools.params_files import load_scenario, resolve_run

M, G = 0.247, 9.81
MODEL = KalmanModel(M, G, (7e-4, 7e-4, 1.3e-3), (0.098, 0.0952, 0.0))
Q_LEVEL = rot_to_quat(np.eye(3))
HOVER = Command(M * G, np.zeros(3))


def kalman(**over: object) -> KalmanEstimator:
    return KalmanEstimator(EstimatorParams(kind="kalman", **over), MODEL)  # type: ignore[arg-type]


def fly(est: KalmanEstimator | PoseEstimator, p_of, seconds: float, rng=None, *,
        sigma: float = 0.0, cmd: Command = HOVER, rate: float = 100.0) -> list[float]:
    """Feed poses p_of(t) (+ noise) at ``rate`` and the command at each frame; frame times."""
    ts = list(np.arange(0.0, seconds, 1.0 / rate))
    for t in ts:
        noise = 0.0 if rng is None else rng.normal(0.0, sigma, 3)
        assert est.update(t, p_of(t) + noise, Q_LEVEL).accepted
        if isinstance(est, KalmanEstimator):
            est.observe_command(t, cmd)
    return ts


def test_constant_velocity_is_tracked_and_predicted_to_the_tick_exactly() -> None:
    v = np.array([0.5, -0.2, 0.1])
    est = kalman()
    ts = fly(est, lambda t: v * t, 3.0)
    s = est.estimate(ts[-1])
    assert s is not None
    assert np.allclose(s.v, v, atol=1e-4)
    # 25 ms after the newest pose (a tick between frames, or the mocap's latency)
    ahead = est.estimate(ts[-1] + 0.025)
    assert ahead is not None
    assert np.allclose(ahead.p, v * (ts[-1] + 0.025), atol=1e-5)


def test_noisy_poses_give_a_smoother_velocity_than_the_differences() -> None:
    rng_a, rng_b = np.random.default_rng(1), np.random.default_rng(1)
    v = np.array([1.0, 0.0, 0.0])
    kf, fd = kalman(), PoseEstimator(EstimatorParams())
    errs: dict[str, list[float]] = {"kf": [], "fd": []}
    for name, est, rng in (("kf", kf, rng_a), ("fd", fd, rng_b)):
        for t in np.arange(0.0, 5.0, 0.01):
            est.update(t, v * t + rng.normal(0.0, 2e-4, 3), Q_LEVEL)
            if name == "kf":
                kf.observe_command(t, HOVER)
            s = est.estimate(t)
            if t > 1.0 and s is not None:
                errs[name].append(float(np.linalg.norm(s.v - v)))
    rms = {k: float(np.sqrt(np.mean(np.square(e)))) for k, e in errs.items()}
    # differences: sqrt(2) 0.2 mm / 10 ms per axis, 0.049 m/s in norm
    assert rms["fd"] == pytest.approx(0.049, rel=0.15)
    assert rms["kf"] < 0.5 * rms["fd"]
    # and no better than the filter claims: its velocity variance (per axis) bounds the error
    # (the model's process noise exceeds this motion's, none)
    assert rms["kf"] / np.sqrt(3.0) <= 1.2 * np.sqrt(kf._P[1, 1])


def test_an_unmodelled_force_is_learnt_as_the_disturbance() -> None:
    # the rotors give 10 % more than commanded: the vehicle climbs at 0.1 g while the command
    # says hover; the filter's disturbance converges to -0.981 m/s^2 (NED z) and v follows
    a = np.array([0.0, 0.0, -0.1 * G])
    est = kalman()
    ts = fly(est, lambda t: 0.5 * a * t * t, 4.0)
    assert np.allclose(est._x[2], a, atol=0.02)
    s = est.estimate(ts[-1])
    assert s is not None and np.allclose(s.v, a * ts[-1], atol=0.01)


def test_an_outlier_is_rejected_by_the_shared_gate_and_moves_nothing() -> None:
    est = kalman()
    fly(est, lambda t: np.zeros(3), 1.0)
    before = est.estimate(1.0)
    r = est.update(1.0, np.array([5.0, 0.0, 0.0]), Q_LEVEL)
    assert not r.accepted and r.reason == "outlier_position"
    after = est.estimate(1.0)
    assert before is not None and after is not None
    assert np.array_equal(before.p, after.p) and np.array_equal(before.v, after.v)
    assert est.counts["outlier_position"] == 1


def test_stamps_latency_late_are_moved_back_to_the_capture_time() -> None:
    v = np.array([1.0, 0.0, 0.0])
    lat = 0.02
    est = kalman(latency=lat)
    # a driver stamping on arrival: the pose stamped s was where the vehicle was at s - lat
    for s in np.arange(0.0, 2.0, 0.01):
        est.update(s, v * (s - lat), Q_LEVEL)
        est.observe_command(s, HOVER)
    now = est.estimate(2.0)
    assert now is not None and now.p[0] == pytest.approx(2.0, abs=1e-4)


def test_nonfinite_commands_are_ignored() -> None:
    est = kalman()
    est.observe_command(0.0, Command(float("nan"), np.zeros(3)))
    assert not est._sent


def clelia_mass_latency_jitter(estimator: dict[str, object]) -> float:
    """Mean error (m) over t >= 20 s of a 40 s clelia_mass flight with 20 ms latency and 3 ms
    stamp jitter (the README's fault table row)."""
    sc = load_scenario("clelia_mass")
    run = resolve_run(sc, sim_overrides={"duration": 40.0})
    cfg = dataclasses.replace(run.sim, estimator=dataclasses.replace(run.sim.estimator,
                                                                     **estimator))
    ctrl = make_controller("nn", run.controller_params, source=run.controller_source)
    spec = dict(sc.trajectory)
    traj = make_trajectory(str(spec.pop("type")), spec)
    log = simulate(Airframe(run.airframe), ctrl, traj, cfg, np.random.default_rng(0),
                   faults=FaultSchedule.parse(["latency:0.02", "jitter:0.003"]))
    w = log.t >= 20.0
    return float(np.linalg.norm(log.p[w] - log.p_d[w], axis=1).mean())


@pytest.mark.slow
def test_the_filter_tracks_under_latency_and_jitter_where_the_differences_do_not() -> None:
    fd = clelia_mass_latency_jitter({})
    kf = clelia_mass_latency_jitter({"kind": "kalman", "stamp_jitter": 0.003})
    assert kf < 0.03  # m: the bound for this case
    assert kf < 0.5 * fd
