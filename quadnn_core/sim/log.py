"""Typed log of one closed-loop run (NED inertial, FRD body, SI units)."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class ExitStatus(enum.Enum):
    """How a run ended."""

    COMPLETED = "completed"
    DIVERGED = "diverged"  # position error beyond SimConfig.divergence_error
    NONFINITE = "nonfinite"  # the controller or the airframe produced NaN/inf


@dataclass
class SimLog:
    """One row per controller update (the controller rate).

    Attributes
    ----------
    t : (N,) s.
    p, v : (N, 3) CoM position (m) and velocity (m/s), NED.
    R : (N, 3, 3) body->NED rotation.
    Omega : (N, 3) body rate, rad/s (FRD).
    p_d, v_d, a_d : (N, 3) reference position, velocity, acceleration (NED).
    T : (N,) commanded collective thrust, N;  tau : (N, 3) commanded body torque, N m.
    T_applied : (N,) collective thrust the rotors produced after clipping, N.
    saturated : (N,) whether any rotor was clipped during the step after this update.
    d_hat : (N, 3) NN output ``theta_hat^T W`` (m/s^2); zeros for controllers without one.
    d_true : (N, 3) true lumped disturbance ``d`` of eq. (8) w.r.t. the controller's model.
    z_p : (N, 3) virtual-point position error, m.
    theta_norms : (N, 3) column norms of ``theta_hat``;  psi_norm : (N,) ``||psi_hat||``.
    mode : (N,) failsafe state at the update: 0 nominal, 1 hold (descent), 2 disarmed.
    phase : (N,) flight phase at the update (index in :class:`~quadnn_core.control.phases.
        Phase`, 0 idle ... 5 land); -1 without a commander (a fixed trajectory).
    status : exit status;  message : human-readable reason when not COMPLETED.
    """

    t: FloatArray
    p: FloatArray
    v: FloatArray
    R: FloatArray
    Omega: FloatArray
    p_d: FloatArray
    v_d: FloatArray
    a_d: FloatArray
    T: FloatArray
    tau: FloatArray
    T_applied: FloatArray
    saturated: BoolArray
    d_hat: FloatArray
    d_true: FloatArray
    z_p: FloatArray
    theta_norms: FloatArray
    psi_norm: FloatArray
    mode: NDArray[np.int8]
    status: ExitStatus = ExitStatus.COMPLETED
    message: str = ""
    controller: str = ""
    meta: dict[str, object] = field(default_factory=dict)
    phase: NDArray[np.int8] = field(default_factory=lambda: np.zeros(0, dtype=np.int8))

    @staticmethod
    def allocate(n: int) -> SimLog:
        """Preallocated log of ``n`` rows (trimmed with :meth:`trim`)."""
        def z3() -> FloatArray:
            return np.zeros((n, 3))

        return SimLog(
            t=np.zeros(n), p=z3(), v=z3(), R=np.zeros((n, 3, 3)), Omega=z3(), p_d=z3(),
            v_d=z3(), a_d=z3(), T=np.zeros(n), tau=z3(), T_applied=np.zeros(n),
            saturated=np.zeros(n, dtype=bool), d_hat=z3(), d_true=z3(), z_p=z3(),
            theta_norms=z3(), psi_norm=np.zeros(n), mode=np.zeros(n, dtype=np.int8),
            phase=np.full(n, -1, dtype=np.int8),
        )

    def trim(self, n: int) -> None:
        """Keep the first ``n`` rows."""
        for name in LOG_ARRAYS:
            setattr(self, name, getattr(self, name)[:n])

    @property
    def error_norm(self) -> FloatArray:
        """``||p_Q - p_d||`` per row, m."""
        return np.asarray(np.linalg.norm(self.p - self.p_d, axis=1))


#: The per-row arrays of a :class:`SimLog`.
LOG_ARRAYS = ("t", "p", "v", "R", "Omega", "p_d", "v_d", "a_d", "T", "tau", "T_applied",
              "saturated", "d_hat", "d_true", "z_p", "theta_norms", "psi_norm", "mode", "phase")

CSV_COLUMNS = (
    "t", "x", "y", "z", "x_d", "y_d", "z_d", "vx", "vy", "vz", "vx_d", "vy_d", "vz_d",
    "qx", "qy", "qz", "qw", "Omega_x", "Omega_y", "Omega_z", "T", "tau_x", "tau_y", "tau_z",
    "T_applied", "saturated", "d_hat_x", "d_hat_y", "d_hat_z", "d_x", "d_y", "d_z",
    "theta_norm_1", "theta_norm_2", "theta_norm_3", "psi_norm",
)


def write_csv(log: SimLog, path: str) -> None:
    """Write the log as CSV with a header (:data:`CSV_COLUMNS`; NED, SI units).

    The attitude is the body->NED quaternion ``[x, y, z, w]``.
    """
    from quadnn_core.so3 import rot_to_quat

    q = np.array([rot_to_quat(R) for R in log.R]) if len(log.t) else np.zeros((0, 4))
    cols = np.column_stack([
        log.t, log.p, log.p_d, log.v, log.v_d, q, log.Omega, log.T, log.tau, log.T_applied,
        log.saturated.astype(float), log.d_hat, log.d_true, log.theta_norms, log.psi_norm,
    ])
    np.savetxt(path, cols, delimiter=",", header=",".join(CSV_COLUMNS), comments="",
               fmt="%.9g")
