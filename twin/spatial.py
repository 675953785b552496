"""Rotations, poses and small vector operations: the one implementation every kernel and module uses.

Every function is compiled with numba (``cache=True``) and callable from Python as well: kernels
call them on their own arrays, Python code on NumPy arrays. Small results come back as tuples of
floats (no allocation); matrices are written into an ``out`` array the caller owns.

Conventions: rotation matrices R (3 x 3), poses T (4 x 4, ``T_a_b`` frame b in frame a); a rotation
vector is axis times angle [rad] (``log3`` / ``exp3``); quaternions are ``(w, x, y, z)`` with
``w >= 0`` (PyBullet's ``xyzw`` is converted in :mod:`twinscope.twin.odt` only).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

QuatWxyz = tuple[float, float, float, float]
Vector3 = tuple[float, float, float]

_SMALL_ANGLE = 1e-4  # [rad] below: sin(a) / a and (1 - cos a) / a^2 by their series
_NEAR_HALF_TURN = 1e-3  # [rad] from pi: the axis from the symmetric part


@njit(cache=True)
def log3(R: np.ndarray) -> Vector3:
    """Rotation vector [rad] of the rotation R (the top-left 3 x 3 of R is read, so a pose works too).

    Accurate near 0 (series of angle / sin) and near a half turn, where the axis comes from the
    symmetric part (R + R^T) / 2 - cos I = (1 - cos) a a^T and its sign from the skew part.
    """
    vx, vy, vz = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]  # 2 sin(angle) axis
    cos_angle = min(1.0, max(-1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))
    angle = math.atan2(0.5 * math.sqrt(vx * vx + vy * vy + vz * vz), cos_angle)
    if angle < _SMALL_ANGLE:
        k = 0.5 * (1.0 + angle * angle / 6.0)
        return k * vx, k * vy, k * vz
    if angle < math.pi - _NEAR_HALF_TURN:
        k = 0.5 * angle / math.sin(angle)
        return k * vx, k * vy, k * vz
    i = 0
    if R[1, 1] > R[i, i]:
        i = 1
    if R[2, 2] > R[i, i]:
        i = 2
    bx = 0.5 * (R[0, i] + R[i, 0]) - (cos_angle if i == 0 else 0.0)
    by = 0.5 * (R[1, i] + R[i, 1]) - (cos_angle if i == 1 else 0.0)
    bz = 0.5 * (R[2, i] + R[i, 2]) - (cos_angle if i == 2 else 0.0)
    norm = math.sqrt(bx * bx + by * by + bz * bz)
    if bx * vx + by * vy + bz * vz < 0.0:  # the skew part is 2 sin(angle) a with sin(angle) >= 0
        norm = -norm
    return angle * bx / norm, angle * by / norm, angle * bz / norm


@njit(cache=True)
def exp3(vx: float, vy: float, vz: float, out: np.ndarray) -> None:
    """Rotation matrix of the rotation vector v [rad] (Rodrigues), into the top-left 3 x 3 of out."""
    t2 = vx * vx + vy * vy + vz * vz
    if t2 < _SMALL_ANGLE * _SMALL_ANGLE:
        a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0  # sin(t) / t, (1 - cos t) / t^2
    else:
        t = math.sqrt(t2)
        a, b = math.sin(t) / t, (1.0 - math.cos(t)) / t2
    out[0, 0] = 1.0 - b * (vy * vy + vz * vz)
    out[1, 1] = 1.0 - b * (vx * vx + vz * vz)
    out[2, 2] = 1.0 - b * (vx * vx + vy * vy)
    out[0, 1], out[1, 0] = b * vx * vy - a * vz, b * vx * vy + a * vz
    out[0, 2], out[2, 0] = b * vx * vz + a * vy, b * vx * vz - a * vy
    out[1, 2], out[2, 1] = b * vy * vz - a * vx, b * vy * vz + a * vx


@njit(cache=True)
def rotation_angle(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle [rad] of the rotation taking orientation R_a to R_b (top-left 3 x 3 blocks)."""
    trace = 0.0
    for i in range(3):
        for j in range(3):
            trace += R_a[i, j] * R_b[i, j]
    return math.acos(min(1.0, max(-1.0, 0.5 * (trace - 1.0))))


@njit(cache=True)
def quat_wxyz_from_matrix(R: np.ndarray) -> QuatWxyz:
    """Unit quaternion (w, x, y, z), w >= 0, of the rotation R (top-left 3 x 3; Shepperd's method)."""
    m00, m01, m02 = R[0, 0], R[0, 1], R[0, 2]
    m10, m11, m12 = R[1, 0], R[1, 1], R[1, 2]
    m20, m21, m22 = R[2, 0], R[2, 1], R[2, 2]
    trace = m00 + m11 + m22
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        w, x, y, z = 0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s
    elif m00 >= m11 and m00 >= m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        w, x, y, z = (m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s
    elif m11 >= m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        w, x, y, z = (m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        w, x, y, z = (m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0.0:
        norm = -norm
    return w / norm, x / norm, y / norm, z / norm


@njit(cache=True)
def matrix_from_quat_wxyz(w: float, x: float, y: float, z: float, out: np.ndarray) -> None:
    """Rotation matrix of the quaternion (w, x, y, z), normalised first, into the top-left 3 x 3 of out."""
    s = 2.0 / (w * w + x * x + y * y + z * z)
    out[0, 0], out[0, 1], out[0, 2] = 1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)
    out[1, 0], out[1, 1], out[1, 2] = s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)
    out[2, 0], out[2, 1], out[2, 2] = s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)


@njit(cache=True)
def quat_multiply(a: QuatWxyz, b: QuatWxyz) -> QuatWxyz:
    """Hamilton product a b of quaternions (w, x, y, z): the rotation b, then a."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


@njit(cache=True)
def mul3(A: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    """out = A B of 3 x 3 blocks (top-left blocks of A, B; out may be neither)."""
    for i in range(3):
        a0, a1, a2 = A[i, 0], A[i, 1], A[i, 2]
        for j in range(3):
            out[i, j] = a0 * B[0, j] + a1 * B[1, j] + a2 * B[2, j]


@njit(cache=True)
def mul3_bt(A: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    """out = A B^T of 3 x 3 blocks (e.g. the rotation from orientation B to A in world axes)."""
    for i in range(3):
        a0, a1, a2 = A[i, 0], A[i, 1], A[i, 2]
        for j in range(3):
            out[i, j] = a0 * B[j, 0] + a1 * B[j, 1] + a2 * B[j, 2]


@njit(cache=True)
def mul4(A: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    """out = A B of rigid 4 x 4 poses (the last row of out is set to 0 0 0 1; out may be neither)."""
    for i in range(3):
        a0, a1, a2, a3 = A[i, 0], A[i, 1], A[i, 2], A[i, 3]
        for j in range(3):
            out[i, j] = a0 * B[0, j] + a1 * B[1, j] + a2 * B[2, j]
        out[i, 3] = a0 * B[0, 3] + a1 * B[1, 3] + a2 * B[2, 3] + a3
    out[3, 0], out[3, 1], out[3, 2], out[3, 3] = 0.0, 0.0, 0.0, 1.0


@njit(cache=True)
def transform_point(T: np.ndarray, px: float, py: float, pz: float) -> Vector3:
    """T p for a point p in T's child frame: its coordinates in T's parent frame."""
    return (
        T[0, 0] * px + T[0, 1] * py + T[0, 2] * pz + T[0, 3],
        T[1, 0] * px + T[1, 1] * py + T[1, 2] * pz + T[1, 3],
        T[2, 0] * px + T[2, 1] * py + T[2, 2] * pz + T[2, 3],
    )


@njit(cache=True)
def cross(ax: float, ay: float, az: float, bx: float, by: float, bz: float) -> Vector3:
    """a x b."""
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@njit(cache=True)
def limit_norm(x: float, y: float, z: float, limit: float) -> tuple[float, float, float, bool]:
    """The 3-vector scaled down to norm `limit` if longer, direction kept; and whether it was cut."""
    norm = math.sqrt(x * x + y * y + z * z)
    if norm > limit:
        k = limit / norm
        return x * k, y * k, z * k, True
    return x, y, z, False


@njit(cache=True)
def clamp(value: float, low: float, high: float) -> float:
    """value limited to [low, high]."""
    return min(max(value, low), high)


def rotation_from_quat_wxyz(q: QuatWxyz | tuple[float, ...]) -> np.ndarray:
    """A new 3 x 3 rotation matrix of a quaternion (w, x, y, z)."""
    R = np.empty((3, 3))
    w, x, y, z = q
    matrix_from_quat_wxyz(float(w), float(x), float(y), float(z), R)
    return R


def rotation_from_vector(v: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    """A new 3 x 3 rotation matrix of a rotation vector [rad]."""
    R = np.empty((3, 3))
    exp3(float(v[0]), float(v[1]), float(v[2]), R)
    return R


__all__ = [
    "QuatWxyz",
    "Vector3",
    "clamp",
    "cross",
    "exp3",
    "limit_norm",
    "log3",
    "matrix_from_quat_wxyz",
    "mul3",
    "mul3_bt",
    "mul4",
    "quat_multiply",
    "quat_wxyz_from_matrix",
    "rotation_angle",
    "rotation_from_quat_wxyz",
    "rotation_from_vector",
    "transform_point",
]
