"""Tracking metrics shared by the CLI, the tests, comparisons and sweeps.

The paper's figure of merit is the steady-state mean position error: the mean of
``||p_Q - p_d||`` over ``t >= 30 s`` (Sec. V-C). Every statistic below is taken over that
steady-state window unless its name says otherwise.
"""

from __future__ import annotations

import math
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from quadnn_core.control.phases import Phase
from quadnn_core.sim.log import ExitStatus, SimLog

FloatArray = NDArray[np.float64]

SS_START_S = 30.0


def tracking_metrics(
    t: FloatArray,
    p: FloatArray,
    p_d: FloatArray,
    *,
    ss_start: float = SS_START_S,
    diverged: bool = False,
) -> dict[str, Any]:
    """Steady-state tracking statistics of one run.

    Parameters
    ----------
    t : (N,) s;  p, p_d : (N, 3) vehicle and reference positions, m (any common frame).
    ss_start : start of the steady-state window, s.
    diverged : whether the run ended early; a diverged run has no steady state, so its
        window statistics are ``None``.

    Returns
    -------
    dict with ``ss_mean_err_m, ss_std_err_m, ss_mean_err_xy_m, rmse_m, max_err_m`` (window
    ``t >= ss_start``), ``mean_err_m`` (whole run), ``ss_start_s``, ``duration_s``, ``diverged``.
    Values are ``None`` when the window is empty.
    """
    err = p - p_d
    norm = np.linalg.norm(err, axis=1)
    norm_xy = np.linalg.norm(err[:, :2], axis=1)
    w = t >= ss_start
    out: dict[str, Any] = {
        "ss_mean_err_m": None, "ss_std_err_m": None, "ss_mean_err_xy_m": None,
        "rmse_m": None, "max_err_m": None,
    }
    if w.any() and not diverged:
        e = norm[w]
        out.update(
            ss_mean_err_m=float(e.mean()),
            ss_std_err_m=float(e.std()),
            ss_mean_err_xy_m=float(norm_xy[w].mean()),
            rmse_m=float(math.sqrt(float(np.mean(e * e)))),
            max_err_m=float(e.max()),
        )
    out["mean_err_m"] = float(norm.mean()) if len(norm) else None
    out["ss_start_s"] = float(ss_start)
    out["duration_s"] = float(t[-1] - t[0]) if len(t) else 0.0
    out["diverged"] = bool(diverged)
    return out


def window_mean_error(t: FloatArray, p: FloatArray, p_d: FloatArray, t0: float,
                      t1: float) -> float:
    """Mean ``||p - p_d||`` over ``t0 <= t < t1`` (m); NaN if the window is empty."""
    w = (t >= t0) & (t < t1)
    if not w.any():
        return float("nan")
    return float(np.linalg.norm(p[w] - p_d[w], axis=1).mean())


def moving_average(x: FloatArray, n: int) -> FloatArray:
    """Centred moving average over ``n`` samples along axis 0 (edges use shorter windows)."""
    if n <= 1:
        return x.copy()
    c = np.cumsum(np.concatenate([np.zeros((1, *x.shape[1:])), x]), axis=0)
    half = n // 2
    idx = np.arange(len(x))
    lo = np.clip(idx - half, 0, len(x))
    hi = np.clip(idx - half + n, 0, len(x))
    cnt = (hi - lo).reshape((-1,) + (1,) * (x.ndim - 1))
    return np.asarray((c[hi] - c[lo]) / cnt)


def disturbance_correlation(
    t: FloatArray, d_hat: FloatArray, d_true: FloatArray, *, window_s: float = 1.0,
    t_start: float = 10.0,
) -> FloatArray:
    """Per-axis Pearson correlation of the NN output and the true lumped disturbance.

    Both (N, 3) signals are smoothed by a ``window_s`` moving average, then compared over
    ``t >= t_start``. Returns (3,); NaN on an axis with zero variance.
    """
    if len(t) < 3:
        return np.full(3, np.nan)
    dt = float(np.median(np.diff(t)))
    n = max(1, round(window_s / dt))
    a = moving_average(d_hat, n)
    b = moving_average(d_true, n)
    w = t >= t_start
    out = np.full(3, np.nan)
    if w.sum() < 3:
        return out
    for i in range(3):
        x, y = a[w, i] - a[w, i].mean(), b[w, i] - b[w, i].mean()
        den = math.sqrt(float(x @ x) * float(y @ y))
        if den > 0.0:
            out[i] = float(x @ y) / den
    return out


def metrics_of(log: SimLog, scenario_metrics: dict[str, Any] | None = None) -> dict[str, Any]:
    """The metrics JSON of one run (keys documented in the README).

    ``scenario_metrics`` is a scenario's ``metrics:`` block: ``ss_start`` (s, default 30),
    ``windows: {name: [t0, t1]}`` adding ``{name}_ss_mean_err_m`` for each window, and
    ``altitude_bias_window: [t0, t1]`` adding ``alt_bias_m`` (mean height above the reference,
    m; positive = flying high).
    """
    sm = scenario_metrics or {}
    diverged = log.status is not ExitStatus.COMPLETED
    m = tracking_metrics(log.t, log.p, log.p_d, ss_start=float(sm.get("ss_start", 30.0)),
                         diverged=diverged)
    for name, (t0, t1) in (sm.get("windows") or {}).items():
        e = window_mean_error(log.t, log.p, log.p_d, float(t0), float(t1))
        m[f"{name}_ss_mean_err_m"] = None if diverged or not np.isfinite(e) else e
    if "altitude_bias_window" in sm:
        t0, t1 = (float(x) for x in sm["altitude_bias_window"])
        w = (log.t >= t0) & (log.t < t1)
        # height above the reference: -(z - z_d) in NED
        m["alt_bias_m"] = float(-(log.p[w, 2] - log.p_d[w, 2]).mean()) if w.any() else None
    corr = disturbance_correlation(log.t, log.d_hat, log.d_true)
    m["d_hat_corr_xyz"] = [None if not np.isfinite(c) else float(c) for c in corr]
    dt = float(np.median(np.diff(log.t))) if len(log.t) > 1 else 0.0
    m["saturation_time_s"] = float(log.saturated.sum() * dt)
    m["max_theta_norm"] = float(log.theta_norms.max()) if len(log.t) else 0.0
    m["status"] = log.status.value
    m.update({k: v for k, v in log.meta.items() if k in ("scenario", "seed", "controller")})
    m["rejections"] = log.meta.get("estimator_rejections", {})
    # (time s, from, to, reason) per transition, as simulate() records them in the log's meta
    transitions = cast(list[Any], log.meta.get("failsafe_transitions", []))
    m["failsafe_transitions"] = transitions
    holds = [tr[0] for tr in transitions if tr[2] == "hold"]
    m["failsafe_at_s"] = holds[0] if holds else None
    t_fault = cast("float | None", log.meta.get("first_fault_s"))
    after = log.t >= float(t_fault) if t_fault is not None else np.zeros(len(log.t), dtype=bool)
    m["max_err_after_fault_m"] = float(log.error_norm[after].max()) if after.any() else None
    return m


def phase_metrics(log: SimLog) -> dict[str, dict[str, float]]:
    """Per flight phase of a commanded run (``log.phase``): its duration (s) and the mean and
    largest tracking error (m) over its rows; phases never flown, and IDLE (motors off, no
    reference flown), are left out."""
    err = log.error_norm
    out: dict[str, dict[str, float]] = {}
    dt = float(np.median(np.diff(log.t))) if len(log.t) > 1 else 0.0
    for code, phase in enumerate(Phase):
        rows = log.phase == code
        if rows.any() and phase is not Phase.IDLE:
            out[phase.value] = {"duration_s": float(rows.sum()) * dt,
                                "mean_err_m": float(err[rows].mean()),
                                "max_err_m": float(err[rows].max())}
    return out
