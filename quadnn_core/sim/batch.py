"""Batched closed loop: B runs of :func:`~quadnn_core.sim.simulate` advanced together.

:func:`simulate_batch` flies B independent runs (airframe, gains, network, model, trajectory,
duration, initial state, sensing, motor lag, faults, random stream: each its own) and returns
for each the :class:`~quadnn_core.sim.log.SimLog` ``simulate()`` returns, equal to rounding
(``test/test_batch_sim.py``: 1e-9 in every logged array). Every numerical model is the
sequential code's kernel on ``(B,)`` rows (:mod:`quadnn_core.ops`; the list is in the README);
this module is the driver: constants as rows, the frame queue, draws taken ahead, ending runs,
logs. Scope and refusals: :func:`check_run`; a run whose failsafe leaves NOMINAL or whose law
commands a non-finite value is re-flown by ``simulate()`` (``meta[RERUN_KEY]``). The runs of a
batch share :func:`schedule_key`, which fixes the common event times.

One different algorithm for the same law, batch only: the collinear-centre network in
O(N^2) per run. ``W_i(nu) = E g_i exp(L x_i)`` with ``x_i = Delta_i``, ``g_i = exp(-Delta_i^2
|c|^2/sigma^2)``, ``L = 2 (c . nu)/sigma^2``, ``E = exp(-|nu|^2/sigma^2)``; each update adds a
multiple of ``W`` to a row of ``theta_hat^T`` (:func:`theta_update` only rescales), so a row
stays ``theta_r = g * sum_l C_lr x^l`` and the batch carries ``C`` (N, 3, B)::

    theta_r . W = E sum_l C_lr G_l,  G_l = sum_m mu_{l+m} L^m / m!,  mu_k = sum_i g_i^2 x_i^k
    W . W = E^2 sum_m G_m L^m / m!,  theta_r <- a_r theta_r + b_r W  is  C_r <- a_r C_r + b_r E e

(``e_m = L^m / m!``); ``N`` grows whenever the truncation bound ``|L|^N / N! min(1, E e^|L|)``
on any ``W_i`` would exceed :data:`TRUNCATION_TOL`. IA: ``E = 1, L = 0, mu = (1, 0, ...)``. The
equivalence tests hold its ``d_hat`` and weight norms to the sequential law's weights.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray

from quadnn_core.airframe import Airframe
from quadnn_core.airframe.contact import resting_depth, starts_on_floor
from quadnn_core.airframe.model import (
    _ORTHO_NEWTON_MAX,
    RhsConstants,
    RhsFlags,
    WindConstants,
    floor_contact,
    make_rhs,
    newton_orthonormalize,
    rhs_constants,
    rk4,
    rotor_terms,
    wind_input,
)
from quadnn_core.airframe.params import AirframeParams
from quadnn_core.airframe.rotors import allocate
from quadnn_core.airframe.wind import noise_std
from quadnn_core.config import ConfigError
from quadnn_core.controllers.base import Controller
from quadnn_core.controllers.gnn_config import GNNControllerConfig
from quadnn_core.controllers.nn_adaptive import (
    ABSURD,
    AdaptConstants,
    LawConstants,
    NNAdaptiveController,
    adapt_constants,
    bracket_terms,
    law_constants,
    psi_update,
    saturate,
    theta_update,
    tracking_errors,
    yaw_rate_term,
)
from quadnn_core.controllers.nn_config import NNControllerConfig
from quadnn_core.controllers.registry import build_controller
from quadnn_core.faults import FaultSchedule, FrameFaults
from quadnn_core.guards import clamp_wrench
from quadnn_core.ops import ROWS, rows_of
from quadnn_core.sensing import MocapSensor
from quadnn_core.sim.batch_kalman import KalmanRows
from quadnn_core.sim.batch_sensing import (
    EstimatorRows,
    FrameQueue,
    SensingParams,
    SensorDraws,
    estimator_update,
    measure,
)
from quadnn_core.sim.log import LOG_ARRAYS, ExitStatus, SimLog
from quadnn_core.sim.session import TIME_TOL, EventClock, board_torque
from quadnn_core.sim.simulate import SimConfig, disturbance_terms, simulate
from quadnn_core.so3 import orthonormalize, rot_to_quat_c
from quadnn_core.trajectories import Trajectory

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.intp]

#: ``SimLog.meta`` key of a run the batch handed back to ``simulate()`` (the value says why).
RERUN_KEY = "batch_rerun"
#: Bound on how far truncating the network's series may move any activation ``W_i`` (<= 1).
TRUNCATION_TOL = 1e-17
_LOG_TOL = math.log(TRUNCATION_TOL)
_N_START = 16  # initial number of series terms
_N_STEP = 4  # terms added at a time
_WIND_BLOCK = 512  # wind samples drawn per refill
_FRAME_BLOCK = 256  # mocap frames of draws taken ahead per refill
_LOG_CHUNK = 16  # runs per transposing copy when the logs are assembled
# SimLog fields buffered per row, with their width (``saturated`` and ``t`` are kept apart).
_FIELDS = (("p", 3), ("v", 3), ("R", 9), ("Omega", 3), ("p_d", 3), ("v_d", 3), ("a_d", 3),
           ("T", 1), ("tau", 3), ("T_applied", 1), ("d_hat", 3), ("d_true", 3), ("z_p", 3),
           ("theta_norms", 3), ("psi_norm", 1))
#: Every per-row array of a SimLog.
@dataclass(frozen=True)
class BatchRun:
    """One run: what ``simulate()`` takes, with the controller given by its config.

    Attributes
    ----------
    airframe : the true vehicle.
    controller : controller config. The batch flies the NN family
        (:class:`NNControllerConfig`: ``adaptation.enabled = False`` is ``nn_off``,
        ``network.kind = "constant"`` the IA variant, see
        :func:`~quadnn_core.controllers.registry.ia_config`); a
        :class:`GNNControllerConfig` (``gnn``) only runs through :func:`simulate_run`.
    trajectory : reference.
    sim : run settings (rates, sensing, initial state, duration, divergence threshold).
    rng : a seed (``numpy.random.default_rng(seed)``, as ``quadnn run`` does) or a Generator
        (its children are spawned exactly as ``simulate()`` spawns them).
    kind : the law's registry name (:data:`~quadnn_core.controllers.registry.REGISTRY`), which
        ``controller`` configures; written to ``SimLog.controller``.
    faults : injected faults (``simulate(faults=...)``), flown per run: the mocap's latency
        and jitter, frame drops, blackouts and outliers, mass and rotor changes.
    """

    airframe: AirframeParams
    controller: NNControllerConfig | GNNControllerConfig
    trajectory: Trajectory
    sim: SimConfig
    rng: np.random.Generator | int = 0
    kind: str = "nn"
    faults: FaultSchedule | None = None

    @property
    def controller_name(self) -> str:
        """The name the log records."""
        return self.kind

    def make_controller(self) -> Controller:
        """A fresh controller of this run, as the registry builds it (``simulate()``'s input)."""
        return build_controller(self.kind, self.controller)


def simulate_run(run: BatchRun, *, log_every: int = 1) -> SimLog:
    """Fly ``run`` with the sequential :func:`~quadnn_core.sim.simulate` (any configuration).

    The reference the batch is held to; also the fallback for the runs :func:`check_run`
    refuses. ``log_every`` thins the log as :func:`simulate_batch` does.
    """
    rng = run.rng if isinstance(run.rng, np.random.Generator) else np.random.default_rng(run.rng)
    log = simulate(Airframe(run.airframe), run.make_controller(), run.trajectory, run.sim, rng,
                   faults=run.faults)
    return thin_log(log, log_every)


def thin_log(log: SimLog, k: int) -> SimLog:
    """``log`` with every ``k``-th row kept (rows 0, k, 2k, ...; contiguous arrays)."""
    if k < 1:
        raise ValueError(f"log_every must be >= 1, got {k}")
    if k == 1:
        return log
    out = dataclasses.replace(log, meta=dict(log.meta))
    for name in LOG_ARRAYS:
        setattr(out, name, np.ascontiguousarray(getattr(log, name)[::k]))
    return out


def _unsupported(i: int, key: str, value: object, why: str) -> NotImplementedError:
    return NotImplementedError(
        f"simulate_batch: run {i}: {key} = {value!r} is not supported ({why}); "
        "use quadnn_core.sim.simulate() for this configuration"
    )


def check_run(run: BatchRun, i: int = 0) -> None:
    """Raise :class:`NotImplementedError` naming the first field outside the batched path."""
    if not isinstance(run.controller, NNControllerConfig):
        raise _unsupported(i, "controller", type(run.controller).__name__,
                           "only the NN controller family (nn, nn_off, ia) is batched")
    af = run.airframe
    if af.wind.enabled:
        ratio = af.wind.sample_time * af.integrator_rate
        if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-6:
            raise _unsupported(i, "airframe.wind.sample_time", af.wind.sample_time,
                               "wind samples must start on integrator steps")


def _faults(run: BatchRun) -> FaultSchedule:
    return run.faults or FaultSchedule()


def _rows_padded(per_run: Sequence[FrameFaults]) -> FrameFaults:
    """Every run's frame faults as rows, padded with windows that never act."""
    pad = (math.inf, math.inf, math.inf, 0.0, 0.0)
    cols = []
    for i, name in enumerate(FrameFaults._fields):
        k = max(len(getattr(f, name)) for f in per_run)
        cols.append(tuple(np.array([getattr(f, name)[j] if j < len(getattr(f, name)) else pad[i]
                                    for f in per_run]) for j in range(k)))
    return FrameFaults._make(cols)


def _nn(run: BatchRun) -> NNControllerConfig:
    """The run's NN config (:func:`check_run` has refused the others)."""
    assert isinstance(run.controller, NNControllerConfig)
    return run.controller


def schedule_key(run: BatchRun) -> tuple[tuple[str, object], ...]:
    """The settings every run of one batch must share: they fix the common event times
    (integrator grid, controller ticks, mocap frames, flight-board ticks)."""
    s, af = run.sim, run.airframe
    mocap = s.sensing == "mocap"
    return (("airframe.integrator_rate", af.integrator_rate),
            ("sim.control_rate", s.control_rate),
            ("sim.sensing", s.sensing),
            ("sim.mocap.rate", s.mocap.rate if mocap else None),
            ("airframe.board.enabled", af.board.enabled),
            ("airframe.board.rate", af.board.rate if af.board.enabled else None),
            ("faults: mass and rotor times", tuple(_faults(run).airframe_change_times())))


# -- per-run arrays (batch on the last axis) ---------------------------------------------------

def _take(obj: Any, idx: IntArray) -> Any:
    """``obj`` (array, tuple, NamedTuple, dataclass) with every array restricted to ``idx``."""
    if isinstance(obj, np.ndarray):
        return obj[..., idx]
    if isinstance(obj, tuple):
        vals = [_take(v, idx) for v in obj]
        return obj._make(vals) if hasattr(obj, "_fields") else tuple(vals)  # type: ignore
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.replace(obj, **{
            f.name: _take(getattr(obj, f.name), idx) for f in dataclasses.fields(obj)})
    return obj


def _flags(flags: Sequence[RhsFlags], signed: Sequence[bool]) -> RhsFlags:
    """What any run of the batch needs evaluated (per-run zero constants do the rest)."""
    f = RhsFlags._make(any(col) for col in zip(*flags, strict=True))
    s_on = [s for s, r in zip(signed, flags, strict=True) if r.wind]
    return f._replace(signed_all=all(s_on) and bool(s_on),
                      signed_mixed=f.signed_all and not all(s_on))


@dataclass(frozen=True)
class _Params:
    """Constants of every run, each ``(B,)`` or ``(k, B)``; the kernels' own as rows."""

    rc: RhsConstants  # airframe derivative (make_rhs)
    law: LawConstants  # the NN law (tracking_errors, bracket_terms)
    ak: AdaptConstants  # its adaptive laws (theta_update, psi_update)
    floor: BoolArray
    depth: FloatArray  # the floor's backstop depth (contact.max_penetration), m
    lag: BoolArray  # motor lag: the rotor thrusts are state
    thrust_max: FloatArray
    c1: FloatArray  # allocation 0.25 / a
    c3: FloatArray  # allocation 0.25 / k_m
    eff: FloatArray  # (4, B) rotor efficiency (a motor fault), applied after clipping
    bD: FloatArray  # (3, B) flight-board rate damping (zero without a board)
    b_lim: FloatArray  # board gyro rate limit
    wc: WindConstants  # wind input (wind_input)
    w_on: BoolArray
    Ts: FloatArray
    w_std: FloatArray
    # controller
    mass: FloatArray  # nominal
    M: FloatArray  # (4, 3, B) eq. (12) -A^T (A A^T)^-1
    k_gamma: FloatArray
    yaw_hold: BoolArray
    k_yaw: FloatArray
    c: FloatArray  # (13, B) centre line (zero for the constant neuron)
    inv_s2: FloatArray  # 1/sigma^2 (zero for the constant neuron)
    const: BoolArray  # the constant neuron (IA): ||theta_r||^2 = C_0r^2 exactly
    hK: FloatArray  # dt K_theta (zero when adaptation is off: the update is the identity)
    dtKpsi: FloatArray
    # run settings
    duration: FloatArray
    div: FloatArray
    fs_stale: FloatArray  # failsafe timeouts: a pose older than either leaves NOMINAL
    fs_disarm: FloatArray
    T_lim: FloatArray  # output guard: T in [0, T_lim], |tau_i| <= tau_lim_i (OutputLimits)
    tau_lim: FloatArray  # (3, B)


@dataclass
class _State:
    """Everything that changes, batch on the last axis."""

    y: FloatArray  # (25, B) p, v, R (row-major), Omega, v_w, rotor thrusts (model.py layout)
    C: FloatArray  # (N, 3, B) series coefficients of theta_hat^T
    mu: FloatArray  # (K, B) weighted moments sum_i g_i^2 x_i^k
    xx: FloatArray  # (3, B) squared row norms of theta_hat^T
    psi: FloatArray  # (3, B)
    wd: FloatArray  # (3, B) held wind sample
    uw: FloatArray  # (3, B) wind input rate * (mean + gain * w_d)
    t_next_w: FloatArray  # (B,) next wind-sample time
    w_cnt: IntArray  # (B,) samples used from the wind block
    orig: IntArray  # (B,) index of the run in the caller's sequence
    cT: FloatArray  # (B,) held command: thrust
    ctau: FloatArray  # (3, B) held command: torque
    tb: FloatArray  # (3, B) flight-board torque, held between board ticks
    sat: BoolArray  # (B,) a rotor clipped since the command was set (VehicleSession.saturated)
    T_app: FloatArray  # (B,) collective rotor thrust of the last step (StepInfo.T)
    n_clamped: IntArray  # (B,) ticks whose command the output guard clamped (no adaptation)
    on_floor: BoolArray  # (B,) in floor contact (NED z > 0) after the last step


def _build_params(runs: Sequence[BatchRun], h: float) -> tuple[_Params, RhsFlags]:
    """Constants of ``runs``; ``h`` is the controller period (the adaptive laws' Euler step)."""
    cols: dict[str, list[Any]] = {f.name: [] for f in dataclasses.fields(_Params)}
    flags, signed = [], []
    for run in runs:
        af, cfg = run.airframe, _nn(run)
        ctl = NNAdaptiveController(cfg)  # for its constants (J, M) exactly as simulate() has them
        add = {k: v.append for k, v in cols.items()}
        rc, rf = rhs_constants(af)
        flags.append(rf)
        signed.append(af.wind.signed_square)
        add["rc"](rc)
        add["law"](law_constants(cfg, ctl._J.tolist()))
        add["ak"](adapt_constants(cfg))
        add["floor"](af.floor)
        add["depth"](af.contact.max_penetration)
        add["lag"](rf.lag)
        a = af.rotors.arm_length / math.sqrt(2.0)
        add["thrust_max"](af.rotors.thrust_max)
        add["c1"](0.25 / a)
        add["c3"](0.25 / af.rotors.yaw_moment_coeff)
        add["eff"](af.rotors.efficiency)
        bd = af.board
        add["bD"](bd.rate_damping if bd.enabled else (0.0, 0.0, 0.0))
        add["b_lim"](bd.rate_limit)
        wi = af.wind
        add["w_on"](wi.enabled)
        add["Ts"](wi.sample_time)
        add["w_std"](noise_std(wi))
        add["wc"](WindConstants.of(wi))
        g = cfg.gains
        add["mass"](cfg.model.mass)
        add["M"](ctl._M)
        add["k_gamma"](g.k_gamma)
        add["yaw_hold"](g.yaw_hold)
        add["k_yaw"](g.k_yaw)
        if cfg.network.kind == "rbf":
            add["c"](cfg.network.centre_direction())
            add["inv_s2"](1.0 / (cfg.network.sigma * cfg.network.sigma))
        else:
            add["c"](np.zeros(13))
            add["inv_s2"](0.0)
        add["const"](cfg.network.kind != "rbf")
        ac = cfg.adaptation
        en = 1.0 if ac.enabled else 0.0
        add["hK"](en * (h * ac.K_theta))
        add["dtKpsi"](en * (h * ac.K_psi))
        add["duration"](run.sim.duration)
        add["div"](run.sim.divergence_error)
        add["fs_stale"](run.sim.failsafe.stale_timeout)
        add["fs_disarm"](run.sim.failsafe.disarm_timeout)
        add["T_lim"](run.sim.limits.thrust_max)
        add["tau_lim"](run.sim.limits.torque_max)
    arrays: dict[str, Any] = {}
    for name, vals in cols.items():
        if isinstance(vals[0], tuple) and hasattr(vals[0], "_fields"):
            arrays[name] = rows_of(vals)
            continue
        arr = np.array(vals)
        arrays[name] = np.moveaxis(arr, 0, -1).copy() if arr.ndim > 1 else arr
    return _Params(**arrays), _flags(flags, signed)


def _moments(runs: Sequence[BatchRun], K: int) -> FloatArray:
    """``mu_k = sum_i g_i^2 x_i^k`` (K, B); the constant neuron gets ``mu = (1, 0, ...)``."""
    mu = np.zeros((K, len(runs)))
    by_n: dict[int, list[int]] = {}
    for b, run in enumerate(runs):
        if _nn(run).network.kind == "rbf":
            by_n.setdefault(_nn(run).network.n, []).append(b)
        else:
            mu[0, b] = 1.0
    for n, cols in by_n.items():
        delta = (2.0 / n) * np.arange(-n // 2, n // 2, dtype=np.float64)  # CollinearRBF.Delta
        X = delta[:, None] ** np.arange(K)[None, :]  # (n, K)
        g2 = np.empty((delta.size, len(cols)))
        for j, b in enumerate(cols):
            cfg = _nn(runs[b]).network
            c = cfg.centre_direction()
            inv_s2 = 1.0 / (cfg.sigma * cfg.sigma)
            a = -(delta**2) * float(c @ c) * inv_s2  # CollinearRBF._a
            g2[:, j] = np.exp(2.0 * a)
        mu[:, cols] = X.T @ g2
    return mu


def _worst_terms(kappa: float) -> int:
    """Series terms that meet :data:`TRUNCATION_TOL` for every input ``nu`` (any L)."""
    L = np.geomspace(1e-3, 1e5, 20000)
    logL = np.log(L)
    corr = np.minimum(0.0, L - L * L / (4.0 * kappa))
    n = _N_START
    while float(np.max(n * logL - math.lgamma(n + 1) + corr)) > _LOG_TOL:
        n += _N_STEP
    return n


def _post(P: _Params, y: FloatArray) -> None:
    """Re-orthonormalise R (Newton step, SVD when far off) and enforce the floor, in place."""
    R, err = newton_orthonormalize(y[6:15], ROWS)
    far_m = err > _ORTHO_NEWTON_MAX
    far = np.flatnonzero(far_m).tolist() if ROWS.any(far_m) else []
    svd = [orthonormalize(y[6:15, b].reshape(3, 3)).ravel() for b in far]
    y[6:15] = R
    for b, Q in zip(far, svd, strict=True):
        y[6:15, b] = Q
    y[2], y[5] = floor_contact(P.floor, y[2], y[5], P.depth, ROWS)


def simulate_batch(runs: Sequence[BatchRun], *, log_every: int = 1,
                   contiguous: bool = True) -> list[SimLog]:
    """Fly every run of ``runs``; return their logs in order (see the module docstring).

    Parameters
    ----------
    runs : the runs; they must share :func:`schedule_key` and stay on the batched path
        (:func:`check_run`). Everything else may differ between runs.
    log_every : keep every k-th row of the log (row ``i`` of the result is row
        ``i * log_every`` of ``simulate()``'s). 1 (default) keeps them all; a larger value cuts
        the memory of long batches (a full 60 s log at 1 kHz is ~22 MB per run).
    contiguous : True (default): every log array is its own contiguous array, as from
        ``simulate()``. False: the arrays are strided views into one array per field of the
        whole batch (a log then keeps the batch's arrays alive); this skips a copy of all logs,
        for callers that reduce the logs to metrics (sweeps).

    Returns
    -------
    One :class:`SimLog` per run, equal to ``simulate()``'s to rounding (rows, status, message,
    ``meta``). A run whose failsafe leaves NOMINAL is flown again by ``simulate()``
    (:func:`simulate_run`); its log is that one, with ``meta[RERUN_KEY]`` saying why.
    """
    if log_every < 1:
        raise ValueError(f"log_every must be >= 1, got {log_every}")
    if not runs:
        return []
    for i, run in enumerate(runs):
        check_run(run, i)
    key0 = schedule_key(runs[0])
    for i, run in enumerate(runs):
        for (name, v0), (_, v) in zip(key0, schedule_key(run), strict=True):
            if v != v0:
                raise _unsupported(i, name, v, f"all runs of a batch must share it (run 0: {v0})")
    r0 = runs[0]
    h = 1.0 / r0.airframe.integrator_rate
    if r0.sim.control_rate != 0.0 and 1.0 / r0.sim.control_rate < h * (1.0 - 1e-9):
        raise ConfigError("", "sim.control_rate",  # as simulate() refuses it
                          f"{r0.sim.control_rate} Hz is faster than the integrator "
                          f"({r0.airframe.integrator_rate} Hz)")
    with np.errstate(all="ignore"):
        batch = _Batch(runs, h, log_every, contiguous)
        logs = batch.run()
    for b, why in batch.rerun.items():  # outside the batch's scope: simulate() from the start
        log = simulate_run(dataclasses.replace(runs[b], rng=batch.rerun_rng[b]),
                           log_every=log_every)
        log.meta[RERUN_KEY] = why
        logs[b] = log
    return logs


class _Batch:
    """The runs' arrays, the common clock of :class:`VehicleSession`, and the loop."""

    def __init__(self, runs: Sequence[BatchRun], h: float, log_every: int,
                 contiguous: bool = True) -> None:
        self.h = h
        self.log_every = log_every
        self.contiguous = contiguous
        nb = len(runs)
        r0 = runs[0]
        cr = r0.sim.control_rate
        self.ctrl_period = h if cr == 0.0 else 1.0 / cr
        # the session's clock (VehicleSession), the same for every run of the batch
        self.t = 0.0  # session time
        self.t_air = 0.0  # the airframe's own clock (AirframeState.t)
        board = r0.airframe.board
        self.mocap = r0.sim.sensing == "mocap"
        # the clock of VehicleSession (schedule_key: the same event times for every run)
        self.clock = EventClock(0.0, h, board.rate if board.enabled else None,
                                MocapSensor(r0.sim.mocap) if self.mocap else None,
                                _faults(r0).airframe_change_times())
        self.runs = runs
        ff = [FrameFaults.of(_faults(r)) for r in runs]
        self.frame_faults = _rows_padded(ff) if any(f.bo_t0 or f.burst_t0 for f in ff) else None
        self.frame_no = 0  # frames captured so far
        P, self.F = _build_params(runs, self.ctrl_period)
        self.P = P
        self.rhs = make_rhs(P.rc, self.F, ROWS)
        self.const_any = bool(P.const.any())
        self.eff_any = bool((P.eff != 1.0).any())
        # series terms: enough for any input of the worst-conditioned run, grown on demand
        kappa = max([float(P.c[:, b] @ P.c[:, b]) * float(P.inv_s2[b]) for b in range(nb)]
                    + [1.0])
        self.N_max = _worst_terms(kappa)
        self.N = _N_START
        self.inv_m = 1.0 / np.arange(1, self.N)[:, None]
        self.L_ok = self._l_threshold(self.N)
        K = 2 * self.N_max - 1
        mu = _moments(runs, K)
        # initial state (Airframe.initial_state)
        y = np.zeros((25, nb))
        for b, run in enumerate(runs):
            af = run.airframe
            y[0:3, b] = run.sim.initial_position
            y[3:6, b] = run.sim.initial_velocity
            y[6:15, b] = np.eye(3).ravel()
            if af.wind.enabled:
                y[18:21, b] = af.wind.mean
            y[21:25, b] = min(af.hover_thrust / 4.0, af.rotors.thrust_max)
            if starts_on_floor(af, float(y[2, b])):
                y[2, b] = resting_depth(af)
                y[21:25, b] = 0.0
        self.S = _State(
            y=y, C=np.zeros((self.N, 3, nb)), mu=mu, xx=np.zeros((3, nb)),
            psi=np.zeros((3, nb)), wd=np.zeros((3, nb)), uw=np.zeros((3, nb)),
            t_next_w=np.zeros(nb), w_cnt=np.zeros(nb, dtype=np.intp),
            orig=np.arange(nb, dtype=np.intp), cT=np.zeros(nb), ctau=np.zeros((3, nb)),
            tb=np.zeros((3, nb)), sat=np.zeros(nb, dtype=bool), T_app=np.zeros(nb),
            n_clamped=np.zeros(nb, dtype=np.intp),
            on_floor=P.floor & (y[2] > 0.0),
        )
        # randomness: VehicleSession spawns (wind, sensor) from the run's generator
        self.wind_rng: list[np.random.Generator] = []
        sensor_rng: list[np.random.Generator] = []
        self.rerun_rng: list[np.random.Generator | int] = []
        for run in runs:
            rng = run.rng if isinstance(run.rng, np.random.Generator) \
                else np.random.default_rng(run.rng)
            self.rerun_rng.append(run.rng if not isinstance(run.rng, np.random.Generator)
                                  else _unspawned_copy(run.rng))
            wind_rng, s_rng = rng.spawn(2)
            self.wind_rng.append(wind_rng)
            sensor_rng.append(s_rng)
        need = [math.ceil(r.sim.duration / r.airframe.wind.sample_time) + 2 for r in runs]
        self.w_block = max(1, min(_WIND_BLOCK, max(need)))
        self.w_tab = np.zeros((nb, self.w_block, 3))
        for b in range(nb):
            if P.w_on[b]:
                self._refill(b)
        # mocap frames, queue and estimator (batch_sensing)
        self.K: KalmanRows | None = None
        if self.mocap:
            self.SP = SensingParams.build([_faults(r).mocap_params(r.sim.mocap) for r in runs],
                                          [r.sim.estimator for r in runs])
            frames = max(math.ceil(r.sim.duration * r0.sim.mocap.rate) + 2 for r in runs)
            self.draws = SensorDraws(sensor_rng, min(_FRAME_BLOCK, frames))
            self.Q = FrameQueue.empty(8, nb)
            self.E = EstimatorRows.empty(nb)
            # the model-based filter of the runs that fly it (quadnn_core.kalman)
            self.K = KalmanRows.build([r.sim.estimator for r in runs],
                                      [r.make_controller for r in runs])
        # references: one sample per distinct trajectory and tick
        self.trajs: list[Trajectory] = []
        self.traj_of = np.zeros(nb, dtype=np.intp)
        index: dict[Any, int] = {}
        for b, run in enumerate(runs):
            tr = run.trajectory
            key: Any = tr  # frozen dataclasses: equal values share one sample per tick
            try:
                hash(tr)
            except TypeError:
                key = id(tr)
            if key not in index:
                index[key] = len(self.trajs)
                self.trajs.append(tr)
            self.traj_of[b] = index[key]
        # logs: one (rows, B, width) array per field, written a row per tick (contiguous) and
        # split into per-run logs at the end (all runs share the tick times from t = 0)
        n_rows = max((math.ceil(r.sim.duration / self.ctrl_period) + 2) // log_every + 2
                     for r in runs)
        self.big = {name: np.zeros((n_rows, nb, k)) if k > 1 else np.zeros((n_rows, nb))
                    for name, k in _FIELDS}
        self.big_sat = np.zeros((n_rows, nb), dtype=bool)
        self.big_t = np.zeros(n_rows)
        self.row = 0  # rows written
        self.cols: slice | IntArray = slice(None)  # log columns of the active runs
        self.rows = np.zeros(nb, dtype=np.intp)  # rows of each run (original index)
        self.status = [ExitStatus.COMPLETED] * nb
        self.message = [""] * nb
        self.meta: list[dict[str, Any]] = [{"floor_contacts": []} for _ in range(nb)]
        self.names = [r.controller_name for r in runs]
        self.rerun: dict[int, str] = {}  # original index -> why simulate() flies it instead
        # caches of the held command's rotor thrusts and of the next step's first RK4 stage
        self.alloc: tuple[FloatArray, BoolArray, FloatArray, list[Any]] | None = None
        self.k1: FloatArray | None = None
        self.live: FloatArray | None = None  # end times of the runs completing at this tick
        self._bounds()
        self._hankel()

    # -- helpers ------------------------------------------------------------------------------
    @staticmethod
    def _l_threshold(n: int) -> float:
        """Largest ``|L|`` with ``|L|^n / n! <= tol`` (the bound without the E factor)."""
        return math.exp((_LOG_TOL + math.lgamma(n + 1)) / n)

    def _hankel(self) -> None:
        """View ``H[l, b, m] = mu[l + m, b]`` for the current N."""
        self.H = sliding_window_view(self.S.mu[: 2 * self.N - 1], self.N, axis=0)

    def _bounds(self) -> None:
        """Scalars that spare per-step array checks: the first run end and wind boundary."""
        P, S = self.P, self.S
        self.t_first_end = float(P.duration.min()) if P.duration.size else math.inf
        self.t_wind_next = float(S.t_next_w[P.w_on].min()) if P.w_on.any() else math.inf

    def _refill(self, b: int) -> None:
        self.w_tab[b] = self.P.w_std[b] * self.wind_rng[b].standard_normal((self.w_block, 3))
        self.S.w_cnt[b] = 0

    def _grow(self, absL: FloatArray, nn: FloatArray) -> None:
        """Raise N until the truncation bound holds for every run."""
        P = self.P
        logL = np.log(absL)
        corr = np.minimum(0.0, absL - nn * P.inv_s2)
        n = self.N
        while True:
            worst = float(np.max(n * logL - math.lgamma(n + 1) + corr))
            if worst <= _LOG_TOL or n >= self.N_max:
                break
            n = min(n + _N_STEP, self.N_max)
        if n > self.N:
            S = self.S
            C = np.zeros((n, 3, S.C.shape[2]))
            C[: self.N] = S.C
            S.C = C
            self.N = n
            self.inv_m = 1.0 / np.arange(1, n)[:, None]
            self.L_ok = self._l_threshold(n)
            self._hankel()

    def _compact(self, keep: IntArray) -> None:
        """Drop the batch columns not in ``keep``."""
        self.P = _take(self.P, keep)
        self.rhs = make_rhs(self.P.rc, self.F, ROWS)
        self.S = _take(self.S, keep)
        self._bounds()
        self.w_tab = self.w_tab[keep]
        self.wind_rng = [self.wind_rng[int(b)] for b in keep]
        self.traj_of = self.traj_of[keep]
        if self.mocap:
            self.SP = _take(self.SP, keep)
            self.Q = _take(self.Q, keep)
            self.E = _take(self.E, keep)
            if self.K is not None:
                self.K = self.K.take(keep)
            self.draws.keep(keep)
        if self.frame_faults is not None:
            self.frame_faults = _take(self.frame_faults, keep)
        self.cols = self.S.orig
        self.alloc = self.k1 = None
        if self.live is not None:
            self.live = self.live[keep]
        self._hankel()

    def _finish(self, cols: IntArray, status: ExitStatus, messages: list[str]) -> None:
        """End the runs in batch columns ``cols`` with the rows written so far."""
        for j, msg in zip(cols.tolist(), messages, strict=True):
            o = int(self.S.orig[j])
            self.status[o], self.message[o] = status, msg
            self.rows[o] = self.row
            n = int(self.S.n_clamped[j])
            self.meta[o]["guard"] = {"saturated_ticks": n, "adaptation_skipped": n,
                                     "substituted_commands": 0}
            if self.mocap:  # as simulate() reports the mocap path
                self.meta[o]["estimator_rejections"] = self.E.counts_of(j)
                self.meta[o]["failsafe_transitions"] = []

    def _logs(self, contiguous: bool) -> list[SimLog]:
        """Split the (rows, B, ...) arrays into one SimLog per run, field by field."""
        nb = len(self.status)
        rows = self.rows.tolist()
        cols: list[dict[str, Any]] = [{} for _ in range(nb)]
        for name, _k in [*_FIELDS, ("saturated", 1)]:
            big = self.big_sat if name == "saturated" else self.big.pop(name)
            if not contiguous:
                for b in range(nb):
                    a = big[: rows[b], b]
                    cols[b][name] = a.reshape(-1, 3, 3) if name == "R" else a
                continue
            for b0 in range(0, nb, _LOG_CHUNK):
                sub = np.ascontiguousarray(np.swapaxes(big[:, b0:b0 + _LOG_CHUNK], 0, 1))
                for i, arr in enumerate(sub):
                    a = arr[: rows[b0 + i]]
                    cols[b0 + i][name] = a.reshape(-1, 3, 3) if name == "R" else a
            del big
        logs = []
        for b in range(nb):
            lg = SimLog.allocate(rows[b])  # fields not batched (mode: always nominal) stay zero
            lg.t = self.big_t[: rows[b]].copy()
            for name, arr in cols[b].items():
                setattr(lg, name, arr)
            lg.status, lg.message, lg.controller = self.status[b], self.message[b], self.names[b]
            lg.meta.update(self.meta[b])
            lg.meta["first_fault_s"] = _faults(self.runs[b]).first_time()
            logs.append(lg)
        return logs

    def _references(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        samples = [tr.sample(t) for tr in self.trajs]
        if len(samples) == 1:
            s = samples[0]
            return (s.p[:, None], s.v[:, None], s.a[:, None], np.full(1, s.yaw))
        p = np.array([s.p for s in samples]).T[:, self.traj_of]
        v = np.array([s.v for s in samples]).T[:, self.traj_of]
        a = np.array([s.a for s in samples]).T[:, self.traj_of]
        yaw = np.array([s.yaw for s in samples])[self.traj_of]
        return p, v, a, yaw

    # -- the loop (simulate()) ----------------------------------------------------------------
    def run(self) -> list[SimLog]:
        k = 0
        while True:
            t = k * self.ctrl_period
            # runs whose duration is reached: simulate() breaks before this tick and advances
            # to its duration; the steps before it are the ones flown towards t
            ending = np.zeros(0, dtype=np.intp)
            if t >= self.t_first_end - TIME_TOL:
                done = t >= self.P.duration - TIME_TOL
                ending = np.flatnonzero(done)
                self.live = np.where(done, self.P.duration, math.inf)
            self._advance_to(t)
            self.live = None
            self._closerows_of(k)
            if ending.size:
                self._finish(ending, ExitStatus.COMPLETED, [""] * ending.size)
                self._compact(np.flatnonzero(t < self.P.duration - TIME_TOL))
            if self.S.orig.size == 0 or not self._tick(k, t):
                break
            k += 1
        return self._logs(self.contiguous)

    def _closerows_of(self, k: int) -> None:
        """``_close_row``: what the rotors did in the hold after the previous tick's row."""
        if k and (k - 1) % self.log_every == 0:
            j, c = self.row - 1, self.cols
            self.big_sat[j, c] = self.S.sat
            self.big["T_applied"][j, c] = self.S.T_app

    def _advance_to(self, target: float) -> None:
        """``VehicleSession.advance_to`` for every run: integrate from event to event."""
        self._events()
        while self.t < target - TIME_TOL:
            self._step(self.clock.next_time(self.t, target))
            self._events()

    def _events(self) -> None:
        """``VehicleSession._events_at_now``: airframe changes, mocap frames, board tick."""
        c, t = self.clock, self.t
        if t < c.next_event() - TIME_TOL:  # most integrator steps: nothing due
            return
        while c.change_due(t):
            self._rebuild_airframes(t)
        while (tf := c.frame_due(t)) is not None:
            self._measure(tf)
        if c.board_due(t):
            P, S = self.P, self.S
            S.tb = np.array(board_torque(P.bD, P.b_lim, S.y[15:18], ROWS))
            self.alloc = self.k1 = None

    def _rebuild_airframes(self, t: float) -> None:
        """``VehicleSession._rebuild_airframe``: the mass and rotor faults in force at ``t``."""
        P = self.P
        rcs, effs = [], []
        for b in self.S.orig.tolist():
            run = self.runs[b]
            faults = run.faults or FaultSchedule()
            af = run.airframe
            af = dataclasses.replace(af, mass=af.mass * faults.mass_factor(t), rotors=(
                dataclasses.replace(af.rotors, efficiency=faults.rotor_efficiency(t))))
            rcs.append(rhs_constants(af)[0])
            effs.append(af.rotors.efficiency)
        self.P = dataclasses.replace(P, rc=rows_of(rcs), eff=np.array(effs).T.copy())
        self.rhs = make_rhs(self.P.rc, self.F, ROWS)
        self.eff_any = bool((self.P.eff != 1.0).any())
        self.alloc = self.k1 = None

    def _measure(self, tf: float) -> None:
        """Capture frame ``frame_no`` at ``tf`` for every run and queue it."""
        y = self.S.y
        delivered, stamp, avail, p_m, R_m = measure(self.SP, tf, y[0:3], y[6:15],
                                                    self.draws.next())
        if self.frame_faults is not None:
            delivered, dx, self.frame_faults = self.frame_faults.apply(tf, delivered, ROWS)
            p_m[0] += dx
        f = self.frame_no
        Q = self.Q
        first = int(Q.head.min())
        if f - first >= Q.cap:
            Q = self.Q = Q.grown(first, f - 1)
        s = f % Q.cap
        Q.ok[s] = delivered
        Q.stamp[s] = stamp
        Q.avail[s] = avail
        Q.p[s] = p_m
        Q.q[s] = rot_to_quat_c(R_m, ROWS)  # the node's conversion (simulate: rot_to_quat)
        self.frame_no = f + 1

    def _pop_frames(self, t: float) -> None:
        """``frames_available(t)`` then ``estimator.update`` of each, in capture order."""
        Q = self.Q
        head = Q.head
        f_lo, f_hi = int(head.min()), self.frame_no - 1
        blocked = np.zeros(head.size, dtype=bool)
        new_head = head.copy()
        E = self.E
        for f in range(f_lo, f_hi + 1):
            s = f % Q.cap
            mine = f >= head
            arrived = Q.avail[s] <= t + TIME_TOL
            ok = Q.ok[s]
            pop = mine & ~blocked & ok & arrived
            blocked |= mine & ok & ~arrived  # the deque pops from the front only
            new_head = np.where(mine & ~blocked, f + 1, new_head)
            if ROWS.any(pop):
                E0 = E
                E, acc = estimator_update(self.SP, E, pop, Q.stamp[s], Q.p[s], Q.q[s])
                if self.K is not None:  # KalmanEstimator.update: the gate, then the filters
                    self.K.update(E0, E, acc, Q.stamp[s])
        self.E = E
        self.Q = dataclasses.replace(Q, head=new_head)

    def _allocate(self) -> tuple[FloatArray, BoolArray, FloatArray, list[Any]]:
        """The held command plus the board torque on the rotors (``Airframe._command``):
        ``(T_c (4, B), saturated, collective thrust, rotor inputs of make_rhs)``; rotor rows of
        runs without lag set."""
        P, S = self.P, self.S
        tau = S.ctau + S.tb
        Tc4, sat = allocate(S.cT, tau[0], tau[1], tau[2], P.c1, P.c3, P.thrust_max, ROWS)
        Tc = np.array(Tc4)
        if self.eff_any:  # some rotor below full efficiency
            Tc *= P.eff
        if not self.F.lag:
            S.y[21:25] = Tc
        elif not P.lag.all():
            S.y[21:25] = np.where(P.lag, S.y[21:25], Tc)
        rc = P.rc
        if self.F.lag:
            it = rc.inv_tau
            u = [Tc[0] * it, Tc[1] * it, Tc[2] * it, Tc[3] * it]
            T_sum = (Tc[0] + Tc[1]) + (Tc[2] + Tc[3])
        else:
            u = [None] * 7 + list(rotor_terms(Tc[0], Tc[1], Tc[2], Tc[3], rc))
            T_sum = u[7]  # rotor_terms' collective thrust
        return Tc, sat, T_sum, u

    def _inputs(self) -> list[Any]:
        """The step's held inputs of :func:`make_rhs` (motor command over the lag, wind)."""
        assert self.alloc is not None
        u = self.alloc[3].copy()
        uw = self.S.uw
        u[4:7] = uw[0], uw[1], uw[2]
        return u

    def _y(self) -> FloatArray:
        """The rows the integrator carries (:func:`make_rhs`: the thrusts only with lag)."""
        return self.S.y if self.F.lag else self.S.y[:21]

    def _step(self, t_next: float) -> None:
        """``Airframe.step`` of every run from the session time to ``t_next``."""
        P, F, S = self.P, self.F, self.S
        dt = t_next - self.t
        if self.alloc is None:
            self.alloc = self._allocate()
        _, sat, T_sum, _ = self.alloc
        if self.live is None:
            S.sat |= sat
            S.T_app = T_sum
        else:  # a completing run only counts the steps simulate() takes before its end
            live = self.t < self.live - TIME_TOL
            S.sat |= sat & live
            S.T_app = np.where(live, T_sum, S.T_app)
        t_end = self.t_air + dt
        if F.wind:
            self._wind(self.t_air, t_end)
        y = self._y()
        k1 = self.k1  # the tick's d_true evaluation; the wind input may have been redrawn since
        if k1 is not None and F.wind:
            k1[18:21] = S.uw - np.array(P.rc.rate) * y[18:21]
        self.k1 = None
        hs: float | FloatArray = dt
        if F.wind:
            hw = t_end - self.t_air
            hs = np.where(P.w_on, hw, dt) if hw != dt else dt
        yn = rk4(self.rhs, y, self._inputs(), hs, k1, ROWS)
        if F.lag:
            S.y = yn
        else:  # the held thrusts (rows 21-25) stay
            S.y[:21] = yn
        _post(P, S.y)
        on = P.floor & (S.y[2] > 0.0)
        new = on & ~S.on_floor
        if ROWS.any(new):  # VehicleSession.contacts
            if self.live is not None:
                new &= self.t < self.live - TIME_TOL
            for j in np.flatnonzero(new).tolist():
                self.meta[int(S.orig[j])]["floor_contacts"].append((t_next, float(S.y[5, j])))
        S.on_floor = on
        self.t_air = t_end
        self.t = t_next

    def _tick(self, k: int, t: float, *, again: bool = False) -> bool:
        """One controller update of ``simulate()`` at ``t``; False when no run is left.

        ``again``: the same tick once more after runs were handed to ``simulate()`` (their
        frames are taken already)."""
        if self.mocap and not again:
            self._pop_frames(t)
            # the failsafe: NOMINAL while the newest accepted pose is fresh; the batch flies
            # NOMINAL only, a run leaving it is handed to simulate() (see simulate_batch)
            age = t - self.E.stamp
            leave = ~np.isnan(self.E.stamp) & ((age > self.P.fs_disarm) | (age > self.P.fs_stale))
            if ROWS.any(leave):
                for j in np.flatnonzero(leave).tolist():
                    o = int(self.S.orig[j])
                    self.rerun[o] = (f"the failsafe leaves NOMINAL at t={t:.3f}s (pose age "
                                     f"{age[j]:.3f} s); the batch flies NOMINAL only")
                    self.rows[o] = 0
                self._compact(np.flatnonzero(~leave))
                if self.S.orig.size == 0:
                    return False
        P, S = self.P, self.S
        y = S.y
        R_t = y[6:15].reshape(3, 3, -1)  # the true state, logged
        has: BoolArray | None = None  # None: every run has a state
        if self.mocap:
            E = self.E
            # estimate(t): the differences, or the filters predicted to the tick
            p, v, Rx, Om = (E.p, E.v, E.R, E.Omega) if self.K is None else \
                self.K.estimate(t, E)
            if ROWS.any(np.isnan(E.stamp)):  # no accepted pose yet: the stack commands nothing
                has = ~np.isnan(E.stamp)
                p = np.where(has, p, y[0:3])  # (evaluated, then replaced by zero thrust)
                v = np.where(has, v, y[3:6])
                Rx = np.where(has, Rx, y[6:15])
                Om = np.where(has, Om, y[15:18])
            R = Rx.reshape(3, 3, -1)
        else:
            p, v, R, Om = y[0:3], y[3:6], R_t, y[15:18]
        pd, vd, ad, yaw_d = self._references(t)
        # ---------------- controller (NNAdaptiveController.step, the same kernels) ----------
        Rl = list(R.reshape(9, -1))
        Ol = [Om[0], Om[1], Om[2]]
        zp_, zv_, nu_ = tracking_errors(P.law, Rl, p, v, Ol, pd, vd)
        zp = np.array(zp_)
        nu = np.array(nu_)
        # the network in its series representation (module docstring)
        s = np.einsum("jb,jb->b", P.c, nu)
        nn = np.einsum("jb,jb->b", nu, nu)
        L = 2.0 * s * P.inv_s2
        E_ = np.exp(-nn * P.inv_s2)
        absL = np.abs(L)
        if float(absL.max()) > self.L_ok:
            self._grow(absL, nn)
            S = self.S
        ratios = np.empty((self.N, y.shape[1]))
        ratios[0] = E_
        ratios[1:] = L * self.inv_m
        ee = np.cumprod(ratios, axis=0)  # E L^m / m!
        G = np.einsum("lbm,mb->lb", self.H, ee)  # E (Q e)
        dh = np.einsum("lrb,lb->rb", S.C, G)  # theta_hat^T W
        ww = np.einsum("mb,mb->b", ee, G)  # W . W
        w_, e_ = bracket_terms(P.law, Rl, Ol, zp_, zv_, dh, S.psi, ad, ROWS)
        e = np.array(e_)
        u = np.einsum("ijb,jb->ib", P.M, np.array(w_))  # eq. (12)
        gd = yaw_rate_term(Rl, Ol, yaw_d, P.yaw_hold, P.k_yaw, ROWS)
        J = P.law.J
        Tcmd = u[0]
        tau = u[1:4].copy()
        tau[2] = u[3] - P.k_gamma * gd * J[2]
        # ---------------- the output guard (guards.guarded_step) ----------------
        bad = ~np.isfinite(Tcmd + tau[0] + tau[1] + tau[2])
        if has is not None:
            bad &= has
        if ROWS.any(bad):  # the guard substitutes the failsafe's command: simulate() flies it
            for j in np.flatnonzero(bad).tolist():
                o = int(self.S.orig[j])
                self.rerun[o] = (f"the law's command is not finite at t={t:.3f}s (the guard "
                                 "substitutes it); the batch flies finite commands only")
                self.rows[o] = 0
            self._compact(np.flatnonzero(~bad))
            return bool(self.S.orig.size) and self._tick(k, t, again=True)
        T_c, *tc = clamp_wrench(Tcmd, tau[0], tau[1], tau[2], P.T_lim, P.tau_lim, ROWS)
        tau_c = np.array(tc)
        keep = (T_c == Tcmd) & (tau_c == tau).all(axis=0)  # anti-windup: no update if clamped
        S.n_clamped += ~keep if has is None else ~keep & has
        if has is not None:  # before the first pose: zero thrust, no update
            keep &= has
            T_c = np.where(has, T_c, 0.0)
            tau_c = np.where(has, tau_c, 0.0)
        xx_k, psi_k = S.xx, S.psi  # the law's diagnostics describe the state it commanded from
        # ---------------- adaptation (NNAdaptiveController._adapt, the same kernels) --------
        if not ROWS.all(np.abs(e) < ABSURD):
            e = saturate(e, ROWS)
        th = np.tanh(e / P.law.eps)
        xx = S.xx
        a_k, b_k, new2, _, _ = theta_update(P.ak, xx, e, dh, ww, P.hK, ROWS)
        keep_all = ROWS.all(keep)
        if not keep_all:  # the identity update where the guard clamped (exactly)
            a_k = np.where(keep, a_k, 1.0)
            b_k = np.where(keep, b_k, 0.0)
            new2 = np.where(keep, new2, xx)
        C = S.C
        C *= a_k
        C += ee[:, None, :] * b_k
        psi = S.psi
        n0, n1, n2, _ = psi_update(P.ak, psi, e, th, P.dtKpsi, ROWS)
        npsi = np.array([n0, n1, n2])
        if not keep_all:
            npsi = np.where(keep, npsi, psi)
        if self.const_any:
            new2 = np.where(P.const, C[0] * C[0], new2)
        S.xx = new2
        S.psi = npsi
        Tcmd, tau = T_c, tau_c
        # ---------------- set_command; the applied command (plus the board's torque) ---------
        S.cT, S.ctau = Tcmd, tau
        if self.K is not None:  # ControlLoop._emit: the command sent
            self.K.observe(t, Tcmd, tau, has)
        self.alloc = self._allocate()
        S.sat = np.zeros(y.shape[1], dtype=bool)
        # ---------------- d_true: lumped_disturbance() w.r.t. the controller's model -------
        k1 = ROWS.stack(self.rhs(self._y(), self._inputs()))  # the next step's stage 1
        self.k1 = k1
        tau_a = tau + S.tb
        d_true = np.array(disturbance_terms(k1[3:6], k1[15:18], y[6:15], y[15:18], Tcmd,
                                            tau_a[0], tau_a[1], J, P.mass, P.law.dl,
                                            P.law.g))
        # ---------------- log (the true state) ----------------
        p_t = y[0:3]
        err = p_t - pd
        err_n = np.sqrt(err[0] * err[0] + err[1] * err[1] + err[2] * err[2])
        if k % self.log_every == 0:
            j, c = self.row, self.cols
            live = 1.0 if has is None else has  # zero diagnostics before the first pose
            psi_n = np.sqrt(psi_k[0] * psi_k[0] + psi_k[1] * psi_k[1] + psi_k[2] * psi_k[2])
            for name, val in (  # (a reference shared by the runs broadcasts: (1, 3))
                    ("p", p_t), ("v", y[3:6]), ("R", y[6:15]), ("Omega", y[15:18]),
                    ("p_d", pd), ("T", Tcmd), ("tau", tau),
                    ("v_d", vd), ("d_true", d_true),
                    ("a_d", ad), ("d_hat", dh * live),
                    ("z_p", zp * live), ("theta_norms", np.sqrt(xx_k) * live),
                    ("psi_norm", psi_n * live)):
                self.big[name][j, c] = val.T
            self.big_t[j] = t
            self.row = j + 1
        # ---------------- divergence (simulate() breaks after logging the row) ----------
        # err_n <= div is False for nan too
        ok = err_n <= P.div
        if not ROWS.all(ok):
            finite = np.isfinite(err_n)
            diverged = finite & (err_n > P.div)
            nonfinite = np.flatnonzero(~finite)
            far = np.flatnonzero(diverged)
            self._finish(nonfinite, ExitStatus.NONFINITE,
                         [f"non-finite state at t={t:.3f}s"] * nonfinite.size)
            self._finish(far, ExitStatus.DIVERGED, [
                f"position error {err_n[b]:.2f} m > {P.div[b]} m at t={t:.3f}s"
                for b in far.tolist()])
            self._compact(np.flatnonzero(~(~finite | diverged)))
        return bool(self.S.orig.size)

    def _wind(self, t_air: float, t_end: float) -> None:
        """Draw the wind samples due at ``t_air`` (Airframe.step) and update the inputs."""
        P, S = self.P, self.S
        tol = 1e-9  # quadnn_core.airframe.model._TIME_TOL
        if t_air >= self.t_wind_next - tol:
            due = np.flatnonzero(P.w_on & (t_air >= S.t_next_w - tol))
            # every run due (the common case: one sample time): slices, not gathers
            ix: slice | IntArray = slice(None) if due.size == S.t_next_w.size else due
            cnt = S.w_cnt[ix]
            S.wd[:, ix] = self.w_tab[due, cnt].T
            S.w_cnt[ix] = cnt + 1
            Ts = P.Ts[ix]
            tn = S.t_next_w[ix] + Ts
            late = tn <= t_air + tol
            while late.any():
                tn = np.where(late, tn + Ts, tn)
                late = tn <= t_air + tol
            S.t_next_w[ix] = tn
            for b in due[S.w_cnt[ix] >= self.w_block].tolist():
                self._refill(b)
            ts = tn - Ts
            wc = P.wc if isinstance(ix, slice) else _take(P.wc, due)
            fan = (wc.fan_on - tol <= ts) & (ts < wc.fan_off - tol)
            S.uw[:, ix] = wind_input(S.wd[:, ix], fan, wc, ROWS)
            self.t_wind_next = float(S.t_next_w[P.w_on].min())
        if self.t_wind_next < t_end - tol:
            raise RuntimeError("simulate_batch: a wind sample boundary fell inside an "
                               "integrator step (check_run should have refused this run)")


def _unspawned_copy(rng: np.random.Generator) -> np.random.Generator:
    """A generator whose ``spawn`` gives the children ``rng.spawn`` gives now (the rerun's)."""
    ss = rng.bit_generator.seed_seq
    if not isinstance(ss, np.random.SeedSequence):
        return rng  # cannot spawn: simulate() will say so
    fresh = np.random.SeedSequence(ss.entropy, spawn_key=ss.spawn_key, pool_size=ss.pool_size,
                                   n_children_spawned=ss.n_children_spawned)
    return np.random.Generator(type(rng.bit_generator)(fresh))
