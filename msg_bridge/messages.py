"""ROS 2 message <-> quadnn_core conversions (pure functions; frames in :mod:`.frames`).

Every ``*_to_msg`` builds a fresh message with explicit ``float()`` coercion (generated setters
refuse numpy scalars); every ``*_from_msg`` returns core-frame numpy arrays. Messages use
REP-103 ENU/FLU unless ``ned=True`` says the other side already speaks the core's frames.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, Vector3Stamped, WrenchStamped
from nav_msgs.msg import Odometry
from numpy.typing import NDArray

from msg_bridge import frames
from quadnn_core.so3 import rot_z
from quadnn_core.types import Command, ReferenceSample, VehicleState

FloatArray = NDArray[np.float64]


def time_msg(t: float) -> Time:
    """Seconds -> ``builtin_interfaces/Time``.

    Raises
    ------
    ValueError
        If ``t`` is not finite or outside the message's range (:func:`frames.sec_to_stamp`).
    """
    sec, nsec = frames.sec_to_stamp(t)
    return Time(sec=sec, nanosec=nsec)


def time_of(msg_stamp: Time) -> float:
    """``builtin_interfaces/Time`` -> seconds."""
    return frames.stamp_to_sec(msg_stamp.sec, msg_stamp.nanosec)


def pose_from_msg(msg: PoseStamped, *, ned: bool = False) -> tuple[float, FloatArray, FloatArray]:
    """Mocap pose -> ``(stamp s, p (3,) m, q_xyzw (4,))`` in the core's frames.

    The quaternion is returned as received (converted, not normalised): the estimator checks
    its norm and says what was wrong.
    """
    pos, q = msg.pose.position, msg.pose.orientation
    p = np.array([pos.x, pos.y, pos.z], dtype=np.float64)
    quat = np.array([q.x, q.y, q.z, q.w], dtype=np.float64)
    if not ned:
        p, quat = frames.world_vec(p), frames.quaternion(quat)
    return time_of(msg.header.stamp), p, quat


def pose_to_msg(t: float, p: FloatArray, R: FloatArray, *, frame_id: str = "world",
                ned: bool = False) -> PoseStamped:
    """Core pose (NED position, body->NED rotation) -> ``PoseStamped``."""
    q = frames.quaternion_of_rotation(R)
    if not ned:
        p, q = frames.world_vec(p), frames.quaternion(q)
    msg = PoseStamped()
    msg.header.stamp = time_msg(t)
    msg.header.frame_id = frame_id
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(c) for c in p)
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = (float(c) for c in q)
    return msg


def wrench_to_msg(t: float, cmd: Command, *, frame_id: str = "base_link") -> WrenchStamped:
    """Thrust/torque command -> ``WrenchStamped`` in FLU: ``force.z = T``, ``torque = P tau``."""
    msg = WrenchStamped()
    msg.header.stamp = time_msg(t)
    msg.header.frame_id = frame_id
    msg.wrench.force.z = float(cmd.T)
    tx, ty, tz = frames.body_vec(cmd.tau)
    msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z = float(tx), float(ty), float(tz)
    return msg


def wrench_from_msg(msg: WrenchStamped) -> tuple[float, Command]:
    """``WrenchStamped`` (FLU) -> ``(stamp, Command)`` (FRD). Lateral forces are ignored."""
    tq = msg.wrench.torque
    tau = frames.body_vec(np.array([tq.x, tq.y, tq.z], dtype=np.float64))
    return time_of(msg.header.stamp), Command(float(msg.wrench.force.z), tau)


def reference_to_msg(t: float, ref: ReferenceSample, *, frame_id: str = "world") -> PoseStamped:
    """Reference position and yaw -> ``PoseStamped`` (ENU)."""
    return pose_to_msg(t, ref.p, rot_z(ref.yaw), frame_id=frame_id)


def vector_to_msg(t: float, v: FloatArray, *, frame_id: str = "world",
                  body: bool = False) -> Vector3Stamped:
    """A world (or, with ``body``, body) vector -> ``Vector3Stamped`` in ENU (FLU)."""
    w = frames.body_vec(v) if body else frames.world_vec(v)
    msg = Vector3Stamped()
    msg.header.stamp = time_msg(t)
    msg.header.frame_id = frame_id
    msg.vector.x, msg.vector.y, msg.vector.z = (float(c) for c in w)
    return msg


def vector_from_msg(msg: Vector3Stamped, *, body: bool = False) -> tuple[float, FloatArray]:
    """``Vector3Stamped`` (ENU or FLU) -> ``(stamp, core vector)``."""
    v = np.array([msg.vector.x, msg.vector.y, msg.vector.z], dtype=np.float64)
    return time_of(msg.header.stamp), frames.body_vec(v) if body else frames.world_vec(v)


def odometry_to_msg(t: float, x: VehicleState, *, frame_id: str = "world",
                    child_frame_id: str = "base_link") -> Odometry:
    """Ground truth -> ``nav_msgs/Odometry`` (pose in ENU, twist in the FLU body frame, as
    REP-105 has it: linear velocity ``R^T v`` and angular velocity ``Omega``, both in FLU)."""
    msg = Odometry()
    pose = pose_to_msg(t, x.p, x.R, frame_id=frame_id)
    msg.header = pose.header
    msg.child_frame_id = child_frame_id
    msg.pose.pose = pose.pose
    v_b = frames.body_vec(x.R.T @ x.v)
    w_b = frames.body_vec(x.Omega)
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    lin.x, lin.y, lin.z = (float(c) for c in v_b)
    ang.x, ang.y, ang.z = (float(c) for c in w_b)
    return msg


def odometry_from_msg(msg: Odometry) -> tuple[float, VehicleState]:
    """``nav_msgs/Odometry`` -> ``(stamp, VehicleState)`` in the core's frames."""
    pose = PoseStamped()
    pose.header = msg.header
    pose.pose = msg.pose.pose
    t, p, q = pose_from_msg(pose)
    R = frames.rotation_of_quaternion(q)
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    v = R @ frames.body_vec(np.array([lin.x, lin.y, lin.z], dtype=np.float64))
    Om = frames.body_vec(np.array([ang.x, ang.y, ang.z], dtype=np.float64))
    return t, VehicleState(p, v, R, Om)


def parameter_value(value_msg: Any) -> Any:
    """A ``rcl_interfaces/ParameterValue`` as the Python value rclpy gives (lists for arrays)."""
    from rclpy.parameter import parameter_value_to_python

    return parameter_value_to_python(value_msg)
