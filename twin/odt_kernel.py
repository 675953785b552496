"""The ODT's tick arithmetic, compiled (numba): the clevis's command pose, its twist, the sync and hold checks.

:mod:`twinscope.twin.odt` calls these on NumPy poses and on what PyBullet returns; the rotations,
quaternions and products are :mod:`twinscope.twin.spatial`'s.

Legend: ``T_a_b`` is the 4x4 pose of frame b in frame a; quaternions are PyBullet's (x, y, z, w)
here (every name says ``xyzw``), converted at this boundary.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from twinscope.twin.spatial import log3, matrix_from_quat_wxyz, mul3_bt, mul4, quat_wxyz_from_matrix, rotation_angle

Vector3 = tuple[float, float, float]
QuatXyzw = tuple[float, float, float, float]


@njit(cache=True)
def pose_from_bullet(position: tuple[float, ...], xyzw: tuple[float, ...], T: np.ndarray) -> None:
    """The 4x4 pose T of a PyBullet position [m] and quaternion (x, y, z, w), normalised first."""
    x, y, z, w = xyzw
    matrix_from_quat_wxyz(w, x, y, z, T)
    T[0, 3], T[1, 3], T[2, 3] = position
    T[3, 0], T[3, 1], T[3, 2], T[3, 3] = 0.0, 0.0, 0.0, 1.0


@njit(cache=True)
def bullet_quaternion(R: np.ndarray) -> QuatXyzw:
    """PyBullet's quaternion (x, y, z, w), w >= 0, of the rotation R (the top-left 3 x 3 is read)."""
    w, x, y, z = quat_wxyz_from_matrix(R)
    return x, y, z, w


@njit(cache=True)
def command_pose(T_world_tcp: np.ndarray, T_tcp_clevis: np.ndarray, T_world_clevis: np.ndarray) -> tuple[bool, Vector3, QuatXyzw]:
    """T_world_clevis = T_world_tcp T_tcp_clevis (into the given 4x4), and the clevis pose for PyBullet.

    Returns (finite, position [m], quaternion x y z w): finite is False when the command holds a NaN
    or an infinity, and then nothing else is meaningful.
    """
    total = 0.0
    for i in range(4):
        for j in range(4):
            total += T_world_tcp[i, j]
    if not math.isfinite(total):
        return False, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)
    mul4(T_world_tcp, T_tcp_clevis, T_world_clevis)
    return True, (T_world_clevis[0, 3], T_world_clevis[1, 3], T_world_clevis[2, 3]), bullet_quaternion(T_world_clevis)


@njit(cache=True)
def clevis_twist(T0: np.ndarray, T1: np.ndarray, inv_dt: float, gravity_dt: float) -> tuple[Vector3, Vector3]:
    """Twist that takes the clevis from pose T0 to T1 (world) in time 1 / inv_dt.

    Returns (linear velocity [m/s], angular velocity [rad/s]), world axes; gravity_dt [m/s] is added
    to the linear velocity's z (gravity acts on the body during the step).
    """
    vx = (T1[0, 3] - T0[0, 3]) * inv_dt
    vy = (T1[1, 3] - T0[1, 3]) * inv_dt
    vz = (T1[2, 3] - T0[2, 3]) * inv_dt + gravity_dt
    turn = np.empty((3, 3))
    mul3_bt(T1, T0, turn)  # R1 R0^T
    wx, wy, wz = log3(turn)
    return (vx, vy, vz), (wx * inv_dt, wy * inv_dt, wz * inv_dt)


@njit(cache=True)
def tcp_offset(
    position: tuple[float, ...], xyzw: tuple[float, ...], T_world_tcp: np.ndarray, T_clevis_tcp: np.ndarray
) -> tuple[float, float]:
    """Distance [m] and rotation angle [rad] from the TCP of a clevis pose (PyBullet's) to T_world_tcp."""
    T_world_clevis = np.empty((4, 4))
    pose_from_bullet(position, xyzw, T_world_clevis)
    T_physics = np.empty((4, 4))
    mul4(T_world_clevis, T_clevis_tcp, T_physics)
    dx, dy, dz = T_physics[0, 3] - T_world_tcp[0, 3], T_physics[1, 3] - T_world_tcp[1, 3], T_physics[2, 3] - T_world_tcp[2, 3]
    return math.sqrt(dx * dx + dy * dy + dz * dz), rotation_angle(T_physics, T_world_tcp)


@njit(cache=True)
def hold_slip(
    T_world_clevis: np.ndarray, T_clevis_ring: np.ndarray, position: tuple[float, ...], xyzw: tuple[float, ...]
) -> tuple[float, float]:
    """How far a held ring has moved from where its hold keeps it: distance [m], rotation angle [rad].

    The hold keeps the ring at T_clevis_ring in the clevis, which is at T_world_clevis; the ring is
    at position, xyzw (PyBullet's, world).
    """
    expected = np.empty((4, 4))
    mul4(T_world_clevis, T_clevis_ring, expected)
    actual = np.empty((4, 4))
    pose_from_bullet(position, xyzw, actual)
    dx, dy, dz = actual[0, 3] - expected[0, 3], actual[1, 3] - expected[1, 3], actual[2, 3] - expected[2, 3]
    return math.sqrt(dx * dx + dy * dy + dz * dz), rotation_angle(expected, actual)


@njit(cache=True)
def carried_pose(
    T_world_clevis: np.ndarray,
    position: tuple[float, ...],
    xyzw: tuple[float, ...],
    ring_position: tuple[float, ...],
    ring_xyzw: tuple[float, ...],
) -> tuple[Vector3, QuatXyzw]:
    """Where a ring held at (ring_position, ring_xyzw) goes when the clevis moves from (position, xyzw) to
    T_world_clevis, carried rigidly: T_world_clevis T_clevis_ring. PyBullet's poses in and out."""
    A = np.empty((4, 4))
    pose_from_bullet(position, xyzw, A)
    R = np.empty((4, 4))
    pose_from_bullet(ring_position, ring_xyzw, R)
    A_inv = np.zeros((4, 4))  # the rigid inverse of A
    for i in range(3):
        for j in range(3):
            A_inv[i, j] = A[j, i]
        A_inv[i, 3] = -(A[0, i] * A[0, 3] + A[1, i] * A[1, 3] + A[2, i] * A[2, 3])
    A_inv[3, 3] = 1.0
    T_clevis_ring = np.empty((4, 4))
    mul4(A_inv, R, T_clevis_ring)
    T = np.empty((4, 4))
    mul4(T_world_clevis, T_clevis_ring, T)
    return (T[0, 3], T[1, 3], T[2, 3]), bullet_quaternion(T)


__all__ = ["bullet_quaternion", "carried_pose", "clevis_twist", "command_pose", "hold_slip", "pose_from_bullet", "tcp_offset"]
