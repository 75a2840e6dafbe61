"""Operator requests of a commanded flight <-> ROS messages (pure functions).

- a go-to goal: ``geometry_msgs/PoseStamped`` (world ENU, yaw from the orientation) ->
  ``(goal (3,) NED m, yaw NED rad)``;
- a trajectory: ``trajectory_msgs/MultiDOFJointTrajectory`` (``transforms[0]`` of each point,
  world ENU; ``velocities[0].linear`` / ``accelerations[0].linear`` world ENU, optional) ->
  :class:`~quadnn_core.trajectories.segments.SampledPath` (NED), and back;
- the record of a request and its answer: ``diagnostic_msgs/DiagnosticStatus`` on
  ``quadnn/requests`` (level OK accepted / WARN refused, ``name`` = action, ``message`` = the
  answer, ``values`` = ``index``, ``t`` and the arguments as JSON: floats by ``repr``, so
  ``quadnn replay --check`` re-applies exactly what the node applied).

A bad message raises :class:`ValueError` naming the field, the value and what was expected.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, Transform, Twist
from numpy.typing import NDArray
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from msg_bridge import frames
from msg_bridge.interfaces import BODY
from quadnn_core.trajectories.segments import SampledPath

FloatArray = NDArray[np.float64]


def yaw_of_quaternion(q_xyzw: FloatArray) -> float:
    """Yaw (rad) of a body->world quaternion ``[x, y, z, w]`` in the same world frame."""
    R = frames.rotation_of_quaternion(np.asarray(q_xyzw, dtype=np.float64))
    return math.atan2(float(R[1, 0]), float(R[0, 0]))


def _yaw_ned(q_enu: FloatArray) -> float:
    """NED yaw of an ENU/FLU orientation (``R = P R_enu P``: the yaw changes sign)."""
    return -yaw_of_quaternion(q_enu)


def goal_from_msg(msg: PoseStamped) -> tuple[FloatArray, float | None]:
    """Go-to goal -> ``(p (3,) NED m, yaw NED rad)``; an all-zero orientation means "keep the
    yaw" (None).

    Raises
    ------
    ValueError
        A non-finite position or orientation.
    """
    pos, o = msg.pose.position, msg.pose.orientation
    p = np.array([pos.x, pos.y, pos.z], dtype=np.float64)
    q = np.array([o.x, o.y, o.z, o.w], dtype=np.float64)
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        raise ValueError(f"goal pose: position {p.tolist()} / orientation {q.tolist()}: "
                         "expected finite numbers")
    yaw = None if not np.any(q) else _yaw_ned(q)
    return frames.world_vec(p), yaw


def goal_to_msg(p_ned: FloatArray, yaw: float | None = None, *,
                frame_id: str = "world") -> PoseStamped:
    """NED goal (and NED yaw; None: zero quaternion, keep the yaw) -> ``PoseStamped`` ENU."""
    msg = PoseStamped()
    msg.header.frame_id = frame_id
    e = frames.world_vec(np.asarray(p_ned, dtype=np.float64))
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(c) for c in e)
    o = msg.pose.orientation
    if yaw is None:
        o.x = o.y = o.z = o.w = 0.0
    else:  # ENU yaw = -NED yaw, about z
        o.z, o.w = math.sin(-yaw / 2.0), math.cos(-yaw / 2.0)
    return msg


def trajectory_from_msg(msg: MultiDOFJointTrajectory) -> SampledPath:
    """Points -> a :class:`SampledPath` (NED) that starts at the first point's time.

    Missing velocities come from central differences, missing accelerations are zero
    (:meth:`SampledPath.from_points`), all-or-none per field over the points.

    Raises
    ------
    ValueError
        Fewer than 2 points, a point without a transform, time_from_start not strictly
        increasing, non-finite values.
    """
    pts = list(msg.points)
    if len(pts) < 2:
        raise ValueError(f"trajectory: {len(pts)} point(s), expected at least 2")
    t, p, yaw, v, a = [], [], [], [], []
    for i, pt in enumerate(pts):
        if not pt.transforms:
            raise ValueError(f"trajectory point {i}: no transform (expected transforms[0])")
        tr = pt.transforms[0]
        t.append(int(pt.time_from_start.sec) + 1e-9 * int(pt.time_from_start.nanosec))
        p.append([tr.translation.x, tr.translation.y, tr.translation.z])
        q = np.array([tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w])
        yaw.append(0.0 if not np.any(q) else _yaw_ned(q))
        if pt.velocities:
            lv = pt.velocities[0].linear
            v.append([lv.x, lv.y, lv.z])
        if pt.accelerations:
            la = pt.accelerations[0].linear
            a.append([la.x, la.y, la.z])
    tt = np.array(t)
    if not np.all(np.diff(tt) > 0.0):
        k = int(np.argmin(np.diff(tt) > 0.0))
        raise ValueError(f"trajectory point {k + 1}: time_from_start {tt[k + 1]!r} s after "
                         f"{tt[k]!r} s: expected strictly increasing")
    for name, rows in (("velocities", v), ("accelerations", a)):
        if rows and len(rows) != len(pts):
            raise ValueError(f"trajectory {name}: given for {len(rows)} of {len(pts)} points "
                             "(expected all or none)")
    arrays = {"transforms": np.array(p), "velocities": np.array(v), "accelerations":
              np.array(a), "rotation": np.array(yaw)}
    for name, arr in arrays.items():
        if arr.size and not np.all(np.isfinite(arr)):
            raise ValueError(f"trajectory {name}: non-finite values (expected finite numbers)")
    P = frames.P  # row vectors: p_ned = p_enu P (P is symmetric)
    return SampledPath.from_points(tt.tolist(), (np.array(p) @ P).tolist(),
                                   (np.array(v) @ P).tolist() if v else None,
                                   (np.array(a) @ P).tolist() if a else None,
                                   np.unwrap(np.array(yaw)).tolist())


def trajectory_to_msg(path: SampledPath, *, frame_id: str = "world") -> MultiDOFJointTrajectory:
    """A :class:`SampledPath` (NED) -> ``MultiDOFJointTrajectory`` (ENU; one joint)."""
    msg = MultiDOFJointTrajectory()
    msg.header.frame_id = frame_id
    msg.joint_names = [BODY]
    for k in range(len(path.t)):
        pt = MultiDOFJointTrajectoryPoint()
        sec = math.floor(float(path.t[k]))
        pt.time_from_start.sec = int(sec)
        pt.time_from_start.nanosec = min(round((float(path.t[k]) - sec) * 1e9), 999_999_999)
        tr, vel, acc = Transform(), Twist(), Twist()
        e = frames.world_vec(path.p[k])
        tr.translation.x, tr.translation.y, tr.translation.z = (float(c) for c in e)
        y = -float(path.yaw[k])
        tr.rotation.z, tr.rotation.w = math.sin(y / 2.0), math.cos(y / 2.0)
        ev, ea = frames.world_vec(path.v[k]), frames.world_vec(path.a[k])
        vel.linear.x, vel.linear.y, vel.linear.z = (float(c) for c in ev)
        acc.linear.x, acc.linear.y, acc.linear.z = (float(c) for c in ea)
        pt.transforms, pt.velocities, pt.accelerations = [tr], [vel], [acc]
        msg.points.append(pt)
    return msg


# -- the request record ---------------------------------------------------------------------

@dataclass(frozen=True)
class RequestRecord:
    """One request as the node applied it: ``index`` (0, 1, ...; None: not applied to flight
    phases: a malformed message, or a node without them), node-clock time ``t`` (s), the
    action and arguments of :meth:`ControlLoop.request`, the answer, and ``pose_ns``: the
    stamp (ns) of the newest pose the node had taken (None: none yet)."""

    index: int | None
    t: float
    action: str
    args: Mapping[str, Any]
    ok: bool
    message: str
    pose_ns: int | None = None


def _encode(value: Any) -> Any:
    if isinstance(value, SampledPath):
        return {"sampled_path": {k: np.asarray(getattr(value, k)).tolist()
                                 for k in ("t", "p", "v", "a", "yaw")}}
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


def _decode(value: Any) -> Any:
    if isinstance(value, dict) and "sampled_path" in value:
        d = value["sampled_path"]
        return SampledPath(*(np.asarray(d[k], dtype=np.float64)
                             for k in ("t", "p", "v", "a", "yaw")))
    return value


def request_to_msg(rec: RequestRecord) -> DiagnosticStatus:
    values = [KeyValue(key="index", value="none" if rec.index is None else str(rec.index)),
              KeyValue(key="t", value=repr(float(rec.t))),
              KeyValue(key="pose_ns", value="none" if rec.pose_ns is None else str(rec.pose_ns))]
    values += [KeyValue(key=k, value=json.dumps(_encode(v))) for k, v in rec.args.items()]
    return DiagnosticStatus(level=DiagnosticStatus.OK if rec.ok else DiagnosticStatus.WARN,
                            name=rec.action, message=rec.message, hardware_id="quadnn",
                            values=values)


def request_from_msg(msg: DiagnosticStatus) -> RequestRecord:
    """Raises ValueError on a record without ``index`` or ``t``."""
    kv = {v.key: v.value for v in msg.values}
    if "index" not in kv or "t" not in kv:
        raise ValueError(f"request record {msg.name!r}: expected values 'index' and 't', got "
                         f"{sorted(kv)}")
    index = None if kv["index"] == "none" else int(kv["index"])
    pose = kv.get("pose_ns", "none")
    args = {k: _decode(json.loads(v)) for k, v in kv.items()
            if k not in ("index", "t", "pose_ns")}
    return RequestRecord(index, float(kv["t"]), str(msg.name), args,
                         msg.level == DiagnosticStatus.OK, str(msg.message),
                         None if pose == "none" else int(pose))


__all__ = ["RequestRecord", "goal_from_msg", "goal_to_msg", "request_from_msg",
           "request_to_msg", "trajectory_from_msg", "trajectory_to_msg", "yaw_of_quaternion"]
