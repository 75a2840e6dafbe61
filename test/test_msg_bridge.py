"""msg_bridge: ROS messages <-> core types, against known answers and by round trip."""

from __future__ import annotations

import math

import numpy as np
import pytest

from msg_bridge import frames
from quadnn_core.so3 import expm_so3
from quadnn_core.types import Command, ReferenceSample, VehicleState

messages = pytest.importorskip("msg_bridge.messages")


def test_enu_height_becomes_negative_core_z() -> None:
    np.testing.assert_array_equal(frames.world_vec(np.array([1.0, 2.0, 1.5])), [1.0, -2.0, -1.5])


def test_level_flu_body_is_level_frd_body_and_yaw_flips_sign() -> None:
    np.testing.assert_allclose(frames.rotation(np.eye(3)), np.eye(3))
    # ENU yaw +30 deg (counter-clockwise seen from above) is core yaw -30 deg (z down).
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    R_enu = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    R = frames.rotation(R_enu)
    assert math.atan2(R[1, 0], R[0, 0]) == pytest.approx(-math.radians(30))


@pytest.mark.parametrize("seed", range(10))
def test_quaternion_conversion_is_the_rotation_conversion(seed: int) -> None:
    rng = np.random.default_rng(seed)
    R_enu = expm_so3(rng.normal(size=3))
    q_enu = frames.quaternion_of_rotation(R_enu)
    np.testing.assert_allclose(frames.rotation_of_quaternion(frames.quaternion(q_enu)),
                               frames.rotation(R_enu), atol=1e-12)


@pytest.mark.parametrize("t", [0.0, 1e-9, 0.5, 12.345678901, 1.7e9 + 0.25])
def test_stamps_round_trip_to_the_nanosecond(t: float) -> None:
    sec, nsec = frames.sec_to_stamp(t)
    assert 0 <= nsec < 1_000_000_000
    assert frames.stamp_to_sec(sec, nsec) == pytest.approx(t, abs=1e-9 + 4e-16 * t)


def test_non_finite_stamp_is_refused() -> None:
    with pytest.raises(ValueError, match="not finite"):
        frames.sec_to_stamp(float("nan"))


@pytest.mark.parametrize(("t", "stamp"), [
    (-(2.0**31), (-(2**31), 0)),  # the int32 ends of Time.sec, to the nanosecond
    (2.0**31 - 0.5, (2**31 - 1, 500_000_000)),
    (-0.25, (-1, 750_000_000)),
])
def test_stamps_at_the_ends_of_the_int32_seconds_convert(t: float,
                                                         stamp: tuple[int, int]) -> None:
    assert frames.sec_to_stamp(t) == stamp


@pytest.mark.parametrize("t", [2.0**31, -(2.0**31) - 1e-6, 1e300, -1.7976931348623157e308])
def test_stamps_beyond_the_int32_seconds_are_refused_naming_the_range(t: float) -> None:
    with pytest.raises(ValueError, match=r"outside the range of builtin_interfaces/Time "
                                         r"\[-2147483648, 2147483648\) s"):
        frames.sec_to_stamp(t)


@pytest.mark.parametrize("seed", range(5))
def test_pose_message_round_trip(seed: int) -> None:
    rng = np.random.default_rng(seed)
    p, R = rng.normal(size=3), expm_so3(rng.normal(size=3))
    msg = messages.pose_to_msg(3.25, p, R)
    t, p2, q2 = messages.pose_from_msg(msg)
    assert t == 3.25
    np.testing.assert_allclose(p2, p, atol=1e-15)
    np.testing.assert_allclose(frames.rotation_of_quaternion(q2), R, atol=1e-12)
    # and the message itself is ENU: z up
    assert msg.pose.position.z == pytest.approx(-p[2])


def test_pose_from_ned_mocap_is_not_converted() -> None:
    msg = messages.pose_to_msg(1.0, np.array([1.0, 2.0, -3.0]), np.eye(3), ned=True)
    _, p, q = messages.pose_from_msg(msg, ned=True)
    np.testing.assert_array_equal(p, [1.0, 2.0, -3.0])
    np.testing.assert_array_equal(q, [0.0, 0.0, 0.0, 1.0])


def test_wrench_carries_thrust_on_flu_z_and_flips_torque() -> None:
    cmd = Command(2.4, np.array([0.01, 0.02, -0.003]))
    msg = messages.wrench_to_msg(0.5, cmd)
    assert msg.wrench.force.z == 2.4 and msg.header.frame_id == "base_link"
    assert (msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z) == (0.01, -0.02, 0.003)
    t, back = messages.wrench_from_msg(msg)
    assert t == 0.5 and back.T == 2.4
    np.testing.assert_array_equal(back.tau, cmd.tau)


def test_numpy_scalars_are_coerced_for_message_setters() -> None:
    cmd = Command(np.float64(1.0), np.array([1, 2, 3], dtype=np.float32))  # type: ignore[arg-type]
    msg = messages.wrench_to_msg(np.float64(2.0), cmd)  # type: ignore[arg-type]
    assert isinstance(msg.wrench.force.z, float)


@pytest.mark.parametrize("seed", range(5))
def test_odometry_round_trip(seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = VehicleState(rng.normal(size=3), rng.normal(size=3), expm_so3(rng.normal(size=3)),
                     rng.normal(size=3))
    t, y = messages.odometry_from_msg(messages.odometry_to_msg(7.0, x))
    assert t == 7.0
    for a, b in ((x.p, y.p), (x.v, y.v), (x.R, y.R), (x.Omega, y.Omega)):
        np.testing.assert_allclose(b, a, atol=1e-12)


def test_vector_and_reference_messages() -> None:
    v = np.array([0.1, 0.2, 0.3])
    t, w = messages.vector_from_msg(messages.vector_to_msg(1.5, v))
    assert t == 1.5
    np.testing.assert_allclose(w, v)
    ref = ReferenceSample(p=np.array([1.0, 0.0, -2.0]), yaw=0.3)
    msg = messages.reference_to_msg(2.0, ref)
    assert msg.pose.position.z == 2.0
