"""Rotation helpers on SO(3) (NED/FRD conventions of :mod:`quadnn_core`).

Quaternions are stored ``[x, y, z, w]`` (the ``geometry_msgs`` order), Hamilton convention, and
represent the same body-to-inertial rotation as ``R``. The ``*_c`` kernels work on components
(a rotation is its 9 entries, row-major), floats or ``(B,)`` rows (:mod:`quadnn_core.ops`); the
array functions below are those kernels on one rotation.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from quadnn_core.ops import SCALAR, Comps, Ops

FloatArray = NDArray[np.float64]

E3: FloatArray = np.array([0.0, 0.0, 1.0])


def skew(a: FloatArray) -> FloatArray:
    """Return ``S(a)``, shape (3, 3), such that ``S(a) b = a x b``."""
    return np.array(
        [[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]], dtype=np.float64
    )


def vee(S: FloatArray) -> FloatArray:
    """Inverse of :func:`skew` for a (3, 3) skew-symmetric matrix; returns shape (3,)."""
    return np.array([S[2, 1], S[0, 2], S[1, 0]], dtype=np.float64)


def expm_c(a: Any, b: Any, c: Any, ns: Ops = SCALAR) -> list[Any]:
    """Rodrigues' formula ``exp(S(phi))``, ``phi = (a, b, c)`` rad: 9 entries, row-major."""
    angle = ns.sqrt(a * a + b * b + c * c)
    small = angle < 1e-8
    safe = ns.where(small, 1.0, angle)
    sa = ns.where(small, 1.0, ns.sin(safe) / safe)
    sb = ns.where(small, 0.5, (1.0 - ns.cos(safe)) / (safe * safe))
    # I + sa K + sb K K,  K = S(phi) = [[0, -c, b], [c, 0, -a], [-b, a, 0]]
    aa, bb, cc = a * a, b * b, c * c
    ab, ac, bc = a * b, a * c, b * c
    return [1.0 + sb * (-cc - bb), -sa * c + sb * ab, sa * b + sb * ac,
            sa * c + sb * ab, 1.0 + sb * (-cc - aa), -sa * a + sb * bc,
            -sa * b + sb * ac, sa * a + sb * bc, 1.0 + sb * (-bb - aa)]


def matmul_c(A: Comps, B: Comps, transpose_a: bool = False) -> list[Any]:
    """``A @ B`` (or ``A^T @ B``) of row-major 3x3 entries."""
    out = []
    for i in range(3):
        a0, a1, a2 = (A[i], A[3 + i], A[6 + i]) if transpose_a else A[3 * i:3 * i + 3]
        for j in range(3):
            out.append(a0 * B[j] + a1 * B[3 + j] + a2 * B[6 + j])
    return out


def matmul_stacked(A: FloatArray, B: FloatArray) -> FloatArray:
    """:func:`matmul_c` of ``(3, 3, ...)`` stacks (rows on the trailing axes), in three numpy
    calls: the same products summed in the same order."""
    out: FloatArray = (A[:, :, None] * B[None]).sum(axis=1)
    return out


def logm_c(R: Comps, ns: Ops = SCALAR) -> tuple[list[Any], Any]:
    """Rotation vector of ``R`` (9 entries) and whether the angle is within 1e-4 of pi, where
    the antisymmetric part vanishes and :func:`logm_so3` takes the symmetric one instead."""
    cos_angle = ns.minimum(1.0, ns.maximum(-1.0, 0.5 * ((R[0] + R[4] + R[8]) - 1.0)))
    angle = ns.acos(cos_angle)
    small = angle < 1e-6
    f = ns.where(small, 0.5, angle / (2.0 * ns.sin(ns.where(small, 1.0, angle))))
    return [f * (R[7] - R[5]), f * (R[2] - R[6]), f * (R[3] - R[1])], math.pi - angle < 1e-4


def logm_any(R: Comps, ns: Ops = SCALAR) -> list[Any]:
    """:func:`logm_c` with the angles near pi through :func:`logm_so3`'s symmetric branch."""
    phi, near_pi = logm_c(R, ns)
    if not ns.any(near_pi):
        return phi
    if ns.scalar:
        out1: list[Any] = logm_so3(np.array(R, dtype=np.float64).reshape(3, 3)).tolist()
        return out1
    out = np.array(phi)
    Rm = np.array(R)
    for b in np.flatnonzero(near_pi).tolist():  # rare: the scalar code
        out[:, b] = logm_so3(Rm[:, b].reshape(3, 3))
    return list(out)


def quat_to_rot_c(x: Any, y: Any, z: Any, w: Any) -> list[Any]:
    """Row-major rotation of the unit quaternion ``[x, y, z, w]`` (not re-normalised here)."""
    return [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]


def rot_to_quat_c(R: Comps, ns: Ops = SCALAR) -> list[Any]:
    """Unit quaternion ``[x, y, z, w]``, ``w >= 0``, of ``R`` (9 entries; Shepperd)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    t = r00 + r11 + r22
    b1 = t > 0.0
    if ns.all(b1):  # the usual case: no branches
        s = 2.0 * ns.sqrt(t + 1.0)
        q = [(r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s, 0.25 * s]
    else:
        where = ns.where
        b2 = ns.where(b1, False, (r00 > r11) & (r00 > r22))
        b3 = ns.where(b1 | b2, False, r11 > r22)

        def sq(x: Any) -> tuple[Any, Any]:  # 2 sqrt(x) and a divisor safe off its branch
            s = 2.0 * ns.sqrt(ns.abs(x))
            return s, where(s > 0.0, s, 1.0)

        s1, d1 = sq(where(b1, t, 0.0) + 1.0)
        s2, d2 = sq(1.0 + r00 - r11 - r22)
        s3, d3 = sq(1.0 + r11 - r00 - r22)
        s4, d4 = sq(1.0 + r22 - r00 - r11)

        def pick(v1: Any, v2: Any, v3: Any, v4: Any) -> Any:
            return where(b1, v1, where(b2, v2, where(b3, v3, v4)))

        q = [pick((r21 - r12) / d1, 0.25 * s2, (r01 + r10) / d3, (r02 + r20) / d4),
             pick((r02 - r20) / d1, (r01 + r10) / d2, 0.25 * s3, (r12 + r21) / d4),
             pick((r10 - r01) / d1, (r02 + r20) / d2, (r12 + r21) / d3, 0.25 * s4),
             pick(0.25 * s1, (r21 - r12) / d2, (r02 - r20) / d3, (r10 - r01) / d4)]
    neg = q[3] < 0.0
    if ns.any(neg):
        q = [ns.where(neg, -x, x) for x in q]
    n = ns.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return [q[0] / n, q[1] / n, q[2] / n, q[3] / n]


def expm_so3(phi: FloatArray) -> FloatArray:
    """Rodrigues' formula: ``exp(S(phi))`` for a rotation vector ``phi`` (rad), shape (3,)."""
    a, b, c = (float(x) for x in phi)
    return np.array(expm_c(a, b, c)).reshape(3, 3)


def logm_so3(R: FloatArray) -> FloatArray:
    """Rotation vector ``phi`` (rad, shape (3,)) with ``expm_so3(phi) == R``, ``|phi| <= pi``."""
    phi, near_pi = logm_c(np.asarray(R, dtype=np.float64).ravel().tolist())
    if not near_pi:
        return np.array(phi)
    # Near pi the antisymmetric part vanishes: take the axis from the symmetric part.
    angle = math.acos(min(1.0, max(-1.0, 0.5 * (float(np.trace(R)) - 1.0))))
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    B = 0.5 * (R + np.eye(3))
    k = int(np.argmax(np.diag(B)))
    axis = B[:, k] / math.sqrt(max(B[k, k], 1e-300))
    if float(axis @ w) < 0.0:
        axis = -axis
    return np.asarray(angle * axis / np.linalg.norm(axis), dtype=np.float64)


def orthonormalize(R: FloatArray) -> FloatArray:
    """Project a near-rotation matrix back onto SO(3) (polar decomposition via SVD)."""
    U, _, Vt = np.linalg.svd(R)
    Q = U @ Vt
    if np.linalg.det(Q) < 0.0:
        U[:, -1] = -U[:, -1]
        Q = U @ Vt
    return np.asarray(Q, dtype=np.float64)


def quat_to_rot(q_xyzw: FloatArray) -> FloatArray:
    """Rotation matrix from a unit quaternion ``[x, y, z, w]`` (not re-normalised here)."""
    x, y, z, w = (float(c) for c in q_xyzw)
    return np.array(quat_to_rot_c(x, y, z, w)).reshape(3, 3)


def rot_to_quat(R: FloatArray) -> FloatArray:
    """Unit quaternion ``[x, y, z, w]`` with ``w >= 0`` from a rotation matrix (Shepperd)."""
    return np.array(rot_to_quat_c(np.asarray(R, dtype=np.float64).ravel().tolist()))


def yaw_of(R: FloatArray) -> float:
    """Yaw angle (rad) of a body-to-NED rotation, ZYX Euler convention."""
    return math.atan2(float(R[1, 0]), float(R[0, 0]))


def rot_z(yaw: float) -> FloatArray:
    """Rotation about the inertial z (down) axis by ``yaw`` rad."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
