"""One closed-loop :func:`simulate`: airframe + controller + reference, fixed-step.

The airframe integrates at ``AirframeParams.integrator_rate`` (RK4). Events fall on exact times:
the controller every integrator step (``control_rate = 0``, the paper's simulation path) or every
``1 / control_rate`` seconds with a zero-order hold; mocap frames every ``1 / mocap.rate``; the
flight board (if enabled) every ``1 / board.rate``. The integrator steps from event to event, so
a 45 Hz command and a 100 Hz frame land at their own instants, not at the nearest 1 ms.

The controller side is the control stack every runner flies
(:class:`~quadnn_core.control.loop.ControlLoop`: estimator, failsafe, guarded law with
anti-windup, reference origin), fed the true state (``ideal``) or the mocap model's stamped poses
(``mocap``: noise, latency, dropouts, outliers, turned into a full state by finite differences).
Before the stack has a state (the first frame not yet arrived) the vehicle gets zero thrust.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from quadnn_core.airframe import Airframe, AirframeState
from quadnn_core.config import ConfigError, param
from quadnn_core.control.loop import ControlLoop, TickOutput
from quadnn_core.control.mission import MissionRunner, Step
from quadnn_core.control.phases import Commander, Phase, PhaseParams
from quadnn_core.control.settings import LoopParams
from quadnn_core.controllers.base import Controller
from quadnn_core.controllers.nn_config import VehicleModel
from quadnn_core.estimation import EstimatorParams
from quadnn_core.failsafe import FailsafeParams, Mode
from quadnn_core.faults import FaultSchedule
from quadnn_core.guards import OutputLimits
from quadnn_core.ops import Comps
from quadnn_core.sensing import MocapParams, MocapSensor
from quadnn_core.sim.log import ExitStatus, SimLog
from quadnn_core.sim.session import TIME_TOL, VehicleSession
from quadnn_core.so3 import rot_to_quat
from quadnn_core.trajectories import Trajectory
from quadnn_core.types import Command

#: Sim time (s) between two calls of :func:`simulate`'s ``progress``.
PROGRESS_PERIOD = 0.5

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SimConfig:
    """Run settings of :func:`simulate`."""

    duration: float = param(60.0, unit="s", lo=0.0, lo_open=True, doc="simulated time")
    control_rate: float = param(
        0.0, unit="Hz", lo=0.0, doc="controller update rate; 0 = every integrator step"
    )
    initial_position: tuple[float, float, float] = param(
        (1.0, 1.0, -0.5), unit="m", doc="p_Q(0), NED (Table I)"
    )
    initial_velocity: tuple[float, float, float] = param(
        (0.0, 0.0, 0.0), unit="m/s", doc="v_Q(0), NED"
    )
    divergence_error: float = param(
        10.0, unit="m", lo=0.0, lo_open=True,
        doc="stop the run as DIVERGED when ||p_Q - p_d|| exceeds this",
    )
    sensing: str = param(
        "ideal", choices=("ideal", "mocap"),
        doc="ideal: the controller reads the true state; mocap: stamped poses from the mocap "
            "model, velocities and body rates by finite differences (the experimental path)",
    )
    mocap: MocapParams = dataclasses.field(default_factory=MocapParams)
    estimator: EstimatorParams = dataclasses.field(default_factory=EstimatorParams)
    failsafe: FailsafeParams = dataclasses.field(default_factory=FailsafeParams)
    limits: OutputLimits = dataclasses.field(default_factory=OutputLimits)

    def __post_init__(self) -> None:
        if self.control_rate < 0.0:
            raise ConfigError("", "sim.control_rate", "expected >= 0")


def lumped_disturbance(
    airframe: Airframe, state: AirframeState, cmd: Command, nominal: VehicleModel
) -> FloatArray:
    """True lumped disturbance ``d`` of eq. (8) w.r.t. the controller's nominal model, m/s^2.

    ``d = (vdot - vdot_nom) - delta R S(e3) (Omegadot - Omegadot_nom)``, where the nominal
    accelerations are what the controller's model (mass, inertia) predicts for its own command
    and the true ones come from the airframe (clipping, aero, wind, ground effect, model error).
    With an exact model and no clipping this is ``f_d/m - delta R S(e3) J^-1 tau_d``.
    """
    k = airframe.derivative(state, cmd)
    tau = cmd.tau.tolist()
    return np.array(disturbance_terms(k[3:6], k[15:18], state.R.ravel().tolist(),
                                      state.Omega.tolist(), cmd.T, tau[0], tau[1],
                                      nominal.inertia, nominal.mass, nominal.delta,
                                      nominal.gravity))


def disturbance_terms(vdot: Comps, wdot: Comps, R: Comps,
                      Om: Comps, T: Any, tau0: Any, tau1: Any, J: Comps,
                      mass: Any, dl: Any, g: Any) -> tuple[Any, Any, Any]:
    """The kernel of :func:`lumped_disturbance` (floats or rows): ``d`` (3,) m/s^2 from the
    true accelerations ``vdot`` (NED), ``wdot`` (body), ``R`` row-major, ``O``, the command."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    o0, o1, o2 = Om
    j0, j1, j2 = J
    a = T / mass
    # Omegadot_nom = J^-1 (tau - Omega x J Omega); only its first two components enter S(e3)
    dw0 = wdot[0] - (tau0 - (o1 * j2 * o2 - o2 * j1 * o1)) / j0
    dw1 = wdot[1] - (tau1 - (o2 * j0 * o0 - o0 * j2 * o2)) / j1
    # eq. (8): d = (vdot - vdot_nom) - delta R S(e3) dOmega;  S(e3) dOmega = [-dw1, dw0, 0]
    return (vdot[0] + a * r02 - dl * (-r00 * dw1 + r01 * dw0),
            vdot[1] + a * r12 - dl * (-r10 * dw1 + r11 * dw0),
            vdot[2] + a * r22 - g - dl * (-r20 * dw1 + r21 * dw0))


def simulate(
    airframe: Airframe,
    controller: Controller,
    trajectory: Trajectory,
    config: SimConfig,
    rng: np.random.Generator,
    *,
    nominal: VehicleModel | None = None,
    faults: FaultSchedule | None = None,
    mission: Sequence[Step] | None = None,
    phases: PhaseParams | None = None,
    progress: Callable[[float], None] | None = None,
    link: Callable[[float, TickOutput | None, Command], Command] | None = None,
) -> SimLog:
    """Fly ``trajectory`` with ``controller`` on ``airframe`` for ``config.duration`` seconds.

    Parameters
    ----------
    airframe : the true vehicle (its params set the integrator rate and the flight board).
    controller : any :class:`~quadnn_core.controllers.base.Controller`; it is stepped in place.
    trajectory : reference; ``sample(t)`` gives p_d and its derivatives.
    config : run settings (rates, sensing, initial state).
    rng : the run's random generator, the only source of randomness. Independent child
        streams are spawned from it for each random process (wind, then mocap), so adding a
        new one never changes the wind a seed produces.
    nominal : the controller's model, for logging the true lumped disturbance ``d``
        (defaults to ``controller.config.model`` when the controller has one).
    faults : injected faults (:mod:`quadnn_core.faults`). On the mocap path the stale-pose
        failsafe (:mod:`quadnn_core.failsafe`) runs as it does in the controller node.
    mission : a commanded flight (:mod:`quadnn_core.control.mission`) with the flight phases
        of :mod:`quadnn_core.control.phases` (``phases``: their limits); ``trajectory`` is
        then the one a ``track`` step names by its ``name``. The run ends
        ``MISSION_TAIL`` s after the mission is done (or fails: ``meta["mission"]``).
    progress : called with the sim time (s) every :data:`PROGRESS_PERIOD` of it (a CLI's bar).
    link : the path from the stack to the vehicle, called at each tick with ``(t, out,
        command)``; it returns the command the vehicle holds from ``t`` on (default: the
        stack's ``command`` itself). The log keeps the stack's command (as a bag keeps
        ``/cmd/wrench``); ``T_applied`` is what the rotors gave. A flight-stack test double
        goes here: the tick's output is sent over the stack's transport and the double's rate
        loop answers (its gains are the airframe's ``board.rate_damping``).

    Returns
    -------
    SimLog with one row per controller update (the state logged is the true one) and the exit
    status. ``meta`` holds the estimator's rejection counts on the mocap path and the
    ``floor_contacts``: ``(t s, v_z m/s)`` of each touchdown (the integrator step that reached
    the floor; a run that starts on the floor records its landings only).
    """
    if nominal is None:
        nominal = controller.model
    params = airframe.params
    h = 1.0 / params.integrator_rate
    duration = config.duration
    if config.control_rate == 0.0:
        ctrl_period = h
    else:
        ctrl_period = 1.0 / config.control_rate
        if ctrl_period < h * (1.0 - 1e-9):
            raise ConfigError(
                "", "sim.control_rate",
                f"{config.control_rate} Hz is faster than the integrator "
                f"({params.integrator_rate} Hz)",
            )
    mocap = config.sensing == "mocap"
    faults = faults or FaultSchedule()
    commander = None if mission is None else Commander(
        phases or PhaseParams(), nominal.mass * nominal.gravity,
        {trajectory.name: trajectory})
    loop = ControlLoop(controller, trajectory, LoopParams(
        config.estimator, config.failsafe, config.limits, 1.0 / ctrl_period),
        reference_origin=0.0, fp_warnings_ignored=True, commander=commander)
    runner = None if mission is None else MissionRunner(mission, loop.request)
    t_end = math.inf
    phase_log: list[tuple[float, str, str, str]] = []
    session = VehicleSession(
        airframe,
        airframe.initial_state(np.array(config.initial_position),
                               v0=np.array(config.initial_velocity)),
        rng, MocapSensor(faults.mocap_params(config.mocap)) if mocap else None, faults,
    )
    n_rows = math.ceil(duration / ctrl_period) + 2
    log = SimLog.allocate(n_rows)
    log.controller = controller.name
    transitions: list[tuple[float, str, str, str]] = []
    idle = Command(0.0, np.zeros(3))
    row = 0
    status, message = ExitStatus.COMPLETED, ""
    k_ctrl = 0
    next_progress = 0.0
    # one errstate for the whole flight (entering one costs microseconds): a non-finite
    # command is replaced by the guard and a non-finite state ends the run
    with np.errstate(all="ignore"):
        while True:
            t = k_ctrl * ctrl_period
            if t >= duration - TIME_TOL or t >= t_end:
                break
            if progress is not None and t >= next_progress:
                progress(t)
                next_progress = t + PROGRESS_PERIOD
            session.advance_to(t)
            _close_row(log, row, session)
            truth = session.state.vehicle_view()
            if mocap:
                for smp in session.frames_available(t):
                    loop.on_pose(t, smp.stamp, smp.p, rot_to_quat(smp.R))
            else:
                loop.on_state(t, truth)
            n_seen, n_phase_seen = loop.n_transitions, loop.n_phase_transitions
            if runner is not None and commander is not None:
                runner.poll(t, commander.phase)
                if t_end == math.inf and (runner.done or runner.failed):
                    t_end = t + MISSION_TAIL
            out = loop.tick(t)
            loop.events.clear()  # counted in the loop; a simulation logs no lines
            if loop.n_phase_transitions > n_phase_seen:
                new_ph = list(loop.phase_transitions)[n_phase_seen - loop.n_phase_transitions:]
                phase_log += [(tr.t, tr.old.value, tr.new.value, tr.reason) for tr in new_ph]
            if loop.n_transitions > n_seen:
                new = list(loop.transitions)[n_seen - loop.n_transitions:]
                transitions += [(tr.t, tr.old.value, tr.new.value, tr.reason) for tr in new]
            cmd = idle if out is None else out.command  # logged: the law's SI command
            session.set_command(cmd if link is None else link(t, out, cmd))
            ref = trajectory.sample(t) if out is None or out.reference is None else out.reference
            log.mode[row] = _MODE_CODE[Mode.NOMINAL if out is None else out.mode]
            if out is not None and out.phase is not None:
                log.phase[row] = _PHASE_CODE[out.phase]
            k_ctrl += 1
            log.t[row] = t
            log.p[row] = truth.p
            log.v[row] = truth.v
            log.R[row] = truth.R
            log.Omega[row] = truth.Omega
            log.p_d[row] = ref.p
            log.v_d[row] = ref.v
            log.a_d[row] = ref.a
            log.T[row] = cmd.T
            log.tau[row] = cmd.tau
            # session.airframe: a mass or rotor fault may have replaced the true airframe
            log.d_true[row] = lumped_disturbance(session.airframe, session.state,
                                                 session.applied_command(), nominal)
            diag = None if out is None else out.diagnostics
            if diag is not None:
                log.d_hat[row] = diag.d_hat
                log.z_p[row] = diag.z_p
                log.theta_norms[row] = diag.weight_norms
                log.psi_norm[row] = diag.psi_norm
            row += 1
            err = truth.p - ref.p
            err_n = math.sqrt(float(err @ err))
            if not math.isfinite(err_n):
                status = ExitStatus.NONFINITE
                message = f"non-finite state at t={t:.3f}s"
                break
            if err_n > config.divergence_error:
                status = ExitStatus.DIVERGED
                message = (f"position error {err_n:.2f} m > {config.divergence_error} m "
                           f"at t={t:.3f}s")
                break
    if status is ExitStatus.COMPLETED:
        session.advance_to(duration)
        _close_row(log, row, session)
    log.trim(row)
    log.status, log.message = status, message
    if mocap:
        log.meta["estimator_rejections"] = dict(loop.estimator.counts)
        log.meta["failsafe_transitions"] = transitions
    log.meta["guard"] = {"saturated_ticks": loop.n_sat_ticks,
                         "adaptation_skipped": loop.n_windup_skips,
                         "substituted_commands": loop.n_substituted}
    log.meta["first_fault_s"] = faults.first_time()
    log.meta["floor_contacts"] = list(session.contacts)
    if runner is not None:
        log.meta["mission"] = {"done": runner.done, "failed": runner.failed,
                               "log": runner.log}
        log.meta["phase_transitions"] = phase_log
    return log


_MODE_CODE = {Mode.NOMINAL: 0, Mode.HOLD: 1, Mode.DISARMED: 2}
_PHASE_CODE = {ph: i for i, ph in enumerate(Phase)}
#: s flown after a mission is done (or failed) before the run ends
MISSION_TAIL = 1.0


def _close_row(log: SimLog, row: int, session: VehicleSession) -> None:
    """Record what the rotors did during the hold that followed update ``row - 1``."""
    if row:
        log.saturated[row - 1] = session.saturated
        if session.last_info is not None:
            log.T_applied[row - 1] = session.last_info.T
