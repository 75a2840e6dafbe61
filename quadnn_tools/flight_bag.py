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

The topic names are the interfaces' defaults (:class:`FlightTopics`), optionally under a
namespace and with the pose and command topics named explicitly (a lab's mocap driver publishes
elsewhere). A bag with poses but no commands is still measured: :func:`pose_stream` gives what
the poses alone tell (rates, gaps, noise, the estimator's rejections) and
:func:`plot_poses` draws them; the tracking metrics and Fig. 5 need the commands (one row per
command) and the reference.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from msg_bridge import interfaces as ifc
from msg_bridge.bag import Bag, BagError, open_bag
from msg_bridge.encoding import RUN_RECORD
from quadnn_core.control.phases import Phase
from quadnn_core.sim import ExitStatus, SimLog
from quadnn_tools.topics import FlightTopics, candidates

# the interfaces' default names
POSE, WRENCH = ifc.POSE.name, ifc.WRENCH.name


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


def _estimator_settings(bag: Bag) -> tuple[Any, bool]:
    """The recorded estimator parameters and ``mocap_is_ned`` (the defaults without them)."""
    from quadnn_core.config import from_mapping, specs
    from quadnn_core.estimation import EstimatorParams
    from quadnn_tools.replay import recorded_parameters

    try:
        values, _ = recorded_parameters(bag)
    except BagError:
        return EstimatorParams(), False
    params = from_mapping(EstimatorParams, {
        s.key: values[f"estimator.{s.key}"] for s in specs(EstimatorParams)
        if f"estimator.{s.key}" in values}, source=str(bag.path))
    return params, bool(values.get("mocap_is_ned", False))


def _estimated_states(bag: Bag, stamps: list[int], topic: str = POSE) -> dict[int, Any]:
    """Mocap poses through the node's estimator: the state at each stamp (ns)."""
    from msg_bridge.messages import pose_from_msg
    from quadnn_core.estimation import PoseEstimator

    params, ned = _estimator_settings(bag)
    est = PoseEstimator(params)
    poses = sorted(bag.messages([topic]), key=lambda m: (m.publish_time, m.index))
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


def _robust_std(x: np.ndarray) -> list[float | None]:
    """Per column: 1.4826 x median absolute deviation (outliers and jumps weigh nothing)."""
    if len(x) < 3:
        return [None] * x.shape[1]
    mad = np.median(np.abs(x - np.median(x, axis=0)), axis=0)
    return [float(v) for v in 1.4826 * mad]


def pose_stream(bag: Bag, topic: str) -> dict[str, Any]:
    """What the poses on ``topic`` alone tell: count, rate and intervals (stamps), gaps beyond
    the estimator's ``max_dt``, noise (from second differences at the nominal interval: white
    noise of std s gives sqrt(6) s; the motion adds about a dt^2, so it is an upper bound),
    receive delay (when the receive clock is the stamps') and the node's estimator's rejections
    when fed them in receive order (the recorded estimator parameters, else the defaults)."""
    from msg_bridge.messages import pose_from_msg
    from quadnn_core.estimation import PoseEstimator
    from quadnn_core.so3 import logm_so3, quat_to_rot

    bag.require(topic, "mocap poses")
    params, ned = _estimator_settings(bag)
    est = PoseEstimator(params)
    rows: list[tuple[float, np.ndarray, np.ndarray]] = []
    delays = []
    for m in bag.messages([topic]):
        stamp, p, q = pose_from_msg(bag.decode(m), ned=ned)
        est.update(stamp, p, q)
        rows.append((stamp, p, q))
        delays.append((m.log_time - m.publish_time) * 1e-9)
    rows.sort(key=lambda r: r[0])
    t = np.array([r[0] for r in rows])
    dt = np.diff(t)
    span = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    out: dict[str, Any] = {"topic": topic, "poses": len(rows), "span_s": span,
                           "rate_hz": (len(rows) - 1) / span if span > 0 else None}
    if len(dt):
        nominal = float(np.median(dt))
        out["interval_s"] = {"median": nominal, "p99": float(np.percentile(dt, 99)),
                             "max": float(dt.max()), "min": float(dt.min())}
        gaps = dt[dt > params.max_dt]
        out["gaps"] = {"threshold_s": params.max_dt, "count": len(gaps),
                       "longest_s": float(gaps.max()) if len(gaps) else 0.0,
                       "missing_poses": int(np.maximum(np.round(dt / nominal) - 1, 0).sum())
                       if nominal > 0 else 0}
        # second differences over two nominal intervals in a row
        even = np.abs(dt - nominal) <= 0.01 * nominal
        k = np.flatnonzero(even[:-1] & even[1:]) + 1
        pos = np.array([r[1] for r in rows])
        d2 = pos[k + 1] - 2.0 * pos[k] + pos[k - 1]
        rots = [quat_to_rot(r[2] / np.linalg.norm(r[2])) for r in rows]
        steps = np.array([logm_so3(rots[i].T @ rots[i + 1]) for i in range(len(rots) - 1)])
        a2 = steps[k] - steps[k - 1] if len(k) else np.zeros((0, 3))
        sp, sa = _robust_std(d2), _robust_std(a2)
        out["noise"] = {
            "position_mm": [None if v is None else 1e3 * v / math.sqrt(6.0) for v in sp],
            "attitude_deg": [None if v is None else math.degrees(v) / math.sqrt(6.0)
                             for v in sa],
            "from_triples": len(k)}
    if delays and abs(float(np.median(delays))) < 1.0:  # receive times on the stamps' clock
        out["receive_delay_s"] = {"median": float(np.median(delays)),
                                  "p99": float(np.percentile(delays, 99))}
    out["estimator_rejections"] = {k: v for k, v in est.counts.items() if v}
    return out


def read_flight(path: Path | str | Bag, topics: FlightTopics | None = None
                ) -> tuple[SimLog, dict[str, int]]:
    """The flight in ``path`` (or an opened bag) as a SimLog, and the message count per topic.

    Raises :class:`~msg_bridge.bag.BagError` for a damaged bag or one without the commands or
    any vehicle state (neither ground truth nor mocap poses).
    """
    from msg_bridge.messages import (
        odometry_from_msg,
        pose_from_msg,
        vector_from_msg,
        wrench_from_msg,
    )

    bag = path if isinstance(path, Bag) else open_bag(path)
    tp = topics or FlightTopics.found(bag)
    counts = bag.counts()
    bag.require(tp.wrench, "the controller's commands: one row per command",
                hint=candidates(bag, ifc.WRENCH.type, "--wrench-topic", WRENCH))
    cmds: dict[int, Any] = {}
    for m in bag.messages([tp.wrench]):
        _t, cmd = wrench_from_msg(bag.decode(m))
        cmds[m.publish_time] = cmd
    stamps = sorted(cmds)
    if counts.get(tp.truth, 0):
        truth = {m.publish_time: odometry_from_msg(bag.decode(m))[1]
                 for m in bag.messages([tp.truth])}
        source = "ground truth"
    elif counts.get(tp.pose, 0):
        truth = _estimated_states(bag, stamps, tp.pose)
        source = "mocap (estimator)"
    else:
        bag.require(tp.truth, f"the vehicle state (or mocap poses on {tp.pose})",
                    hint=candidates(bag, ifc.POSE.type, "--pose-topic", POSE))
        raise AssertionError("unreachable")
    ref = {m.publish_time: pose_from_msg(bag.decode(m))[1]
           for m in bag.messages([tp.reference])} if counts.get(tp.reference, 0) else {}

    def vectors(topic: str) -> dict[int, np.ndarray]:
        if not counts.get(topic, 0):
            return {}
        return {m.publish_time: vector_from_msg(bag.decode(m))[1] for m in bag.messages([topic])}

    d_true, d_hat = vectors(tp.d_true), vectors(tp.d_hat)
    theta: list[tuple[int, list[float]]] = []
    for m in bag.messages([tp.status]) if counts.get(tp.status, 0) else ():
        for st in bag.decode(m).status:
            kv = {v.key: v.value for v in st.values}
            if "theta_norms" in kv:
                try:
                    theta.append((m.publish_time, [float(x) for x in
                                                   kv["theta_norms"].strip("[]").split(",")]))
                except ValueError:
                    pass
    # the flight phase of each command (a commanded flight's ticks name it)
    phase_of: dict[int, int] = {}
    codes = {ph.value: i for i, ph in enumerate(Phase)}
    for m in bag.messages([tp.tick]) if counts.get(tp.tick, 0) else ():
        name = ifc.parse_tick_source(bag.decode(m).source)[2]
        if name in codes:
            phase_of[m.publish_time] = codes[name]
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
        log.phase[i] = phase_of.get(s, -1)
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


def window_note(ss_start: float, end_s: float, source: str, *,
                what: str = "the ss_* metrics are null (n/a)",
                option: str = "--ss-start S") -> str | None:
    """Why the steady-state metrics are null, and what changes it (``None`` if they are not:
    the flight reaches the window)."""
    if end_s >= ss_start:
        return None
    return (f"note: the steady-state window starts at {ss_start:g} s ({source}) and the flight "
            f"ends at {end_s:.1f} s, so {what}; {option} moves it")


def commands_note(bag: Bag, tp: FlightTopics) -> str:
    """What a bag with poses but no commands cannot give, and what it needs."""
    found = bag.topics_of_type(ifc.WRENCH.type)
    other = f" ({', '.join(found)} in the bag: --wrench-topic picks one)" if found else ""
    return (f"note: no messages on {tp.wrench}{other}: the tracking metrics (ss_mean_err_m, "
            f"rmse_m, max_err_m, ...) and Fig. 5 need the controller's commands (one row per "
            f"command) and its reference ({tp.reference}); from the poses on {tp.pose} alone: "
            "rate, intervals, gaps, noise and the estimator's rejections (pose_stream)")


def require_poses(bag: Bag, tp: FlightTopics) -> None:
    """:class:`BagError` unless ``tp.pose`` has messages (a bag without commands)."""
    bag.require(tp.pose, f"the mocap poses: the bag has no commands on {tp.wrench} either",
                hint=candidates(bag, ifc.POSE.type, "--pose-topic", POSE))


def bag_metrics(path: Path | str, *, ss_start: float | None = None,
                topics: FlightTopics | None = None) -> dict[str, Any]:
    """``quadnn sim --json``'s metrics of the flight in ``path``, plus ``pose_stream`` and
    ``notes`` (why a metric is null); a bag with poses but no commands gives only those."""
    from quadnn_core.metrics import metrics_of

    bag = open_bag(path)
    tp = topics or FlightTopics.found(bag)
    counts = bag.counts()
    if not counts.get(tp.wrench):
        require_poses(bag, tp)
        return {"bag": {"path": str(path), "storage": bag.storage, "rows": 0,
                        "message_counts": counts, "state_source": None},
                "pose_stream": pose_stream(bag, tp.pose), "notes": [commands_note(bag, tp)]}
    log, counts = read_flight(bag, tp)
    desc = run_description(bag)
    sm = dict(desc.get("metrics") or {}) if isinstance(desc.get("metrics"), dict) else {}
    source = "the bag's run description" if "ss_start" in sm else "the default"
    if ss_start is not None:
        sm["ss_start"], source = float(ss_start), "--ss-start"
    limit = float(desc.get("divergence_error", 10.0))
    err = log.error_norm
    if len(log.t) and not np.isfinite(err).all():
        log.status = ExitStatus.NONFINITE
    elif len(log.t) and float(np.nanmax(err)) > limit:
        log.status = ExitStatus.DIVERGED
    m = metrics_of(log, sm)
    m["saturation_time_s"] = None  # the bag does not say when rotors clipped
    m["bag"] = {"path": str(path), "storage": bag.storage, "rows": len(log.t),
                "message_counts": counts, "state_source": log.meta.get("state_source")}
    if counts.get(tp.pose):
        m["pose_stream"] = pose_stream(bag, tp.pose)
    note = window_note(float(m["ss_start_s"]), float(log.t[-1]) if len(log.t) else 0.0, source)
    m["notes"] = [note] if note else []
    return m


#: Shading of each flight phase in the time plots.
PHASE_COLOURS = {Phase.IDLE: "0.6", Phase.ARMED: "tab:olive", Phase.TAKEOFF: "tab:orange",
                 Phase.HOVER: "tab:cyan", Phase.TRACK: "tab:green", Phase.LAND: "tab:purple"}


def phase_spans(log: SimLog) -> list[tuple[float, float, Phase]]:
    """``(t_start, t_end, phase)`` of each run of rows in one phase (none: no phases)."""
    phases, out = list(Phase), []
    code = log.phase
    i = 0
    while i < len(code):
        j = i
        while j + 1 < len(code) and code[j + 1] == code[i]:
            j += 1
        if code[i] >= 0:
            end = float(log.t[j + 1]) if j + 1 < len(code) else float(log.t[j])
            out.append((float(log.t[i]), end, phases[int(code[i])]))
        i = j + 1
    return out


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

    panels: list[Any] = []

    def panel(r: int, c: int, ylabel: str) -> Any:
        ax = fig.add_subplot(gs[r, c])
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        panels.append(ax)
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
    spans = phase_spans(log)  # a commanded flight: its phases shaded, named on the first
    labelled: set[Phase] = set()
    for k, ax in enumerate(panels):
        for t0, t1, ph in spans:
            name = ph.value if k == 0 and ph not in labelled else None
            labelled.add(ph)
            ax.axvspan(t0, t1, color=PHASE_COLOURS[ph], alpha=0.15, lw=0, label=name)
    if spans:
        panels[0].legend(fontsize=7, loc="upper right")
    fig.suptitle(title or "flight")
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)


def plot_poses(bag: Bag, topic: str, path: Path | str, *, title: str = "") -> None:
    """The poses on ``topic`` alone (a bag without commands): the path in 3-D and two plane
    views (world ENU as recorded), the position over time and the interval between stamps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    bag.require(topic, "mocap poses")
    msgs = sorted((bag.decode(m) for m in bag.messages([topic])),
                  key=lambda m: _ns(m.header.stamp))
    t_ns = np.array([_ns(m.header.stamp) for m in msgs], dtype=np.int64)
    t = (t_ns - t_ns[0]) * 1e-9
    p = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for m in msgs])
    max_dt = _estimator_settings(bag)[0].max_dt
    fig = plt.figure(figsize=(13, 8))
    gs = fig.add_gridspec(2, 3)
    ax3 = fig.add_subplot(gs[0, 0], projection="3d")
    ax3.plot(p[:, 0], p[:, 1], p[:, 2], lw=0.8)
    ax3.set_xlabel("x (m)")
    ax3.set_ylabel("y (m)")
    ax3.set_zlabel("z (m)")
    for col, (i, j, name) in zip((1, 2), ((0, 1, "top view x-y"), (0, 2, "side view x-z")),
                                 strict=True):
        ax = fig.add_subplot(gs[0, col])
        ax.plot(p[:, i], p[:, j], lw=0.8)
        ax.set_xlabel(f"{'xyz'[i]} (m)")
        ax.set_ylabel(f"{'xyz'[j]} (m)")
        ax.set_title(name, fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    ax = fig.add_subplot(gs[1, 0:2])
    for i in range(3):
        ax.plot(t, p[:, i], lw=0.8, label="xyz"[i])
    ax.set_xlabel("t (s, from the first stamp)")
    ax.set_ylabel("position (m)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    ax = fig.add_subplot(gs[1, 2])
    if len(t) > 1:
        ax.plot(t[1:], 1e3 * np.diff(t), ".", ms=2)
    ax.axhline(1e3 * max_dt, color="tab:red", ls="--", lw=0.8,
               label=f"gap: > {1e3 * max_dt:g} ms (estimator resets)")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("interval between stamps (ms)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.suptitle(title or f"{topic}: {len(msgs)} poses (no commands: no reference to compare)")
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)


def _stream_line(ps: dict[str, Any]) -> str:
    rate = ps.get("rate_hz")
    gaps = ps.get("gaps", {})
    noise = ps.get("noise", {})

    def vec(key: str, fmt: str) -> str:
        return ", ".join("-" if v is None else format(v, fmt) for v in noise.get(key, []))

    rej = ", ".join(f"{k} {v}" for k, v in sorted(ps["estimator_rejections"].items())) or "none"
    return (f"  poses on {ps['topic']}: {ps['poses']} over {ps['span_s']:.2f} s"
            f"{'' if rate is None else f', {rate:.1f} Hz'}; gaps > {gaps.get('threshold_s', 0):g} "
            f"s: {gaps.get('count', 0)} (longest {gaps.get('longest_s', 0.0):.3f} s); noise "
            f"[{vec('position_mm', '.2f')}] mm, [{vec('attitude_deg', '.3f')}] deg; estimator "
            f"rejections: {rej}")


def describe(bag: Bag, topics: FlightTopics | None = None) -> str:
    """``quadnn bag info``: storage, profile, damage, topics with types and counts, metadata
    names, and what the poses tell (:func:`pose_stream`)."""
    tp = topics or FlightTopics.found(bag)
    lines = [f"{bag.path}: {bag.storage}, profile {bag.profile or '-'}, library "
             f"{bag.library or '-'}, {len(bag)} messages, "
             + ("complete" if bag.complete else f"DAMAGED: {bag.damage}")]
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
    if counts.get(tp.pose):
        lines.append(_stream_line(pose_stream(bag, tp.pose)))
    else:
        hint = candidates(bag, ifc.POSE.type, "--pose-topic", POSE)
        lines.append(f"  no poses on {tp.pose}: {hint}")
    if not counts.get(tp.wrench):
        lines.append(f"  no commands on {tp.wrench}: metrics, plot and replay --check need them "
                     f"({candidates(bag, ifc.WRENCH.type, '--wrench-topic', WRENCH)})")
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


__all__ = ["bag_metrics", "commands_note", "describe", "plot_fig5", "plot_poses",
           "pose_stream", "read_flight", "require_poses", "run_description", "window_note",
           "write_sim_bag"]
