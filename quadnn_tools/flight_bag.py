"""A recorded flight as a :class:`~quadnn_core.sim.log.SimLog`, its metrics and its Fig. 5.

:func:`read_flight` turns a bag (read with :mod:`msg_bridge.bag`: clear errors for damaged
files and missing topics) into the log :func:`quadnn_core.sim.simulate` returns, one row per
command on ``/cmd/wrench`` (the controller's ticks), in the core's frames (NED/FRD, SI):

- vehicle state: ``/sim/ground_truth`` at the tick's stamp when the bag has it (the sim node
  publishes it at every tick); otherwise (a real flight) the mocap poses through the node's own
  estimator (:class:`~quadnn_core.estimation.PoseEstimator`, the bag's recorded estimator
  parameters when present), the state after the newest pose stamped up to the tick;
- reference position ``p_d`` from ``/quadnn/reference`` (same stamp; held from the previous
  tick if missing), ``v_d`` its central difference in time (the reference message carries no
  velocity);
- command ``T, tau`` from ``/cmd/wrench``; ``d_hat`` from ``/quadnn/disturbance_estimate`` and
  ``d_true`` from ``/sim/disturbance`` (NaN where absent); ``theta_norms`` held from the latest
  ``/quadnn/status``.

:func:`bag_metrics` is ``quadnn sim --json``'s metrics of it (window from the run description
the closed loop stores in the bag, ``quadnn_run``, else the defaults), :func:`plot_fig5` the
paper's Fig. 5.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from msg_bridge import interfaces as ifc
from msg_bridge.bag import Bag, BagError, open_bag
from msg_bridge.encoding import RUN_RECORD
from quadnn_core.sim import ExitStatus, SimLog

# the interfaces' default names, looked up in a bag under any one namespace (in_bag)
POSE, WRENCH, REFERENCE = ifc.POSE.name, ifc.WRENCH.name, ifc.REFERENCE.name
TRUTH, D_TRUE, D_HAT, STATUS = (ifc.GROUND_TRUTH.name, ifc.DISTURBANCE.name,
                                ifc.DISTURBANCE_ESTIMATE.name, ifc.STATUS.name)


def in_bag(bag: Bag, name: str) -> str:
    """The recorded topic a default name denotes (``/mocap/pose``, ``/uav1/mocap/pose``);
    its root-namespace name when the bag has none. BagError if several namespaces have it."""
    try:
        return ifc.find_topic(bag.topics(), name) or ifc.resolve(name)
    except ValueError as exc:
        raise BagError(bag.path, str(exc), name) from None


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def run_description(bag: Bag) -> dict[str, Any]:
    """The ``quadnn_run`` metadata (scenario, controller, seed, duration, metrics window),
    values decoded from JSON where they are JSON; {} if absent."""
    out: dict[str, Any] = {}
    for k, v in bag.metadata.get(RUN_RECORD, {}).items():
        try:
            out[k] = json.loads(v)
        except ValueError:
            out[k] = v
    return out


def _estimated_states(bag: Bag, stamps: list[int]) -> dict[int, Any]:
    """Mocap poses through the node's estimator: the state at each stamp (ns)."""
    from msg_bridge.messages import pose_from_msg
    from quadnn_core.estimation import EstimatorParams, PoseEstimator
    from quadnn_tools.replay import recorded_parameters

    params = EstimatorParams()
    ned = False
    try:
        values, _ = recorded_parameters(bag)
        from quadnn_core.config import from_mapping, specs

        params = from_mapping(EstimatorParams, {
            s.key: values[f"estimator.{s.key}"] for s in specs(EstimatorParams)
            if f"estimator.{s.key}" in values}, source=str(bag.path))
        ned = bool(values.get("mocap_is_ned", False))
    except BagError:
        pass
    est = PoseEstimator(params)
    poses = sorted(bag.messages([in_bag(bag, POSE)]), key=lambda m: (m.publish_time, m.index))
    out: dict[int, Any] = {}
    j = 0
    for s in stamps:
        while j < len(poses) and poses[j].publish_time <= s:
            stamp, p, q = pose_from_msg(bag.decode(poses[j]), ned=ned)
            est.update(stamp, p, q)
            j += 1
        state = est.estimate()
        if state is not None:
            out[s] = state
    return out


def read_flight(path: Path | str) -> tuple[SimLog, dict[str, int]]:
    """The flight in ``path`` as a SimLog, and the message count per topic.

    Raises :class:`~msg_bridge.bag.BagError` for a damaged bag or one without the commands or
    any vehicle state (neither ground truth nor mocap poses).
    """
    from msg_bridge.messages import (
        odometry_from_msg,
        pose_from_msg,
        vector_from_msg,
        wrench_from_msg,
    )

    bag = open_bag(path)
    counts = bag.counts()
    pose_t, wrench_t, ref_t, truth_t, d_true_t, d_hat_t, status_t = (
        in_bag(bag, n) for n in (POSE, WRENCH, REFERENCE, TRUTH, D_TRUE, D_HAT, STATUS))
    bag.require(wrench_t, "the controller's commands: one row per command")
    cmds: dict[int, Any] = {}
    for m in bag.messages([wrench_t]):
        _t, cmd = wrench_from_msg(bag.decode(m))
        cmds[m.publish_time] = cmd
    stamps = sorted(cmds)
    if counts.get(truth_t, 0):
        truth = {m.publish_time: odometry_from_msg(bag.decode(m))[1]
                 for m in bag.messages([truth_t])}
        source = "ground truth"
    elif counts.get(pose_t, 0):
        truth = _estimated_states(bag, stamps)
        source = "mocap (estimator)"
    else:
        bag.require(truth_t, f"the vehicle state (or mocap poses on {pose_t})")
        raise AssertionError("unreachable")
    ref = {m.publish_time: pose_from_msg(bag.decode(m))[1] for m in bag.messages([ref_t])} \
        if counts.get(ref_t, 0) else {}

    def vectors(topic: str) -> dict[int, np.ndarray]:
        if not counts.get(topic, 0):
            return {}
        return {m.publish_time: vector_from_msg(bag.decode(m))[1] for m in bag.messages([topic])}

    d_true, d_hat = vectors(d_true_t), vectors(d_hat_t)
    theta: list[tuple[int, list[float]]] = []
    for m in bag.messages([status_t]) if counts.get(status_t, 0) else ():
        for st in bag.decode(m).status:
            kv = {v.key: v.value for v in st.values}
            if "theta_norms" in kv:
                try:
                    theta.append((m.publish_time, [float(x) for x in
                                                   kv["theta_norms"].strip("[]").split(",")]))
                except ValueError:
                    pass
    rows = [s for s in stamps if s in truth]
    log = SimLog.allocate(len(rows))
    theta.sort()
    j, current = 0, [0.0, 0.0, 0.0]
    p_d = np.full(3, np.nan)
    for i, s in enumerate(rows):
        x = truth[s]
        log.t[i] = s * 1e-9
        log.p[i], log.v[i], log.R[i], log.Omega[i] = x.p, x.v, x.R, x.Omega
        p_d = ref.get(s, p_d)
        log.p_d[i] = p_d
        log.T[i], log.tau[i] = cmds[s].T, cmds[s].tau
        log.d_true[i] = d_true.get(s, np.full(3, np.nan))
        log.d_hat[i] = d_hat.get(s, np.full(3, np.nan))
        while j < len(theta) and theta[j][0] <= s:
            current = theta[j][1]
            j += 1
        log.theta_norms[i] = [*current, 0.0, 0.0, 0.0][:3]
    if len(rows) > 1:
        log.v_d[:] = np.gradient(log.p_d, log.t, axis=0)
    desc = run_description(bag)
    log.controller = str(desc.get("controller", ""))
    log.meta.update({k: desc[k] for k in ("scenario", "seed", "controller") if k in desc},
                    state_source=source, bag=str(bag.path))
    return log, counts


def bag_metrics(path: Path | str, *, ss_start: float | None = None) -> dict[str, Any]:
    """``quadnn sim --json``'s metrics of the flight in ``path``."""
    from quadnn_core.metrics import metrics_of

    log, counts = read_flight(path)
    desc = run_description(open_bag(path))
    sm = dict(desc.get("metrics") or {}) if isinstance(desc.get("metrics"), dict) else {}
    if ss_start is not None:
        sm["ss_start"] = float(ss_start)
    limit = float(desc.get("divergence_error", 10.0))
    err = log.error_norm
    if len(log.t) and not np.isfinite(err).all():
        log.status = ExitStatus.NONFINITE
    elif len(log.t) and float(np.nanmax(err)) > limit:
        log.status = ExitStatus.DIVERGED
    m = metrics_of(log, sm)
    m["saturation_time_s"] = None  # the bag does not say when rotors clipped
    m["bag"] = {"path": str(path), "rows": len(log.t), "message_counts": counts,
                "state_source": log.meta.get("state_source")}
    return m


def plot_fig5(log: SimLog, path: Path | str, *, title: str = "",
              ss_start: float | None = None) -> None:
    """The paper's Fig. 5 from a flight log: 3-D path vs reference with two plane views,
    position-error norm, velocity-error and angular-rate norms, thrust and torque norm, and the
    NN output per axis (the true lumped disturbance behind it where known). World axes are
    shown ENU (up is up); the NN output is in the core's NED."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = log.t
    enu = np.array([1.0, -1.0, -1.0])
    p, p_d = log.p * enu, log.p_d * enu
    fig = plt.figure(figsize=(13, 11))
    gs = fig.add_gridspec(4, 3, height_ratios=[1.3, 1.0, 1.0, 1.0])
    ax3 = fig.add_subplot(gs[0, 0], projection="3d")
    ax3.plot(p_d[:, 0], p_d[:, 1], p_d[:, 2], color="k", lw=0.7, label="reference")
    ax3.plot(p[:, 0], p[:, 1], p[:, 2], color="tab:blue", lw=0.8, label="flown")
    ax3.set_xlabel("x (m)")
    ax3.set_ylabel("y (m)")
    ax3.set_zlabel("z (m)")
    ax3.legend(fontsize=7, loc="upper left")
    for col, (i, j, name) in zip((1, 2), ((0, 1, "top view x-y"), (0, 2, "side view x-z")),
                                 strict=True):
        ax = fig.add_subplot(gs[0, col])
        ax.plot(p_d[:, i], p_d[:, j], color="k", lw=0.7)
        ax.plot(p[:, i], p[:, j], color="tab:blue", lw=0.8)
        ax.set_xlabel(f"{'xyz'[i]} (m)")
        ax.set_ylabel(f"{'xyz'[j]} (m)")
        ax.set_title(name, fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)

    def panel(r: int, c: int, ylabel: str) -> Any:
        ax = fig.add_subplot(gs[r, c])
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        return ax

    err = 100.0 * log.error_norm
    ax = panel(1, 0, r"$\|p_Q - p_d\|$ (cm)")
    ax.plot(t, err, lw=0.8)
    if ss_start is not None and (w := t >= ss_start).any():
        ax.axvline(ss_start, color="0.5", ls="--", lw=0.8)
        ax.axhline(float(np.nanmean(err[w])), color="tab:green", lw=0.8,
                   label=f"mean, t >= {ss_start:g} s: {float(np.nanmean(err[w])):.2f} cm")
        ax.legend(fontsize=7, loc="upper right")
    ax = panel(1, 1, r"$\|v_Q - v_d\|$ (m/s)")
    ax.plot(t, np.linalg.norm(log.v - log.v_d, axis=1), lw=0.8)
    ax = panel(1, 2, r"$\|\Omega\|$ (rad/s)")
    ax.plot(t, np.linalg.norm(log.Omega, axis=1), lw=0.8)
    ax = panel(2, 0, "T (N)")
    ax.plot(t, log.T, lw=0.8)
    ax = panel(2, 1, r"$\|\tau\|$ (N m)")
    ax.plot(t, np.linalg.norm(log.tau, axis=1), lw=0.8)
    ax = panel(2, 2, r"$\|\hat\theta_i\|$")
    for i in range(3):
        ax.plot(t, log.theta_norms[:, i], lw=0.8, label="xyz"[i])
    ax.legend(fontsize=7)
    for i in range(3):
        ax = panel(3, i, rf"NN output ${'xyz'[i]}$ (m/s$^2$, NED)")
        if np.isfinite(log.d_true[:, i]).any():
            ax.plot(t, log.d_true[:, i], color="0.6", lw=0.6, label="true d")
        ax.plot(t, log.d_hat[:, i], color="tab:red", lw=0.8, label=r"$\hat d$")
        ax.set_xlabel("t (s)")
        ax.legend(fontsize=7)
    fig.suptitle(title or "flight")
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)


def describe(bag: Bag) -> str:
    """``quadnn bag info``: profile, damage, topics with types and counts, metadata names."""
    lines = [f"{bag.path}: profile {bag.profile or '-'}, library {bag.library or '-'}, "
             f"{len(bag)} messages, " + ("complete" if bag.complete else f"DAMAGED: {bag.damage}")]
    counts = bag.counts()
    for topic, type_name in sorted(bag.topics().items()):
        lines.append(f"  {topic:<32} {type_name:<40} {counts.get(topic, 0):>8}")
    for name, data in sorted(bag.metadata.items()):
        keys = ", ".join(sorted(data))
        lines.append(f"  metadata {name}: {keys}")
    desc = run_description(bag)
    if desc:
        lines.append("  run: " + yaml.safe_dump(desc, default_flow_style=True,
                                                sort_keys=False).strip())
    return "\n".join(lines)


def write_sim_bag(log: SimLog, path: Path | str, *, run: dict[str, Any] | None = None,
                  every: int = 1) -> int:
    """A core-only flight (``quadnn sim --mcap``) as a bag with the closed loop's topics.

    One message per log row (every ``every``-th) on ``/sim/ground_truth``, ``/cmd/wrench``,
    ``/quadnn/reference`` (level, yaw not logged), ``/quadnn/disturbance_estimate`` and
    ``/sim/disturbance``, stamped and logged at the row's time; ``run`` is stored as the
    ``quadnn_run`` metadata (so ``quadnn metrics`` and ``quadnn plot`` read the bag as they read
    a ROS flight). No mocap poses: ``quadnn replay --check`` needs a ROS bag. Returns the number
    of messages written.
    """
    from msg_bridge.encoding import BagWriter
    from msg_bridge.messages import odometry_to_msg, pose_to_msg, vector_to_msg, wrench_to_msg
    from quadnn_core.types import Command, VehicleState

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    eye = np.eye(3)
    n = 0
    with out.open("wb") as f:
        w = BagWriter(f, library="quadnn sim --mcap")
        if run:
            w.add_metadata(RUN_RECORD, {k: v if isinstance(v, str) else json.dumps(v)
                                        for k, v in run.items()})
        for i in range(0, len(log.t), max(1, int(every))):
            t = float(log.t[i])
            ns = round(t * 1e9)
            x = VehicleState(log.p[i], log.v[i], log.R[i], log.Omega[i])
            msgs: list[tuple[ifc.Topic, Any]] = [
                (ifc.GROUND_TRUTH, odometry_to_msg(t, x)),
                (ifc.WRENCH, wrench_to_msg(t, Command(float(log.T[i]), log.tau[i]))),
                (ifc.REFERENCE, pose_to_msg(t, log.p_d[i], eye))]
            if np.isfinite(log.d_hat[i]).all():
                msgs.append((ifc.DISTURBANCE_ESTIMATE, vector_to_msg(t, log.d_hat[i])))
            if np.isfinite(log.d_true[i]).all():
                msgs.append((ifc.DISTURBANCE, vector_to_msg(t, log.d_true[i])))
            for topic, msg in msgs:
                w.write_message(ifc.resolve(topic.name), topic.type, msg, ns, ns)
                n += 1
        w.finish()
    return n


__all__ = ["bag_metrics", "describe", "plot_fig5", "read_flight", "run_description",
           "write_sim_bag"]
