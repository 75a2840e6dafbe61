"""Figures from simulation logs (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from quadnn_core.metrics import moving_average
from quadnn_core.sim import SimLog


def plot_fig4(log: SimLog, path: Path, *, title: str = "", ss_start: float = 30.0) -> None:
    """The paper's Fig. 4 (NN output vs true lumped disturbance, per axis) plus ``||p - p_d||``.

    The true ``d`` is drawn raw (light) and with a 1 s moving average (dark), since the wind
    makes it noisy at the controller rate.
    """
    t = log.t
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    n = max(1, round(1.0 / dt))
    d_s = moving_average(log.d_true, n)
    for i, name in enumerate("xyz"):
        ax = axes[i]
        ax.plot(t, log.d_true[:, i], color="0.8", lw=0.5, label="d (true)")
        ax.plot(t, d_s[:, i], color="k", lw=1.0, label="d, 1 s average")
        ax.plot(t, log.d_hat[:, i], color="tab:red", lw=1.0, label=r"$\hat d=\hat\theta^T W$")
        ax.set_ylabel(f"$d_{name}$ (m/s$^2$)")
        ax.grid(alpha=0.3)
        lo, hi = np.percentile(np.concatenate([d_s[:, i], log.d_hat[:, i]]), [0.5, 99.5])
        pad = 0.3 * (hi - lo) + 1e-3
        ax.set_ylim(lo - pad, hi + pad)
    axes[0].legend(loc="upper right", fontsize=8, ncol=3)
    err = log.error_norm
    axes[3].plot(t, 100.0 * err, color="tab:blue", lw=1.0)
    axes[3].axvline(ss_start, color="0.5", ls="--", lw=0.8)
    ss = err[t >= ss_start]
    if ss.size:
        axes[3].axhline(100.0 * ss.mean(), color="tab:green", lw=0.8,
                        label=f"steady-state mean {100.0 * ss.mean():.2f} cm")
        axes[3].legend(loc="upper right", fontsize=8)
        axes[3].set_ylim(0, max(3.0 * 100.0 * float(ss.max()), 1.0))
    axes[3].set_ylabel(r"$\|p_Q - p_d\|$ (cm)")
    axes[3].set_xlabel("t (s)")
    axes[3].grid(alpha=0.3)
    fig.suptitle(title or f"{log.controller}: NN output vs lumped disturbance (cf. paper Fig. 4)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_error_norms(series: dict[str, list[tuple[list[float], list[float]]]], path: Path, *,
                     title: str = "") -> None:
    """Overlay ``||p_Q - p_d||`` of every run, one colour per controller."""
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for i, (ctrl, runs) in enumerate(series.items()):
        color = f"C{i}"
        for j, (t, e) in enumerate(runs):
            ax.plot(t, 100.0 * np.asarray(e), color=color, lw=0.8, alpha=0.7,
                    label=ctrl if j == 0 else None)
    # Scale to the runs that stayed bounded, so one diverged run does not flatten the rest.
    tops = []
    for runs in series.values():
        for t, e in runs:
            late = np.asarray(e)[np.asarray(t) >= 5.0]
            if late.size and np.isfinite(late).all() and late.max() < 2.0:
                tops.append(float(np.percentile(late, 99)))
    ax.set_xlabel("t (s)")
    ax.set_ylabel(r"$\|p_Q - p_d\|$ (cm)")
    ax.set_ylim(0, 100.0 * 1.5 * max(tops) if tops else None)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
