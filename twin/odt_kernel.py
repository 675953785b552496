"""The arithmetic of the ODT's tick, compiled (numba): the clevis's command pose, its twist, the sync offset.

Each function replaces a few NumPy calls on 3-vectors and 4x4 poses, each of which costs more in call
overhead than in arithmetic. The maths is that of :mod:`twinscope.twin.odt`, which calls these.

Matrix products accumulate each entry as a chain of fused multiply-adds in index order,
``fma(a_2 b_2, fma(a_1 b_1, a_0 b_0))``, one rounding per step: the order in which the BLAS of
NumPy's ``dot`` forms the 3x3 and 4x4 products of the tick, so the physics sees the same numbers.

Legend: ``T_a_b`` is the 4x4 pose of frame b in frame a; quaternions are (w, x, y, z) unless a name
says ``xyzw`` (PyBullet's order).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from twinscope.twin.numerics import fma
from twinscope.twin.transforms import quat_wxyz_of_rotation


@njit(cache=True)
def command_pose(T_world_tcp: np.ndarray, T_tcp_clevis: np.ndarray, T_world_clevis: np.ndarray) -> tuple:
    """T_world_clevis = T_world_tcp T_tcp_clevis (into the given 4x4), and the clevis pose for PyBullet.

    Returns (finite, position [m], quaternion x y z w): finite is False when the command holds a NaN
    or an infinity (its sum is not finite), and then nothing else is meaningful.
    """
    total = 0.0
    for i in range(4):
        for j in range(4):
            total += T_world_tcp[i, j]
    if not math.isfinite(total):
        return False, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)
    for i in range(4):
        for j in range(4):
            acc = T_world_tcp[i, 0] * T_tcp_clevis[0, j]
            acc = fma(T_world_tcp[i, 1], T_tcp_clevis[1, j], acc)
            acc = fma(T_world_tcp[i, 2], T_tcp_clevis[2, j], acc)
            T_world_clevis[i, j] = fma(T_world_tcp[i, 3], T_tcp_clevis[3, j], acc)
    w, x, y, z = quat_wxyz_of_rotation(T_world_clevis)
    return True, (T_world_clevis[0, 3], T_world_clevis[1, 3], T_world_clevis[2, 3]), (x, y, z, w)


@njit(cache=True)
def clevis_twist(T0: np.ndarray, T1: np.ndarray, inv_dt: float, gravity_dt: float) -> tuple:
    """Twist that takes the clevis from pose T0 to T1 (world) in time 1 / inv_dt.

    Returns (linear velocity [m/s], angular velocity [rad/s]), world axes; gravity_dt [m/s] is added
    to the linear velocity's z (gravity acts on the body during the step).
    """
    vx = (T1[0, 3] - T0[0, 3]) * inv_dt
    vy = (T1[1, 3] - T0[1, 3]) * inv_dt
    vz = (T1[2, 3] - T0[2, 3]) * inv_dt + gravity_dt
    # dR = R1 R0^T, only the entries the rotation vector needs
    d = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            acc = T1[i, 0] * T0[j, 0]
            acc = fma(T1[i, 1], T0[j, 1], acc)
            d[i, j] = fma(T1[i, 2], T0[j, 2], acc)
    x = 0.5 * (d[2, 1] - d[1, 2])
    y = 0.5 * (d[0, 2] - d[2, 0])
    z = 0.5 * (d[1, 0] - d[0, 1])
    sine = math.sqrt(x * x + y * y + z * z)
    if sine < 1e-12:
        return (vx, vy, vz), (0.0, 0.0, 0.0)
    scale = math.atan2(sine, 0.5 * (d[0, 0] + d[1, 1] + d[2, 2] - 1.0)) / sine * inv_dt
    return (vx, vy, vz), (x * scale, y * scale, z * scale)


@njit(cache=True)
def tcp_offset(position: tuple, xyzw: tuple, T_world_tcp: np.ndarray, T_clevis_tcp: np.ndarray) -> tuple:
    """Distance [m] and rotation angle [rad] from the TCP of a clevis pose (PyBullet's) to T_world_tcp."""
    px, py, pz = position
    x, y, z, w = xyzw
    # R_world_clevis from its unit quaternion
    xx, yy, zz, xy, xz, yz, wx, wy, wz = x * x, y * y, z * z, x * y, x * z, y * z, w * x, w * y, w * z
    c00, c01, c02 = 1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)
    c10, c11, c12 = 2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)
    c20, c21, c22 = 2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)
    ax, ay, az = T_clevis_tcp[0, 3], T_clevis_tcp[1, 3], T_clevis_tcp[2, 3]
    dx = c00 * ax + c01 * ay + c02 * az + px - T_world_tcp[0, 3]
    dy = c10 * ax + c11 * ay + c12 * az + py - T_world_tcp[1, 3]
    dz = c20 * ax + c21 * ay + c22 * az + pz - T_world_tcp[2, 3]
    # trace((R_world_clevis R_clevis_tcp)^T R_world_tcp) = <R_world_clevis, R_world_tcp R_clevis_tcp^T>
    r, b = T_world_tcp, T_clevis_tcp
    trace = (
        c00 * (r[0, 0] * b[0, 0] + r[0, 1] * b[0, 1] + r[0, 2] * b[0, 2])
        + c01 * (r[0, 0] * b[1, 0] + r[0, 1] * b[1, 1] + r[0, 2] * b[1, 2])
        + c02 * (r[0, 0] * b[2, 0] + r[0, 1] * b[2, 1] + r[0, 2] * b[2, 2])
        + c10 * (r[1, 0] * b[0, 0] + r[1, 1] * b[0, 1] + r[1, 2] * b[0, 2])
        + c11 * (r[1, 0] * b[1, 0] + r[1, 1] * b[1, 1] + r[1, 2] * b[1, 2])
        + c12 * (r[1, 0] * b[2, 0] + r[1, 1] * b[2, 1] + r[1, 2] * b[2, 2])
        + c20 * (r[2, 0] * b[0, 0] + r[2, 1] * b[0, 1] + r[2, 2] * b[0, 2])
        + c21 * (r[2, 0] * b[1, 0] + r[2, 1] * b[1, 1] + r[2, 2] * b[1, 2])
        + c22 * (r[2, 0] * b[2, 0] + r[2, 1] * b[2, 1] + r[2, 2] * b[2, 2])
    )
    cosine = 0.5 * (trace - 1.0)
    return math.sqrt(dx * dx + dy * dy + dz * dz), math.acos(min(1.0, max(-1.0, cosine)))


@njit(cache=True)
def hold_slip(
    T_world_clevis: np.ndarray, p_clevis_ring: np.ndarray, q_clevis_ring: tuple, clevis_xyzw: tuple, position: tuple, xyzw: tuple
) -> tuple:
    """How far a held ring has moved from where its hold keeps it: distance [m], rotation angle [rad].

    The hold keeps the ring at p_clevis_ring, q_clevis_ring (w x y z) in the clevis, which is at
    T_world_clevis (its quaternion clevis_xyzw); the ring is at position, xyzw (PyBullet's, world).
    Plain products, one rounding each: the result is only held against the slip limits.
    """
    ax, ay, az = p_clevis_ring[0], p_clevis_ring[1], p_clevis_ring[2]
    ex = position[0] - (T_world_clevis[0, 0] * ax + T_world_clevis[0, 1] * ay + T_world_clevis[0, 2] * az + T_world_clevis[0, 3])
    ey = position[1] - (T_world_clevis[1, 0] * ax + T_world_clevis[1, 1] * ay + T_world_clevis[1, 2] * az + T_world_clevis[1, 3])
    ez = position[2] - (T_world_clevis[2, 0] * ax + T_world_clevis[2, 1] * ay + T_world_clevis[2, 2] * az + T_world_clevis[2, 3])
    # expected orientation q_world_clevis q_clevis_ring (Hamilton product), against the actual one
    bx, by, bz, bw = clevis_xyzw
    cw, cx, cy, cz = q_clevis_ring
    qw = bw * cw - bx * cx - by * cy - bz * cz
    qx = bw * cx + bx * cw + by * cz - bz * cy
    qy = bw * cy - bx * cz + by * cw + bz * cx
    qz = bw * cz + bx * cy - by * cx + bz * cw
    x, y, z, w = xyzw
    return math.sqrt(ex * ex + ey * ey + ez * ez), 2.0 * math.acos(min(1.0, abs(qw * w + qx * x + qy * y + qz * z)))
