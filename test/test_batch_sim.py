"""simulate_batch() equals simulate() run for run (issue 6, item 1): on the paper's ideal
simulation path and on the experimental path (45 Hz commands, 100 Hz mocap and finite
differences, flight-board rate loop, mass error)."""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from typing import Any

import numpy as np
import pytest

from quadnn_core.airframe import Airframe, AirframeParams
from quadnn_core.config import ConfigError, from_mapping
from quadnn_core.controllers.nn_adaptive import NNAdaptiveController
from quadnn_core.controllers.registry import gnn_config, make_controller
from quadnn_core.estimation import EstimatorParams
from quadnn_core.failsafe import FailsafeParams
from quadnn_core.faults import FaultSchedule
from quadnn_core.kalman import KalmanConstants, KalmanModel, KalmanState, SentCommands, advance
from quadnn_core.ops import ROWS, rows_of
from quadnn_core.sim import ExitStatus, SimConfig, SimLog, simulate
from quadnn_core.sim.batch import RERUN_KEY, BatchRun, simulate_batch, simulate_run
from quadnn_core.sim.batch_kalman import CommandRows
from quadnn_core.so3 import expm_so3
from quadnn_core.trajectories import Clelia, DescendClimb, Figure8, Hover, Trajectory
from quadnn_tools.params_files import RunConfig, deep_merge, load_scenario, resolve_run

TOL = 1e-9
# The logged states of the issue; every other array of the SimLog is compared too.
STATES = ("p", "v", "R", "Omega", "T", "tau", "d_hat")
ARRAYS = tuple(f.name for f in dataclasses.fields(SimLog)
               if f.name not in ("status", "message", "controller", "meta"))



@functools.cache
def scenario(name: str) -> RunConfig:
    """``clelia_wind``: Fig. 3's ideal path (1 kHz controller, true state, wind).
    ``clelia_mass``: the experimental path (45 Hz, mocap, board, 20 % mass error)."""
    return resolve_run(load_scenario(name))


@dataclasses.dataclass
class Case:
    """One run, built once for both simulators from the same configs."""

    kind: str = "nn"
    ctrl: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    air: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    sim: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    traj: Trajectory = dataclasses.field(default_factory=Clelia)
    seed: int = 0
    as_generator: bool = False
    base: str = "clelia_wind"
    mocap: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    faults: tuple[str, ...] = ()
    estimator: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def airframe(self) -> AirframeParams:
        base = scenario(self.base).airframe
        if not self.air:
            return base
        return from_mapping(AirframeParams, deep_merge(dataclasses.asdict(base), self.air))

    def sim_config(self) -> SimConfig:
        sim = scenario(self.base).sim
        if self.mocap:
            sim = dataclasses.replace(sim, mocap=dataclasses.replace(sim.mocap, **self.mocap))
        if self.estimator:
            sim = dataclasses.replace(sim, estimator=dataclasses.replace(sim.estimator,
                                                                         **self.estimator))
        return dataclasses.replace(sim, **self.sim)

    def controller(self) -> NNAdaptiveController:
        params = deep_merge(scenario(self.base).controller_params, self.ctrl)
        ctl = make_controller(self.kind, params)
        assert isinstance(ctl, NNAdaptiveController)
        return ctl

    def batch_run(self) -> BatchRun:
        rng: np.random.Generator | int = (
            np.random.default_rng(self.seed) if self.as_generator else self.seed)
        return BatchRun(self.airframe(), self.controller().config, self.traj,
                        self.sim_config(), rng, kind=self.kind,
                        faults=FaultSchedule.parse(list(self.faults)))

    def sequential(self) -> SimLog:
        return simulate(Airframe(self.airframe()), self.controller(), self.traj,
                        self.sim_config(), np.random.default_rng(self.seed),
                        faults=FaultSchedule.parse(list(self.faults)))


def assert_same(seq: SimLog, bat: SimLog, label: str) -> None:
    assert bat.status is seq.status, label
    assert bat.message == seq.message, label
    assert bat.controller == seq.controller, label
    skip = (RERUN_KEY, "floor_contacts")
    assert ({k: v for k, v in bat.meta.items() if k not in skip}
            == {k: v for k, v in seq.meta.items() if k not in skip}), label
    # the same touchdowns: the same integrator steps, the speeds within TOL
    c_seq, c_bat = seq.meta["floor_contacts"], bat.meta["floor_contacts"]
    assert [t for t, _ in c_bat] == [t for t, _ in c_seq], label
    np.testing.assert_allclose([v for _, v in c_bat], [v for _, v in c_seq], rtol=0, atol=TOL,
                               err_msg=label)
    assert len(bat.t) == len(seq.t), label
    assert set(STATES) <= set(ARRAYS)
    for name in ARRAYS:
        a, b = getattr(seq, name), getattr(bat, name)
        assert a.shape == b.shape and a.dtype == b.dtype, (label, name)
        if a.dtype.kind == "f":
            err = float(np.max(np.abs(a - b), initial=0.0))
            assert err <= TOL, f"{label}: {name} differs by {err:.3g}"
        else:  # saturated, mode
            np.testing.assert_array_equal(b, a, err_msg=f"{label}: {name}")


def run_and_compare(cases: list[Case]) -> list[SimLog]:
    logs = simulate_batch([c.batch_run() for c in cases])
    assert len(logs) == len(cases)
    for i, (c, bat) in enumerate(zip(cases, logs, strict=True)):
        assert_same(c.sequential(), bat, f"case {i} ({c.kind}, seed {c.seed})")
        if RERUN_KEY not in bat.meta:  # flown by the batch: NOMINAL throughout
            assert not bat.mode.any()
    return logs


def test_mixed_batch_equals_sequential_runs_over_5_s() -> None:
    """Different seeds, h_p/h_v, n, nn/nn_off/ia and wind on/off in one batch, 5 s each (5,000
    steps of each: equality to 1e-9 at every logged step does not need more; the README's 60 s
    comparison is bench/bench_batch.py's)."""
    sim = {"duration": 5.0}
    cases = [
        Case("nn", sim=sim, seed=0),
        Case("nn", ctrl={"network": {"h_p": 1.0, "h_v": 0.5}}, sim=sim, seed=1),
        Case("nn", ctrl={"network": {"h_p": 4.5, "h_v": 3.0, "n": 256, "sigma": 5.0}}, sim=sim,
             seed=2),
        Case("nn_off", air={"wind": {"enabled": False}}, sim=sim, seed=3),
        Case("ia", sim=sim, seed=4),
    ]
    logs = run_and_compare(cases)
    assert all(lg.status is ExitStatus.COMPLETED and len(lg.t) == 5_000 for lg in logs)
    # the runs really differ: the seeds draw different wind, the gains fly differently
    assert float(np.max(np.abs(logs[0].p - logs[1].p))) > 1e-3


def test_varied_batch_equals_sequential_runs_over_3_s() -> None:
    """Trajectories, durations, initial states, fan, ground forms, floor, model errors, yaw
    hold, onboard damping, aero off, unsigned drag and divergence."""
    hover = Hover(position=(0.0, 0.0, -1.0))
    cases = [
        Case(traj=hover, sim={"initial_position": (0.0, 0.0, -1.0), "duration": 3.0}, seed=11,
             air={"wind": {"fan_mean": [3.0, 0.0, 0.0], "fan_gain": [30.0, 15.0, 8.0],
                           "fan_on": 1.0, "fan_off": 2.0, "mean": [0.5, 0.2, 0.0]}}),
        Case(traj=Figure8(), ctrl={"gains": {"yaw_hold": True}}, seed=12, as_generator=True,
             sim={"initial_position": (0.5, 0.0, -1.0), "initial_velocity": (0.1, -0.2, 0.0),
                  "duration": 2.5005}),
        Case(traj=Hover(position=(0.0, 0.0, -0.2)), air={"ground": {"form": "printed"}},
             sim={"initial_position": (0.0, 0.0, -0.2), "duration": 3.0}, seed=13),
        Case(traj=Hover(position=(0.0, 0.0, -0.3)),
             sim={"initial_position": (0.1, 0.0, -0.1), "duration": 3.0}, seed=14),
        # on the floor, too weak to lift off: the floor's contact holds it
        Case("nn_off", traj=Hover(position=(0.0, 0.0, -0.5)), ctrl={"model": {"mass": 0.05}},
             sim={"initial_position": (0.0, 0.0, 0.0), "duration": 2.0,
                  "divergence_error": 0.8}, seed=15),
        # diverged at the first row, and later in the run
        Case("nn_off", ctrl={"model": {"mass": 0.05}},
             sim={"divergence_error": 1.5, "duration": 3.0}, seed=16),
        Case("nn_off", traj=Hover(position=(0.0, 0.0, -2.0)), ctrl={"model": {"mass": 0.05}},
             sim={"initial_position": (0.0, 0.0, -2.0), "divergence_error": 1.0,
                  "duration": 3.0}, seed=17, as_generator=True),
        Case(air={"aero": {"enabled": False},
                  "wind": {"signed_square": False, "in_rotor_airspeed": False}},
             sim={"duration": 3.0}, seed=19),
        Case(ctrl={"gains": {"damping": "onboard"}}, sim={"duration": 3.0}, seed=20),
        Case("ia", air={"mass": 0.28, "inertia": [8e-4, 7.5e-4, 1.4e-3],
                        "rotors": {"efficiency": [1.0, 0.9, 1.0, 1.0]}},
             sim={"duration": 2.0}, seed=21),
        Case(ctrl={"network": {"n": 128, "sigma": 3.0, "h_p": 0.5, "h_v": 0.5}},
             air={"wind": {"enabled": False}, "ground": {"enabled": False}, "floor": False},
             sim={"duration": 3.0}, seed=22),
    ]
    logs = run_and_compare(cases)
    status = [lg.status for lg in logs]
    assert status[5] is ExitStatus.DIVERGED and len(logs[5].t) == 1
    assert status[6] is ExitStatus.DIVERGED and 100 < len(logs[6].t) < 3000
    # the floor carries it, a fraction of a millimetre deep (contact.max_penetration: 1 cm)
    assert (logs[4].p[:, 2] > 0.0).all() and logs[4].p[:, 2].max() < 1e-3
    assert sum(s is ExitStatus.COMPLETED for s in status) == len(cases) - 2


@pytest.mark.parametrize("cases", [
    [Case(sim={"duration": 0.5}, seed=3)],
    # the experimental path, one run re-flown by simulate() (its failsafe leaves NOMINAL)
    [Case(base="clelia_mass", sim={"duration": 2.0}, seed=3),
     Case(base="clelia_mass", sim={"duration": 2.0}, mocap={"dropout_prob": 0.75}, seed=45)],
], ids=["ideal", "experimental"])
def test_log_every_keeps_every_kth_row(cases: list[Case]) -> None:
    logs = simulate_batch([c.batch_run() for c in cases], log_every=7)
    for c, bat in zip(cases, logs, strict=True):
        seq = c.sequential()
        assert len(bat.t) == len(seq.t[::7])
        for name in ARRAYS:
            a, b = getattr(seq, name)[::7], getattr(bat, name)
            assert float(np.max(np.abs(a.astype(float) - b.astype(float)))) <= TOL, name
    assert RERUN_KEY in logs[-1].meta or len(cases) == 1


def test_logs_as_views_hold_the_same_values() -> None:
    cases = [Case(sim={"duration": 0.4}, seed=5), Case("ia", sim={"duration": 0.3}, seed=6)]
    logs = simulate_batch([c.batch_run() for c in cases], contiguous=False)
    for c, bat in zip(cases, logs, strict=True):
        assert_same(c.sequential(), bat, "views")
    assert not logs[0].p.flags.c_contiguous and logs[0].p.base is not None


def test_a_generator_is_spawned_from_like_simulate() -> None:
    """Same wind from a Generator as from simulate(), and the caller's generator is left in the
    state simulate() leaves it (its next spawned child is the same)."""
    c = Case(sim={"duration": 0.3}, seed=9)
    g_seq, g_bat = np.random.default_rng(9), np.random.default_rng(9)
    seq = simulate(Airframe(c.airframe()), c.controller(), c.traj, c.sim_config(), g_seq)
    (bat,) = simulate_batch([dataclasses.replace(c.batch_run(), rng=g_bat)])
    assert_same(seq, bat, "generator")
    assert g_seq.spawn(1)[0].random() == g_bat.spawn(1)[0].random()


def test_empty_batch() -> None:
    assert simulate_batch([]) == []


# -- the experimental path (params/scenarios/clelia_mass.yaml, fan_hover, ground_effect) ---------

FAN = {"wind": {"enabled": True, "gain": [0.0, 0.0, 0.0], "fan_mean": [5.8, 0.0, 0.0],
                "fan_gain": [30.0, 15.0, 8.0], "fan_on": 1.0, "fan_off": 2.5}}


def test_mixed_batch_on_the_experimental_path_equals_sequential_runs() -> None:
    """45 Hz commands (zero-order hold), 100 Hz mocap with noise, finite differences, the
    1 kHz flight-board rate loop and the controller's own (wrong) mass: seeds, gains, mass
    errors, n, nn / nn_off / ia, and the fan and ground-effect scenarios in one batch."""
    sim = {"duration": 3.0}
    cases = [
        Case("nn", sim=sim, seed=0),  # clelia_mass as shipped (controller mass 0.1976 kg)
        Case("nn", ctrl={"gains": {"beta": 0.3}, "network": {"h_p": 1.5, "h_v": 1.0}},
             sim=sim, seed=1),
        Case("nn", ctrl={"model": {"mass": 0.247}, "network": {"n": 1024}}, sim=sim, seed=2),
        Case("ia", sim=sim, seed=3),
        Case("ia", ctrl={"model": {"mass": 0.27}, "ia": {"k_I": 5.0}}, sim=sim, seed=4),
        Case("nn_off", sim=sim, seed=5),
        # fan_hover: hover in the fan's gusting wind (here from t = 1 s to 2.5 s)
        Case("nn", air=FAN, traj=Hover(position=(0.0, 0.0, -1.0)), seed=6,
             sim={"initial_position": (0.0, 0.0, -1.0), "duration": 3.0}),
        # ground_effect: 10 cm above the floor, in the ground effect
        Case("nn", air={"ground": {"enabled": True}}, seed=7,
             traj=DescendClimb(h_high=0.1, h_low=0.05, t_hold0=1.0, t_down=1.0),
             sim={"initial_position": (0.0, 0.0, -0.1), "duration": 3.0}),
    ]
    for c in cases:
        c.base = "clelia_mass"
    logs = run_and_compare(cases)
    assert all(lg.status is ExitStatus.COMPLETED and len(lg.t) == 135 for lg in logs)
    assert all(lg.meta["estimator_rejections"]["gap"] == 0 for lg in logs)
    assert float(np.max(np.abs(logs[0].p - logs[1].p))) > 1e-3  # the runs really differ
    assert float(np.abs(logs[6].d_true[:, 0]).max()) > 1.0  # the fan blew


def test_mocap_faults_timing_and_the_failsafe_on_the_batch_equal_sequential_runs() -> None:
    """Dropouts, outliers, latency, jitter, generators, durations off the tick grid; a run
    whose failsafe leaves NOMINAL (three in four frames lost) is re-flown by simulate()."""
    mocaps: list[dict[str, float]] = [
        {"dropout_prob": 0.3}, {"outlier_prob": 0.05, "outlier_magnitude": 0.5},
        {"latency": 0.06}, {"jitter": 0.003},  # 0.06 s: more frames queued than at first
        {"latency": 0.02, "jitter": 0.01, "dropout_prob": 0.2, "position_noise": 0.001},
        {"dropout_prob": 0.75}, {},
    ]
    cases = [Case(base="clelia_mass", mocap=m, seed=40 + i, as_generator=i % 2 == 1,
                  sim={"duration": 3.0 - 0.173 * i}) for i, m in enumerate(mocaps)]
    logs = run_and_compare(cases)
    rejected = [lg.meta["estimator_rejections"] for lg in logs]
    assert rejected[1]["outlier_position"] > 0 and rejected[3]["out_of_order"] > 0
    assert [RERUN_KEY in lg.meta for lg in logs] == [False] * 5 + [True, False]
    assert "failsafe" in str(logs[5].meta[RERUN_KEY]) and logs[5].mode.any()


@pytest.mark.parametrize(("air", "sim"), [
    ({"board": {"enabled": True}}, {"control_rate": 100.0}),  # ideal state, 100 Hz, board
    ({}, {"sensing": "mocap"}),  # mocap poses, controller every integrator step
], ids=["ideal-100Hz-board", "mocap-1kHz"])
def test_other_schedules_equal_sequential_runs(air: dict[str, Any], sim: dict[str, Any]
                                               ) -> None:
    cases = [Case(kind, air=air, sim={**sim, "duration": 1.5}, seed=60 + i,
                  ctrl={"gains": {"damping": "onboard"}} if air else {})
             for i, kind in enumerate(("nn", "ia"))]
    run_and_compare(cases)


def test_absurd_inputs_saturate_the_adaptation_as_in_simulate() -> None:
    """A 1e31 m/s start: the adaptive laws saturate e at ABSURD (NaN -> -ABSURD) as the scalar
    law does, and the run ends NONFINITE at the same row with the same numbers."""
    c = Case(sim={"initial_velocity": (1e31, 0.0, 0.0), "divergence_error": 1e300,
                  "duration": 0.5}, seed=1)
    with np.errstate(all="ignore"):
        seq = c.sequential()
        (bat,) = simulate_batch([c.batch_run()])
    assert seq.status is bat.status is ExitStatus.NONFINITE and bat.message == seq.message
    for name in ARRAYS:
        a, b = getattr(seq, name), getattr(bat, name)
        np.testing.assert_array_equal(np.isnan(b), np.isnan(a), err_msg=name)
        ok = np.isfinite(a)
        np.testing.assert_allclose(b[ok], a[ok], rtol=1e-9, atol=TOL, err_msg=name)


def test_simulate_run_flies_any_configuration_with_simulate() -> None:
    gnn = dataclasses.replace(Case(base="clelia_mass").batch_run(), kind="gnn",
                              controller=gnn_config(scenario("clelia_mass").controller_params),
                              sim=dataclasses.replace(scenario("clelia_mass").sim, duration=0.5))
    log = simulate_run(gnn, log_every=3)
    assert log.controller == "gnn" and log.status is ExitStatus.COMPLETED
    assert len(log.t) == 8 and log.t[1] == pytest.approx(3 / 45.0)


# -- the model-based estimator (estimator.kind: kalman) -----------------------------------------

KF = {"kind": "kalman"}


def test_kalman_runs_beside_finite_differences_on_the_batch_equal_sequential_runs() -> None:
    """The filter predicted through the held commands to every tick, on the experimental
    path: clelia_mass and clelia_mass_wind, 20 ms latency with 3 ms stamp jitter (the fault
    table's case, and a filter that moves the stamps back by a latency of its own), drops, an
    outlier burst, a blackout longer than max_dt (a 'gap': the filter restarts and keeps its
    disturbance), a run whose failsafe leaves NOMINAL (re-flown), nn / ia and finite
    differences in the same batch, different durations."""
    sim = {"duration": 3.0}
    patient = {"duration": 3.0, "failsafe": FailsafeParams(stale_timeout=0.3)}
    cases = [
        Case(base="clelia_mass", estimator=KF, sim=sim, seed=90),
        Case(base="clelia_mass_wind", estimator=KF, sim=sim, seed=91, as_generator=True),
        Case(base="clelia_mass", estimator={**KF, "stamp_jitter": 0.003}, sim=sim, seed=92,
             faults=("latency:0.02", "jitter:0.003")),
        Case("ia", base="clelia_mass_wind", estimator={**KF, "latency": 0.03},
             mocap={"latency": 0.03, "dropout_prob": 0.2}, sim={"duration": 2.6}, seed=93),
        Case(base="clelia_mass", sim=sim, seed=94),  # finite differences
        Case(base="clelia_mass", estimator=KF, sim=patient, seed=95,
             faults=("blackout:1.0:0.15", "outliers:2.0:2:0.4")),
        Case(base="clelia_mass", estimator=KF, sim=sim, seed=96, mocap={"dropout_prob": 0.75}),
        Case("nn_off", base="clelia_mass", estimator=KF, sim={"duration": 2.2}, seed=97),
    ]
    logs = run_and_compare(cases)
    assert [RERUN_KEY in lg.meta for lg in logs] == [False] * 6 + [True, False]
    assert logs[5].meta["estimator_rejections"]["gap"] == 1
    assert logs[5].meta["estimator_rejections"]["outlier_position"] > 0
    # the filter is not the differences: the same run flies differently with them
    assert float(np.max(np.abs(logs[0].tau - logs[4].tau))) > 1e-3


def test_the_filter_kernels_on_rows_equal_them_run_by_run_and_a_zero_interval_is_exact(
        ) -> None:
    """advance() through held commands on rows against the same kernel on floats per run: four
    runs (board and no board, their own latency-shifted times), one of them asked to predict
    over zero seconds, which must leave its row bit for bit as it was."""
    # given: four filters at their capture times and the commands they hold
    rng = np.random.default_rng(5)
    models = [KalmanModel(0.1976, 9.81, (7e-4, 7e-4, 1.3e-3), (0.098, 0.0952, 0.0)),
              KalmanModel(0.25, 9.81, (8e-4, 7.5e-4, 1.4e-3), (0.0, 0.0, 0.0))] * 2
    ks = [KalmanConstants.of(EstimatorParams(kind="kalman", stamp_jitter=0.002), m)
          for m in models]
    t0 = [0.311, 0.305, 0.3, 0.318]
    states = [KalmanState(t, list(rng.normal(0.0, 0.5, 9)), [2e-4, 1e-4, 3e-4, 0.4, 0.2, 20.0],
                          list(rng.normal(0.0, 1.0, 6)), [0.5, 0.1, 50.0] * 3,
                          expm_so3(rng.normal(0.0, 0.3, 3)).ravel().tolist()) for t in t0]
    sent = [(0.2889, 2.1, (0.001, -0.002, 0.0005)), (0.3111, 2.3, (-0.003, 0.001, 0.0)),
            (0.3333, 2.2, (0.002, 0.002, -0.001))]
    t1 = np.array([0.3412, 0.305, 0.3301, 0.34])  # run 1: zero seconds
    rows = CommandRows(4)
    for t, T, tau in sent:
        rows.observe(t, np.full(4, T), np.tile(np.array(tau)[:, None], (1, 4)),
                     np.ones(4, dtype=bool))
    f_rows = KalmanState(np.array(t0), *([np.array(c) for c in zip(*comps, strict=True)]
                                         for comps in zip(*(f[1:] for f in states),
                                                          strict=True)))
    # when
    got = advance(rows_of(ks), f_rows, rows, t1, np.ones(4, dtype=bool), ROWS, covariance=True)
    # then: each row is the float kernel's answer for that run
    for b in range(4):
        held = SentCommands()
        for t, T, tau in sent:
            held.append(t, T, tau)
        want = states[b] if t1[b] <= t0[b] else advance(ks[b], states[b], held, float(t1[b]),
                                                        True, covariance=True)
        for name, w, g in zip(KalmanState._fields, want, got, strict=True):
            g_b = np.asarray(g)[..., b] if name == "t" else np.array([c[b] for c in g])
            if b == 1:  # the zero interval: exactly the input
                assert np.array_equal(g_b, np.asarray(w)), name
            np.testing.assert_allclose(g_b, np.asarray(w), rtol=1e-13, atol=1e-15,
                                       err_msg=f"run {b}: {name}")
    # and the pruning kept, per run, the command in force at its new time
    assert rows.lo.tolist() == [2, 0, 1, 2]


def test_kalman_runs_ticking_at_every_integrator_step_equal_sequential_runs() -> None:
    """A 1 kHz controller between 100 Hz poses: each estimate is predicted through up to ten
    held commands, and on the ideal path the filter has nothing to do."""
    run_and_compare([Case(kind, estimator=KF, sim={"sensing": "mocap", "duration": 1.0},
                          seed=98 + i) for i, kind in enumerate(("nn", "ia"))])
    run_and_compare([Case(estimator=KF, sim={"duration": 0.5}, seed=100)])


# -- refusals ------------------------------------------------------------------------------------

LAG = {"rotors": {"time_constant": 0.02}}


def test_motor_lag_and_frame_faults_on_the_batch_equal_sequential_runs() -> None:
    """Motor lag (mixed with runs without), drops, blackouts, outlier bursts, latency and
    jitter as per-run schedules, on the experimental path and on the ideal one."""
    sim = {"duration": 2.5}
    cases = [Case(base="clelia_mass", sim=sim, seed=70, air=LAG),
             Case(base="clelia_mass", sim=sim, seed=71, faults=("drops:0.3",)),
             Case(base="clelia_mass", sim=sim, seed=72, faults=("blackout:1.0:0.06",
                                                               "outliers:0.5:3:0.4")),
             Case("ia", base="clelia_mass", sim=sim, seed=73, air=LAG,
                  faults=("latency:0.02", "jitter:0.002", "outliers:1.2:2:0.3",
                          "outliers:1.21:1:0.2", "blackout:2.0:0.03")),
             Case(base="clelia_mass", sim=sim, seed=74)]
    logs = run_and_compare(cases)
    assert logs[2].meta["estimator_rejections"]["outlier_position"] > 0
    assert logs[2].meta["first_fault_s"] == 0.5
    run_and_compare([Case(sim={"duration": 1.5}, seed=75, air=LAG),
                     Case("nn_off", sim={"duration": 1.5}, seed=76)])


def test_mass_and_rotor_steps_on_the_batch_equal_sequential_runs() -> None:
    """One schedule of airframe changes (their times are events of the common clock), runs
    with and without lag and on both paths' settings."""
    steps = ("mass:0.7:1.15", "motor:1.0:0.4:2:0.8", "motor:1.2:0.5:0:0.9")
    run_and_compare([Case(base="clelia_mass", sim={"duration": 2.0}, seed=80, faults=steps),
                     Case("ia", base="clelia_mass", sim={"duration": 2.0}, seed=81,
                          faults=(*steps, "drops:0.2"), air=LAG)])
    run_and_compare([Case(sim={"duration": 1.5}, seed=82, faults=steps)])


@pytest.mark.parametrize(("change", "field"), [
    ({"wind": {"sample_time": 0.0015}}, "airframe.wind.sample_time"),
    ("gnn", "controller"),
])
def test_unsupported_configurations_are_refused_by_name(change: Any, field: str) -> None:
    run = Case(air=change if isinstance(change, dict) else {}).batch_run()
    if change == "gnn":
        run = dataclasses.replace(run, kind="gnn", controller=gnn_config(
            scenario("clelia_wind").controller_params))
    with pytest.raises(NotImplementedError, match=field.replace(".", r"\.")):
        simulate_batch([run])


@pytest.mark.parametrize(("air", "sim", "field"), [
    ({"integrator_rate": 500.0}, {}, "airframe.integrator_rate"),
    ({}, {"faults": ("mass:1.0:1.1",)}, "faults: mass and rotor times"),
    ({}, {"control_rate": 45.0}, "sim.control_rate"),
    ({}, {"sensing": "mocap"}, "sim.sensing"),
    ({"board": {"enabled": True}}, {}, "airframe.board.enabled"),
])
def test_runs_of_one_batch_share_their_event_times(air: dict[str, Any], sim: dict[str, Any],
                                                   field: str) -> None:
    a = Case().batch_run()
    faults = sim.pop("faults", ())
    b = Case(air=air, sim=sim, faults=faults).batch_run()
    with pytest.raises(NotImplementedError, match=field.replace(".", r"\.")):
        simulate_batch([a, b])


def test_a_controller_faster_than_the_integrator_is_refused_as_by_simulate() -> None:
    with pytest.raises(ConfigError, match=r"sim\.control_rate"):
        simulate_batch([Case(sim={"control_rate": 2000.0}).batch_run()])
