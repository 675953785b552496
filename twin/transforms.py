"""Rotations as unit quaternions in the project's order, w x y z.

Rotation matrices are what the twins exchange; quaternions appear only where a library wants them.
Every quaternion held by twinscope is ``(w, x, y, z)`` with ``w >= 0``. PyBullet's ``(x, y, z, w)``
is converted in one place only, in :mod:`twinscope.twin.odt`.

The functions use plain floats or are compiled (no NumPy dispatch) because the physics tick calls them at 1 kHz.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

QuatWxyz = tuple[float, float, float, float]


def quat_wxyz_from_matrix(R: np.ndarray) -> QuatWxyz:
    """Unit quaternion (w, x, y, z), w >= 0, of a 3x3 rotation matrix (Shepperd's method)."""
    return quat_wxyz_of_rotation(np.asarray(R, dtype=float))


@njit(cache=True)
def quat_wxyz_of_rotation(R: np.ndarray) -> QuatWxyz:
    """:func:`quat_wxyz_from_matrix` compiled, for kernels: R (3x3, or a pose whose rotation block is read)."""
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
    return (w / norm, x / norm, y / norm, z / norm)


def matrix_from_quat_wxyz(q: QuatWxyz | tuple[float, ...]) -> np.ndarray:
    """3x3 rotation matrix of a quaternion (w, x, y, z); the quaternion is normalised first."""
    w, x, y, z = q
    n = w * w + x * x + y * y + z * z
    s = 2.0 / n
    return np.array(
        [
            [1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)],
            [s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)],
            [s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)],
        ]
    )


def rotation_angle(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle [rad] of the rotation that takes orientation R_a to R_b."""
    cos = 0.5 * (float(np.einsum("ij,ij->", R_a, R_b)) - 1.0)
    return math.acos(min(1.0, max(-1.0, cos)))
