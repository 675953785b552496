"""The arithmetic of the operator side's tick, compiled (numba): device step, teleoperation map, hand.

One kernel per part per tick (:func:`device_step` for :class:`~twinscope.app.operator.device.VirtualDevice`,
:func:`teleop_command` for :class:`~twinscope.app.operator.teleop.Teleoperation`, :func:`hand_wrench` for
:class:`~twinscope.app.operator.hand.HandImpedance`) in place of a dozen small NumPy and Pinocchio calls each;
the maths is that of those modules, see their docstrings.

The kernels do the same floating-point operations in the same order as the NumPy and Pinocchio code
they replace, so trials stay bit-identical: :func:`log3` and :func:`exp3` follow Pinocchio's
``log3`` / ``exp3`` (``pinocchio/src/spatial/log.hxx``, ``explog.hxx``) step by step, and the 3x3
products are fused multiply-add chains, c_ij = fma(a_i2, b_2j, fma(a_i1, b_1j, a_i0 b_0j)), which is
how NumPy's ``dot`` (OpenBLAS) computes them on x86-64 with FMA.

Legend: R_* rotation matrices, T_* 4x4 poses, w_* angular velocities [rad/s], device frame unless
named otherwise; wrenches [f; m] [N, N m].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from twinscope.twin.numerics import fma

_EPS = float(np.finfo(np.float64).eps)
_EXP3_TAYLOR = math.pow(_EPS, 1.0 / 4.0)  # Pinocchio's TaylorSeriesExpansion precision<3>
_LOG3_TAYLOR = math.pow(_EPS, 1.0 / 3.0)  # precision<2>


@njit(cache=True)
def _dot3(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float) -> float:
    """a . b of 3-vectors as an entry of NumPy's 3x3 product."""
    return fma(a2, b2, fma(a1, b1, a0 * b0))


@njit(cache=True)
def exp3(v0: float, v1: float, v2: float) -> tuple[float, float, float, float, float, float, float, float, float]:
    """Rotation matrix exp([v]x) of a rotation vector v [rad], row-major, as Pinocchio's exp3."""
    t2 = v0 * v0 + v1 * v1 + v2 * v2 + _EPS * _EPS
    t = math.sqrt(t2)
    st, ct = math.sin(t), math.cos(t)
    if t > _EXP3_TAYLOR:
        a_vxvx, a_vx = (1.0 - ct) / t2, st / t
    else:
        a_vxvx, a_vx, ct = 0.5 - t2 / 24.0, 1.0 - t2 / 6.0, 1.0 - t2 / 2.0
    s0, s1, s2 = a_vxvx * v0, a_vxvx * v1, a_vxvx * v2
    return (
        s0 * v0 + ct, s0 * v1 - a_vx * v2, s0 * v2 + a_vx * v1,
        s1 * v0 + a_vx * v2, s1 * v1 + ct, s1 * v2 - a_vx * v0,
        s2 * v0 - a_vx * v1, s2 * v1 + a_vx * v0, s2 * v2 + ct,
    )  # fmt: skip


@njit(cache=True)
def log3(
    r00: float, r01: float, r02: float, r10: float, r11: float, r12: float, r20: float, r21: float, r22: float
) -> tuple[float, float, float]:
    """Rotation vector [rad] of the rotation matrix R = [r_ij], as Pinocchio's log3.

    R is first re-orthonormalised (columns 0 and 1 normalised, 2 = 0 x 1, then 0 = 1 x 2); near a half
    turn the axis comes from the largest diagonal entry.
    """
    na = math.sqrt(r00 * r00 + r10 * r10 + r20 * r20)
    nb = math.sqrt(r01 * r01 + r11 * r11 + r21 * r21)
    a0, a1, a2 = r00 / na, r10 / na, r20 / na
    b0, b1, b2 = r01 / nb, r11 / nb, r21 / nb
    c0, c1, c2 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
    a0, a1, a2 = b1 * c2 - b2 * c1, b2 * c0 - b0 * c2, b0 * c1 - b1 * c0
    tr = a0 + (b1 + c2)
    cos_value = (tr - 1.0) / 2.0
    if cos_value >= -1.0 + _LOG3_TAYLOR:
        if tr > 3.0 - _LOG3_TAYLOR:  # acos(cos) = sqrt(2 (1 - cos)) near 0
            theta = math.sqrt(2.0 * (1.0 - cos_value) + _EPS * _EPS)
        else:
            theta = math.acos(cos_value)
        u0, u1, u2 = 0.5 * (b2 - c1), 0.5 * (c0 - a2), 0.5 * (a1 - b0)
        if theta >= _LOG3_TAYLOR:
            t = theta / math.sin(theta)
        else:
            n2 = u0 * u0 + u1 * u1 + u2 * u2
            t = 1.0 + n2 / 6.0 + n2 * n2 * 3.0 / 40.0
        return t * u0, t * u1, t * u2
    # Near a half turn: the axis from the largest of 2 M_kk - tr + 1 = 2 (1 - cos) a_k^2.
    M = (a0, b0, c0, a1, b1, c1, a2, b2, c2)  # the re-orthonormalised R, row-major
    d0, d1, d2 = 2.0 * a0 - tr + 1.0, 2.0 * b1 - tr + 1.0, 2.0 * c2 - tr + 1.0
    if d0 >= d1:
        i0, val = (0, d0) if d0 >= d2 else (2, d2)
    else:
        i0, val = (1, d1) if d1 >= d2 else (2, d2)
    i1, i2 = (i0 + 1) % 3, (i0 + 2) % 3
    s = math.sqrt(val + _EPS + _EPS * _EPS) * (1.0 if M[3 * i2 + i1] >= M[3 * i1 + i2] else -1.0)
    e0 = s / 2.0  # axis components i0, i1, i2 (unnormalised)
    e1 = 1.0 / (2.0 * s) * (M[3 * i1 + i0] + M[3 * i0 + i1])
    e2 = 1.0 / (2.0 * s) * (M[3 * i2 + i0] + M[3 * i0 + i2])
    w = 1.0 / (2.0 * s) * (M[3 * i2 + i1] - M[3 * i1 + i2])
    x, y, z = (e0, e1, e2) if i0 == 0 else ((e2, e0, e1) if i0 == 1 else (e1, e2, e0))
    norm = math.sqrt(x * x + y * y + z * z)
    theta = 2.0 * math.atan2(norm, w)
    return theta * (x / norm), theta * (y / norm), theta * (z / norm)


@njit(cache=True)
def _wall_speed(depth: float, speed: float, dt: float, inertia: float, stiffness: float, damping: float) -> float:
    """Velocity into a one-sided spring-damper wall after a tick, by backward Euler.

    depth: how far the body is in the wall now (negative: outside) [m or rad]; speed: its velocity
    into the wall after the other forces of the tick. Solves inertia (v' - speed) / dt =
    -stiffness (depth + dt v') - damping v' (implicit: the discrete wall dissipates energy, it never
    creates any), with the wall only ever pushing: if its damper would pull the spring acts alone,
    and a body that would stop short of the wall just reaches it.
    """
    if depth + dt * speed <= 0.0:
        return speed
    b = dt * dt * stiffness / inertia
    pushed = speed - b * depth / dt
    new = pushed / (1.0 + dt * damping / inertia + b)
    if new > speed:
        new = pushed / (1.0 + b)
    if depth + dt * new < 0.0:
        new = -depth / dt
    return new


# VirtualDevice's buffer (see device_step): state, pose, constants.
DEVICE_STATE, DEVICE_POSE, DEVICE_CONSTANTS, DEVICE_SIZE = 0, 11, 27, 53
# device_step's output: T_device_handle (row-major), v_device_handle, w_device_handle, rendered wrench.
DEVICE_OUT_SIZE = 28


@njit(cache=True)
def _rotation_wall(phi: float, w: float, limit: float, dt: float, inertia: float, stiffness: float, damping: float) -> float:
    """Angular velocity [rad/s] about one device axis after the rotation wall at |phi| = limit [rad]."""
    sign = 1.0 if phi + dt * w > 0.0 else -1.0
    if sign * (phi + dt * w) > limit:
        speed = sign * w
        new = _wall_speed(sign * phi - limit, speed, dt, inertia, stiffness, damping)
        if new != speed:
            return sign * new
    return w


@njit(cache=True)
def device_step(
    buf: np.ndarray, hand: np.ndarray, hand_grip_force: float, rendered_in: np.ndarray, rendered_grip_force: float, out: np.ndarray
) -> tuple[bool, bool, float, float, float]:
    """One tick of the virtual device (semi-implicit Euler, implicit walls), in place.

    buf (53,): the state [0, 11): p_device_handle [m], v_device_handle [m/s], w_device_handle [rad/s],
    grip angle [rad], grip rate [rad/s]; T_device_handle row-major [11, 27); the constants [27, 53):
    dt [s]; translation damping, workspace radius, dt / mass, mass, wall stiffness, wall damping,
    force limit; rotation damping, dt / inertia, inertia, wall stiffness, wall damping, torque limit,
    limits (3), free trace (below which no rotation wall can be reached this tick); grip lever arm,
    damping, inertia, angle_min, angle_max, wall stiffness, wall damping, force limit (SI units as in
    app/operator/device.py). hand, rendered_in (6,): the hand's and the requested rendered wrench [f; m] (zeros
    when assistance is off). Writes into out (28,) the new T_device_handle (row-major),
    v_device_handle, w_device_handle and the rendered wrench after the actuator limits. Returns (input
    finite, a workspace wall pushed, grip angle, grip rate, rendered grip force); with non-finite input
    nothing is changed.
    """
    c = buf[DEVICE_CONSTANTS:]
    dt, damping, radius, dt_mass, mass, wall_k, wall_d, force_limit = c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]
    rot_damping, dt_inertia, inertia, rot_k, rot_d, torque_limit = c[8], c[9], c[10], c[11], c[12], c[13]
    free_trace = c[17]
    lever_arm, grip_damping, grip_inertia, angle_min, angle_max = c[18], c[19], c[20], c[21], c[22]
    grip_k, grip_d, grip_force_limit = c[23], c[24], c[25]
    state = buf[DEVICE_STATE:DEVICE_POSE]
    T = buf[DEVICE_POSE:DEVICE_CONSTANTS]

    # Actuator limits on the rendered wrench, direction kept.
    fx, fy, fz, mx, my, mz = rendered_in[0], rendered_in[1], rendered_in[2], rendered_in[3], rendered_in[4], rendered_in[5]
    f_norm = math.sqrt(fx * fx + fy * fy + fz * fz)
    if f_norm > force_limit:
        s = force_limit / f_norm
        fx, fy, fz = fx * s, fy * s, fz * s
    m_norm = math.sqrt(mx * mx + my * my + mz * mz)
    if m_norm > torque_limit:
        s = torque_limit / m_norm
        mx, my, mz = mx * s, my * s, mz * s
    h0, h1, h2, h3, h4, h5 = hand[0], hand[1], hand[2], hand[3], hand[4], hand[5]
    total = h0 + h1 + h2 + h3 + h4 + h5 + fx + fy + fz + mx + my + mz + hand_grip_force + rendered_grip_force
    if not math.isfinite(total):
        return False, False, state[9], state[10], 0.0
    g_render = rendered_grip_force if rendered_grip_force < grip_force_limit else grip_force_limit
    g_render = g_render if g_render > -grip_force_limit else -grip_force_limit

    # Translation: free motion first, then the workspace wall along the outward normal.
    px, py, pz = state[0], state[1], state[2]
    vx, vy, vz = state[3], state[4], state[5]
    vx += dt_mass * (fx + h0 - damping * vx)
    vy += dt_mass * (fy + h1 - damping * vy)
    vz += dt_mass * (fz + h2 - damping * vz)
    at_limit = False
    qx, qy, qz = px + dt * vx, py + dt * vy, pz + dt * vz
    r = math.sqrt(qx * qx + qy * qy + qz * qz)
    if r > radius:
        nx, ny, nz = qx / r, qy / r, qz / r
        speed = vx * nx + vy * ny + vz * nz
        depth = px * nx + py * ny + pz * nz - radius
        change = _wall_speed(depth, speed, dt, mass, wall_k, wall_d) - speed
        if change != 0.0:
            vx, vy, vz = vx + change * nx, vy + change * ny, vz + change * nz
            at_limit = True
    px, py, pz = px + dt * vx, py + dt * vy, pz + dt * vz

    # Rotation: torques about the device axes; the walls act on the rotation vector's components.
    wx = state[6] + dt_inertia * (h3 + mx - rot_damping * state[6])
    wy = state[7] + dt_inertia * (h4 + my - rot_damping * state[7])
    wz = state[8] + dt_inertia * (h5 + mz - rot_damping * state[8])
    if T[0] + T[5] + T[10] < free_trace:
        phi = log3(T[0], T[1], T[2], T[4], T[5], T[6], T[8], T[9], T[10])
        walled = (
            _rotation_wall(phi[0], wx, c[14], dt, inertia, rot_k, rot_d),
            _rotation_wall(phi[1], wy, c[15], dt, inertia, rot_k, rot_d),
            _rotation_wall(phi[2], wz, c[16], dt, inertia, rot_k, rot_d),
        )
        if walled[0] != wx or walled[1] != wy or walled[2] != wz:
            at_limit = True
        wx, wy, wz = walled
    E = exp3(wx * dt, wy * dt, wz * dt)
    for i in range(3):  # out's pose: exp3(w dt) R_device_handle
        for j in range(3):
            out[4 * i + j] = _dot3(E[3 * i], E[3 * i + 1], E[3 * i + 2], T[j], T[4 + j], T[8 + j])
    out[3], out[7], out[11] = px, py, pz
    out[12], out[13], out[14], out[15] = 0.0, 0.0, 0.0, 1.0

    # Grip: the lever, then its end stops.
    g, g_rate = state[9], state[10]
    g_torque = lever_arm * (hand_grip_force + g_render) - grip_damping * g_rate
    g_rate = g_rate + dt * g_torque / grip_inertia
    if g + dt * g_rate < angle_min:
        g_rate = -_wall_speed(angle_min - g, -g_rate, dt, grip_inertia, grip_k, grip_d)
    elif g + dt * g_rate > angle_max:
        g_rate = _wall_speed(g - angle_max, g_rate, dt, grip_inertia, grip_k, grip_d)
    g = g + dt * g_rate

    for k in range(16):
        T[k] = out[k]
    state[0], state[1], state[2], state[3], state[4], state[5] = px, py, pz, vx, vy, vz
    state[6], state[7], state[8], state[9], state[10] = wx, wy, wz, g, g_rate
    out[16], out[17], out[18], out[19], out[20], out[21] = vx, vy, vz, wx, wy, wz
    out[22], out[23], out[24], out[25], out[26], out[27] = fx, fy, fz, mx, my, mz
    return True, at_limit, g, g_rate, g_render


# Teleoperation's mapping vector (see teleop_command).
MAPPING_SIZE = 43


@njit(cache=True)
def teleop_command(T_device_handle: np.ndarray, m: np.ndarray, device_grip_angle: float, command: np.ndarray) -> tuple[int, float]:
    """The TCP command T_world_tcp (4, 4) into command, and the instrument jaw opening [rad].

    m (43,): s R_world_device row-major [-]; p_anchor_handle (device) [m]; p_anchor_tcp (world) [m];
    trocar axis (world, unit); trocar depth offset, minimum and maximum TCP depth along the axis [m];
    gripper_angle_closed, gripper_angle_open [rad], grip gain [-], device_grip_closed [rad];
    R_world_device row-major; R_orientation = R_anchor_handle^T R_world_device^T R_anchor_tcp
    row-major (constant between anchors). Returns (-1 if the position or grip angle is not finite,
    else 1 if the position was moved along the trocar axis into the depth range and 0 if not; the
    jaw opening).
    """
    T = T_device_handle
    d0, d1, d2 = T[0, 3] - m[9], T[1, 3] - m[10], T[2, 3] - m[11]
    x = m[12] + m[0] * d0 + m[1] * d1 + m[2] * d2
    y = m[13] + m[3] * d0 + m[4] * d1 + m[5] * d2
    z = m[14] + m[6] * d0 + m[7] * d1 + m[8] * d2
    if not math.isfinite(x + y + z + device_grip_angle):
        return -1, 0.0
    for i in range(3):  # R_world_device R_device_handle, held in command's rotation block
        k = 25 + 3 * i
        for j in range(3):
            command[i, j] = _dot3(m[k], m[k + 1], m[k + 2], T[0, j], T[1, j], T[2, j])
    for i in range(3):  # ... times R_orientation
        a0, a1, a2 = command[i, 0], command[i, 1], command[i, 2]
        for j in range(3):
            command[i, j] = _dot3(a0, a1, a2, m[34 + j], m[37 + j], m[40 + j])
    command[3, 0], command[3, 1], command[3, 2], command[3, 3] = 0.0, 0.0, 0.0, 1.0
    command[0, 3], command[1, 3], command[2, 3] = x, y, z
    clamped = insertion_clamp(m, command)
    return 1 if clamped else 0, jaw_opening(m, device_grip_angle)


@njit(cache=True)
def insertion_clamp(m: np.ndarray, command: np.ndarray) -> bool:
    """Move the position of T_world_tcp command (4, 4) along the trocar axis into the depth range, in
    place (m as in teleop_command); whether it was moved."""
    x, y, z = command[0, 3], command[1, 3], command[2, 3]
    ax, ay, az, min_depth, max_depth = m[15], m[16], m[17], m[19], m[20]
    depth = x * ax + y * ay + z * az - m[18]
    if min_depth <= depth <= max_depth:
        return False
    shift = (min_depth if depth < min_depth else max_depth) - depth
    command[0, 3], command[1, 3], command[2, 3] = x + shift * ax, y + shift * ay, z + shift * az
    return True


@njit(cache=True)
def jaw_opening(m: np.ndarray, device_grip_angle: float) -> float:
    """Instrument jaw opening [rad] for a device grip angle [rad]: linear, clamped (m as in teleop_command)."""
    closed, opened = m[21], m[22]
    angle = closed + m[23] * (device_grip_angle - m[24])
    angle = angle if angle > closed else closed
    return angle if angle < opened else opened


@njit(cache=True)
def hand_wrench(
    T_device_handle: np.ndarray,
    v_device_handle: np.ndarray,
    w_device_handle: np.ndarray,
    R_intent: np.ndarray,
    p0: float,
    p1: float,
    p2: float,
    v0: float,
    v1: float,
    v2: float,
    stiffness: float,
    damping: float,
    rotational_stiffness: float,
    rotational_damping: float,
    wrench: np.ndarray,
) -> None:
    """The hand's wrench [f; m] on the handle into wrench (6,) [N, N m], device frame.

    f = K (p_intent - p_handle) + D (v_intent - v_handle), m = K_r log(R_intent R_handle^T) - D_r w_handle,
    with p_intent = (p0, p1, p2) [m] and v_intent = (v0, v1, v2) [m/s].
    """
    T, R = T_device_handle, R_intent
    wrench[0] = stiffness * (p0 - T[0, 3]) + damping * (v0 - v_device_handle[0])
    wrench[1] = stiffness * (p1 - T[1, 3]) + damping * (v1 - v_device_handle[1])
    wrench[2] = stiffness * (p2 - T[2, 3]) + damping * (v2 - v_device_handle[2])
    m = log3(  # of R_intent R_handle^T
        _dot3(R[0, 0], R[0, 1], R[0, 2], T[0, 0], T[0, 1], T[0, 2]),
        _dot3(R[0, 0], R[0, 1], R[0, 2], T[1, 0], T[1, 1], T[1, 2]),
        _dot3(R[0, 0], R[0, 1], R[0, 2], T[2, 0], T[2, 1], T[2, 2]),
        _dot3(R[1, 0], R[1, 1], R[1, 2], T[0, 0], T[0, 1], T[0, 2]),
        _dot3(R[1, 0], R[1, 1], R[1, 2], T[1, 0], T[1, 1], T[1, 2]),
        _dot3(R[1, 0], R[1, 1], R[1, 2], T[2, 0], T[2, 1], T[2, 2]),
        _dot3(R[2, 0], R[2, 1], R[2, 2], T[0, 0], T[0, 1], T[0, 2]),
        _dot3(R[2, 0], R[2, 1], R[2, 2], T[1, 0], T[1, 1], T[1, 2]),
        _dot3(R[2, 0], R[2, 1], R[2, 2], T[2, 0], T[2, 1], T[2, 2]),
    )
    wrench[3] = rotational_stiffness * m[0] - rotational_damping * w_device_handle[0]
    wrench[4] = rotational_stiffness * m[1] - rotational_damping * w_device_handle[1]
    wrench[5] = rotational_stiffness * m[2] - rotational_damping * w_device_handle[2]
