"""``quadnn replay BAG --check``: recompute a bag's commands and compare.

**Regression check** (:func:`check_bag`, ``quadnn replay BAG --check``). The controller's
configuration is rebuilt from the parameters the recorder stored in the bag (metadata record
``ros_parameters:/quadnn_controller``; ``--params FILE`` instead, ``--set KEY=VALUE`` on top) with
:func:`quadnn_core.control.settings.settings_from_values`, the function the node builds its own
with; a :class:`~quadnn_core.control.loop.ControlLoop` (the node's estimator, failsafe, guarded
law and reference) is fed the recorded mocap poses through
:func:`msg_bridge.messages.pose_from_msg`, and ticked at the stamp of every recorded
``/cmd/wrench``. Before the tick at ``t`` it receives, in the order recorded, the poses the node
had taken by then: those up to the stamp the node reported for that command on ``/quadnn/tick``
(``sensor_msgs/TimeReference``: ``time_ref`` = stamp of the newest pose the command used), or, in a
bag without that topic, those stamped up to ``t``. Live parameter changes recorded on
``/parameter_events`` for the node are applied in order, each before the first tick whose
``/quadnn/tick`` counts it (``source = "quadnn_controller config K requests N ..."``: K
accepted changes so far), or before the first tick at or after its stamp in a bag without those
counts. The requests of a commanded flight (services, goals, trajectories) recorded on
``/quadnn/requests`` are re-applied likewise, each before the first tick that counts it (N),
at the node-clock time the node applied it, after the poses the node had taken by then (those
stamped up to the newest one it names). Each recomputed
command is compared field by field (``force.x/y/z``, ``torque.x/y/z`` of the ``WrenchStamped``,
FLU) with the recorded one; a difference beyond ``atol + rtol |recorded|`` (defaults 1e-9 N or N m
and 1e-9: the same code on the same inputs gives the same bits on one machine; the margin covers
libm and BLAS rounding between machines, which a replay, being open loop, does not amplify) is a
mismatch. The report names the first differing message (its index on the topic, its stamp, the
field and both values) and counts all of them.

Exactness: with ``/quadnn/tick`` the poses are exactly those the node used, in real time too,
as long as the recorder received every pose the node did and the node every pose the recorder
did (the pose topic is best effort, and the node's queue keeps the newest 10: a starved node
drops older ones). The tick's source counts the poses the node took (``poses M``), so the first
tick whose poses differ in number from those fed is named in the report
(:attr:`CheckReport.input_gap`): a mismatch from there on is the inputs', not the code's (a
model-based estimator uses every pose, so one lost pose moves every later command a little).
Without it the rule is exact for lockstep bags
of latency-free mocap (the sim publishes every frame stamped up to a tick before the tick).
The node's ticks that published nothing (before the first pose) are not in the bag and need not
be: the node does not integrate across them (:class:`~quadnn_core.control.loop.ControlLoop`).

**Playback** (``quadnn replay BAG`` without ``--check``) publishes the bag over DDS: it is
rclpy code, :mod:`quadnn_ros.playback`.

The controller's ``topics.*`` parameters are not part of its settings but of its interface
(:class:`msg_bridge.interfaces.TopicNames`): recorded ones are validated against that
dataclass (an unknown ``topics.*`` name is refused like any other) and name the topics read.

Exit codes (CLI): 0 pass / played, 1 mismatch, 2 bad input (bag, parameters; one line naming the
file, topic or key).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from msg_bridge.bag import Bag, BagError, open_bag
from msg_bridge.encoding import PARAMETERS_RECORD
from msg_bridge.interfaces import (
    CONTROLLER_NODE,
    PARAMETER_EVENTS,
    POSE,
    TOPICS_PREFIX,
    WRENCH,
    OutputParams,
    TopicNames,
    find_topic,
    fully_qualified,
    key_matches,
    namespace_of,
    params_key,
    parse_tick_source,
    resolve,
)
from quadnn_core.config import ConfigError, ParamSpec, flatten, from_mapping, specs
from quadnn_core.control.loop import ControlLoop, TickOutput
from quadnn_core.control.settings import (
    Settings,
    all_specs,
    block_names,
    estimator_names,
    plain,
    settings_from_values,
    structural_names,
)

#: How the parameter services and ``/parameter_events`` name the controller.
CONTROLLER_FQN = fully_qualified(CONTROLLER_NODE)
WRENCH_FIELDS = ("force.x", "force.y", "force.z", "torque.x", "torque.y", "torque.z")
ATOL, RTOL = 1e-9, 1e-9
#: Receive times further than this from the stamps (median) are taken to be on another clock.
SAME_CLOCK_NS = 1_000_000_000


# -- parameters ---------------------------------------------------------------------------------

def controller_fqn(bag: Bag) -> str:
    """The full name of the controller whose parameters the bag stores: ``/quadnn_controller``
    or the one controller stored under a namespace (``/uav1/quadnn_controller``)."""
    stored = [k.removeprefix(PARAMETERS_RECORD) for k in bag.metadata
              if k.startswith(PARAMETERS_RECORD)]
    if CONTROLLER_FQN in stored:
        return CONTROLLER_FQN
    under = [n for n in stored if key_matches(params_key(CONTROLLER_NODE), n)]
    return under[0] if len(under) == 1 else CONTROLLER_FQN


def recorded_parameters(bag: Bag, node: str | None = None) -> tuple[dict[str, Any], int]:
    """The parameters the recorder stored for ``node`` (default :func:`controller_fqn`) and
    the recorder clock then (ns)."""
    node = controller_fqn(bag) if node is None else node
    record = bag.metadata.get(f"{PARAMETERS_RECORD}{node}")
    if record is None:
        have = ", ".join(k.removeprefix(PARAMETERS_RECORD) for k in bag.metadata
                         if k.startswith(PARAMETERS_RECORD)) or "none"
        raise BagError(bag.path, f"no parameters of {node} in the bag's metadata (stored for: "
                                 f"{have}); pass --params FILE with the node's parameters")
    try:
        values = yaml.safe_load(record.get("parameters", ""))
        stamp = int(record.get("node_clock_ns", "0"))
    except (yaml.YAMLError, ValueError) as exc:
        raise BagError(bag.path, f"metadata {PARAMETERS_RECORD}{node} is unreadable: "
                                 f"{' '.join(str(exc).split())}") from None
    if not isinstance(values, dict):
        raise BagError(bag.path, f"metadata {PARAMETERS_RECORD}{node}: 'parameters' is not a "
                                 "mapping")
    return values, stamp


def params_yaml(bag: Bag, node: str | None = None) -> str:
    """The parameters stored for ``node`` as a ROS 2 ``--params-file`` (``quadnn bag params``):
    start the node with exactly the configuration the bag was flown with (rclpy's own
    ``start_type_description_service`` and ``qos_overrides.*`` are left out)."""
    from quadnn_core.control.settings import ROS_OWN_PARAMETERS, nest

    node = controller_fqn(bag) if node is None else node
    values, _ = recorded_parameters(bag, node)
    keep = {k: v for k, v in values.items()
            if not k.startswith("qos_overrides.") and
            (k not in ROS_OWN_PARAMETERS or k == "use_sim_time")}
    # keyed for the node under any namespace, as the shipped params files are
    return yaml.safe_dump({params_key(node.rsplit("/", 1)[-1]): {"ros__parameters": nest(keep)}},
                          sort_keys=False)


def params_file_values(path: Path, node: str = CONTROLLER_NODE) -> dict[str, Any]:
    """The flat parameters of ``node`` in a ROS 2 ``--params-file``."""
    from quadnn_tools.params_files import read_yaml

    doc = read_yaml(path)
    blocks = [b for k, b in doc.items() if key_matches(str(k), fully_qualified(node))] \
        if isinstance(doc, dict) else []
    params = [b.get("ros__parameters") for b in blocks if isinstance(b, dict)]
    if not params or not all(isinstance(b, dict) for b in params):
        raise ConfigError(str(path), node, f"no '{params_key(node)}: ros__parameters:' block "
                                           "for the controller")
    out: dict[str, Any] = {}
    for b in params:
        out.update(flatten(b))
    return out


def declared_specs() -> dict[str, ParamSpec]:
    """Every parameter the controller node declares: its settings and its ``topics.*``."""
    return {**all_specs(), **{f"{TOPICS_PREFIX}{s.key}": s for s in specs(TopicNames)},
            **{s.key: s for s in specs(OutputParams)}}


def split_topics(values: Mapping[str, Any], *, source: str
                 ) -> tuple[TopicNames, dict[str, Any]]:
    """The ``topics.*`` of a flat parameter mapping as :class:`TopicNames` (validated: an
    unknown ``topics.*`` name or a non-string is refused), and the other parameters."""
    names = {k.removeprefix(TOPICS_PREFIX): plain(v) for k, v in values.items()
             if k.startswith(TOPICS_PREFIX)}
    try:
        topics = from_mapping(TopicNames, names, source=source)
    except ConfigError as exc:
        raise ConfigError(source, f"{TOPICS_PREFIX}{exc.key}",
                          exc.message.replace("(known: ", f"(known {TOPICS_PREFIX}*: ")
                          ) from None
    # the output (output, vehicle_profile) says where commands went, not what they were
    channel = {s.key for s in specs(OutputParams)}
    return topics, {k: v for k, v in values.items()
                    if not k.startswith(TOPICS_PREFIX) and k not in channel}


def parse_overrides(items: Iterable[str]) -> dict[str, Any]:
    """``KEY=VALUE`` strings (VALUE in YAML: ``1.5``, ``[1.0, 2.0]``, ``true``) -> mapping,
    ints written for a double parameter taken as doubles. Raises :class:`ConfigError`."""
    table = declared_specs()
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError("--set", item, "expected KEY=VALUE")
        if key not in table:
            raise ConfigError("--set", key,
                              f"unknown parameter (not declared by {CONTROLLER_NODE})")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError:
            value = text
        kind = table[key].kind
        if kind == "double" and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        elif kind == "double_array" and isinstance(value, list):
            value = [float(v) if isinstance(v, int) and not isinstance(v, bool) else v
                     for v in value]
        out[key] = value
    return out


def _param_events(bag: Bag, node: str) -> list[tuple[int, dict[str, Any]]]:
    """``(stamp ns, {name: value})`` of the recorded parameter changes of ``node``."""
    if PARAMETER_EVENTS.name not in bag.topics():
        return []
    from msg_bridge.messages import parameter_value

    out = []
    for m in bag.messages([PARAMETER_EVENTS.name]):
        ev = bag.decode(m)
        if ev.node != node:
            continue
        changed = {p.name: parameter_value(p.value)
                   for p in (*ev.new_parameters, *ev.changed_parameters)}
        if changed:
            stamp = int(ev.stamp.sec) * 1_000_000_000 + int(ev.stamp.nanosec)
            out.append((stamp, {k: plain(v) for k, v in changed.items()}))
    return out


def _requests(bag: Bag, topic: str) -> list[Any]:
    """The requests the node applied to its flight phases, in its order
    (:class:`msg_bridge.commands.RequestRecord`)."""
    if not bag.counts().get(topic, 0):
        return []
    from msg_bridge.commands import request_from_msg

    recs = [request_from_msg(bag.decode(m)) for m in bag.messages([topic])]
    return sorted((r for r in recs if r.index is not None), key=lambda r: r.index)


# -- the check ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Mismatch:
    """One recomputed command field that differs from the recorded one."""

    index: int  # position of the recorded message on the wrench topic
    stamp: float  # s
    field: str
    recomputed: float
    recorded: float

    def text(self, topic: str) -> str:
        rec = "no command" if math.isnan(self.recomputed) else f"{self.recomputed!r}"
        return (f"{topic} message #{self.index} (stamp {self.stamp:.9f} s): {self.field} "
                f"recomputed {rec}, recorded {self.recorded!r}")


@dataclass
class CheckReport:
    """Outcome of :func:`check_bag`."""

    bag: Path
    topic: str
    params_source: str
    atol: float
    rtol: float
    compared: int = 0
    mismatched: int = 0  # messages with at least one differing field
    first: Mismatch | None = None
    max_abs_diff: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    #: stamp (s) of the first tick at which the node had taken a different number of poses than
    #: the bag holds up to that tick (None: the same at every tick, or not counted in the bag)
    input_gap: float | None = None

    @property
    def ok(self) -> bool:
        return self.compared > 0 and self.mismatched == 0

    def text(self) -> str:
        worst = max(self.max_abs_diff.values(), default=0.0)
        head = (f"{self.bag}: {self.compared} commands on {self.topic} recomputed with the "
                f"parameters of {self.params_source}; tolerance {self.atol:g} + {self.rtol:g} "
                f"|recorded|; largest difference {worst:.3g}")
        lines = [head, *self.notes]
        if self.ok:
            lines.append("PASS: every recomputed command matches the recorded one")
        elif self.compared == 0:
            lines.append("FAIL: no command was compared")
        else:
            assert self.first is not None
            lines.append(f"FAIL: {self.mismatched} of {self.compared} commands differ; first: "
                         f"{self.first.text(self.topic)}")
        return "\n".join(lines)


def _fields(msg: Any) -> tuple[float, ...]:
    f, t = msg.wrench.force, msg.wrench.torque
    return (f.x, f.y, f.z, t.x, t.y, t.z)


def bag_topics(bag: Bag, topics: TopicNames, namespace: str | None) -> TopicNames:
    """The controller's topic names as the bag recorded them: relative ones resolved in the
    controller's ``namespace``, or (None: unknown) found under any one namespace."""
    def one(name: str) -> str:
        if namespace is not None:
            return resolve(name, namespace)
        try:
            return find_topic(bag.topics(), name) or resolve(name)
        except ValueError as exc:
            raise BagError(bag.path, str(exc), name) from None

    return TopicNames(**{k: one(v) for k, v in dataclasses.asdict(topics).items()})


def _settings_for(bag: Bag, params_file: Path | None, overrides: Mapping[str, Any]
                  ) -> tuple[Settings, TopicNames, dict[str, Any], str, int, str]:
    fqn = controller_fqn(bag)
    if params_file is not None:
        values, taken_ns, source = params_file_values(params_file), 0, str(params_file)
        namespace = None
    else:
        values, taken_ns = recorded_parameters(bag, fqn)
        source = f"{bag.path} (metadata {PARAMETERS_RECORD}{fqn})"
        namespace = namespace_of(fqn)
    values = {**values, **overrides}
    if overrides:
        source += " with " + ", ".join(f"{k}={v!r}" for k, v in overrides.items())
    topics, values = split_topics(values, source=source)
    return (settings_from_values(values, source=source), bag_topics(bag, topics, namespace),
            values, source, taken_ns, fqn)


def check_bag(path: Path | str, *, overrides: Mapping[str, Any] | None = None,
              params_file: Path | None = None, atol: float = ATOL,
              rtol: float = RTOL, namespace: str = "",
              topics_override: Mapping[str, str] | None = None) -> CheckReport:
    """Recompute every recorded command of the bag (see the module docstring).

    The controller's topic names (recorded, or ``topics_override``: :class:`TopicNames` field
    -> name) are resolved under ``namespace`` (relative names and ``--namespace``).
    Raises :class:`BagError` (bad bag, missing topic or parameters) and :class:`ConfigError`
    (parameters that do not build a configuration).
    """
    from msg_bridge.messages import pose_from_msg, wrench_to_msg
    from quadnn_tools.topics import candidates, in_namespace

    bag = open_bag(path)
    settings, topics, values, source, taken_ns, fqn = _settings_for(bag, params_file,
                                                                    overrides or {})
    if namespace:  # --namespace: the names not already under it are placed there
        ns = "/" + namespace.strip("/") + "/"
        topics = replace(topics, **{
            f: name if name.startswith(ns) else in_namespace(namespace, name)
            for f in topics.__dataclass_fields__ if (name := getattr(topics, f))})
    for key, name in (topics_override or {}).items():
        topics = replace(topics, **{
            key: name if name.startswith("/") else in_namespace(namespace, name)})
    bag.require(topics.pose, "the mocap poses the controller flew on",
                hint=candidates(bag, POSE.type, "--pose-topic", POSE.name))
    bag.require(topics.wrench, "the commands to compare",
                hint=candidates(bag, WRENCH.type, "--wrench-topic", WRENCH.name))
    report = CheckReport(bag.path, topics.wrench, source, atol, rtol)
    events = [] if params_file is not None else \
        [e for e in _param_events(bag, fqn) if e[0] > taken_ns]
    if events:
        report.notes.append(f"applying {len(events)} recorded parameter change(s) of {fqn}")
    loop = ControlLoop.from_settings(settings)
    # which poses each tick had: the node's /quadnn/tick (exact), else their stamps (lockstep)
    # per tick, in the node's order: (stamp ns, newest pose stamp ns, live changes accepted,
    # requests applied, poses taken)
    ticks: list[tuple[int, int, int | None, int | None, int | None]] = []
    if bag.counts().get(topics.tick, 0):
        for m in bag.messages([topics.tick]):
            tick = bag.decode(m)
            ref = tick.time_ref
            src = parse_tick_source(tick.source)
            ticks.append((m.publish_time, int(ref.sec) * 1_000_000_000 + int(ref.nanosec),
                          src.config, src.requests, src.poses))
        ticks.sort(key=lambda x: x[0])  # stable: ticks sharing a stamp keep the node's order
    else:
        report.notes.append(f"note: no {topics.tick} in the bag: each tick is taken to have "
                            "had every pose stamped up to it (exact for lockstep bags)")
    poses = list(bag.messages([topics.pose]))  # receive order
    wrenches = sorted(bag.messages([topics.wrench]), key=lambda m: (m.publish_time, m.index))
    # the i-th command is the i-th tick's when both topics are complete (two ticks can share a
    # node-clock stamp when the clock did not move between them), else matched by stamp
    if not (len(ticks) == len(wrenches)
            and all(tk[0] == wm.publish_time for tk, wm in zip(ticks, wrenches, strict=True))):
        by_stamp = {tk[0]: tk for tk in ticks}
        ticks = [by_stamp.get(wm.publish_time,
                              (wm.publish_time, wm.publish_time, None, None, None))
                 for wm in wrenches]
    names = {"block": set(block_names()), "structural": structural_names(),
             "estimator": set(estimator_names())}
    requests = _requests(bag, topics.requests)
    if requests:
        report.notes.append(f"applying {len(requests)} recorded request(s) "
                            f"({', '.join(sorted({r.action for r in requests}))})")
    j = 0
    t_prev = 0  # ns, the previous tick: the node took these poses between it and this one

    def feed(upto: int, t_ns: int) -> None:
        """The poses the node had taken by ``t_ns`` (those stamped up to ``upto``)."""
        nonlocal j, t_prev
        while j < len(poses) and poses[j].publish_time <= upto:
            m = poses[j]
            msg = bag.decode(m)
            stamp, p, q = pose_from_msg(msg, ned=loop.settings.node.mocap_is_ned)
            # the node's clock at the receipt: the recorder's receive time if on the stamps'
            # clock, kept between the previous tick and this one (the node took the pose
            # then; the recorder's clock may lag or lead the node's)
            now = m.log_time if abs(m.log_time - m.publish_time) < SAME_CLOCK_NS else \
                m.publish_time
            t_prev = min(max(now, t_prev), t_ns)
            loop.on_pose(t_prev * 1e-9, stamp, p, q, msg.header.frame_id)
            j += 1

    # live changes: by the node's count on /quadnn/tick when it has one (exact: the i-th
    # recorded change is applied before the first tick that counts it), else by stamp
    base: int | None = None
    applied = 0
    for wm, (_t, upto, version, n_req, n_poses) in zip(wrenches, ticks, strict=True):
        t_ns = wm.publish_time
        if base is None and version is not None:  # changes before the bag's first tick
            early = sum(1 for e in events if e[0] < t_ns)
            base = version - early
        while events and (events[0][0] <= t_ns if base is None or version is None
                          else base + applied < version):
            applied += 1
            _stamp, change = events.pop(0)
            # topics.* are read-only: the node refuses a live change of them
            values.update({k: v for k, v in change.items() if not k.startswith(TOPICS_PREFIX)})
            new = settings_from_values(values, source=source)
            loop.reconfigure(new, set(change), block_names=names["block"],
                             structural=names["structural"], estimator_names=names["estimator"])
        # requests: each after the poses the node had taken then, at the node's time
        while requests and (requests[0].index < n_req if n_req is not None
                            else requests[0].t <= t_ns * 1e-9):
            rec = requests.pop(0)
            rec_ns = round(rec.t * 1e9)
            if rec.pose_ns is not None:
                feed(rec.pose_ns, rec_ns)
            loop.request(rec.t, rec.action, **rec.args)
            loop.take_events()
        feed(upto, t_ns)
        t_prev = max(t_prev, t_ns)
        t = t_ns * 1e-9  # the node's own expression for its clock
        if n_poses is not None and n_poses != j and report.input_gap is None:
            report.input_gap = t
            report.notes.append(
                f"note: at the tick of {t:.9f} s the node had taken {n_poses} poses and the bag "
                f"holds {j} up to the newest it used: "
                + ("the node dropped some (its keep-last queue overflowed while it was starved)"
                   if n_poses < j else "the recorder lost some")
                + "; commands from there on are recomputed from other inputs than the node's")
        out: TickOutput | None = loop.tick(t)
        recorded = _fields(bag.decode(wm))
        recomputed = (math.nan,) * 6 if out is None else _fields(wrench_to_msg(t, out.command))
        report.compared += 1
        bad = False
        for name, a, b in zip(WRENCH_FIELDS, recomputed, recorded, strict=True):
            diff = abs(a - b)
            if not diff <= atol + rtol * abs(b):
                bad = True
                if report.first is None:
                    report.first = Mismatch(wm.index, t, name, a, b)
            if math.isfinite(diff):
                report.max_abs_diff[name] = max(report.max_abs_diff.get(name, 0.0), diff)
            else:
                report.max_abs_diff[name] = math.inf
        report.mismatched += bad
        loop.take_events()
    return report


__all__ = ["CheckReport", "Mismatch", "bag_topics", "check_bag", "controller_fqn", "params_yaml",
           "parse_overrides", "recorded_parameters"]
