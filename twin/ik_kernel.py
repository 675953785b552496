"""The arithmetic of the RDT, compiled (numba): augmented Jacobian, its factor, one IK step, eq. (1).

The IK's settings, its per-posture quantities and its per-tick results are one record of the
structured dtype :data:`IK`, read and written by field name; :class:`~twinscope.twin.rdt.RobotTwin`
keeps one (an array of one record, ``ik``) and every function here takes it. The maths is that of
:mod:`twinscope.twin.rdt`; see its docstring for J_a and the task.

Legend: J_world is Pinocchio's ``data.J`` after ``computeJointJacobians``: 6 x nv, world axes, each
column the twist [v; w] of the joint's body at the world origin (the velocity of a body point p is
v + w x p). J_a (8 x 9) rows [v_tcp; w_tcp; v_trocar (shaft x, y)], world axes; L the lower
Cholesky factor of J_a J_a^T; e the task error [p_des - p; log(R_des R^T); trocar lateral offset]
[m, rad]. Columns c = 0..8 are the motion joints (7 arm, 2 wrist), ``columns[c]`` their index in q
and in J_world.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from twinscope.twin.spatial import cross, log3

MOTION_JOINTS = 9  # 7 arm joints and the 2 wrist joints; the jaws are not part of the task
TASK_ROWS = 8  # [v_tcp (3); w_tcp (3); v_trocar (shaft x, y)]

IK = np.dtype(
    [
        # set up once
        ("columns", np.int64, MOTION_JOINTS),  # the motion joints' index in q and in J_world
        ("tcp_support", np.uint8, MOTION_JOINTS),  # 1 for the motion joints that move the TCP (numba has no bool sub-arrays)
        ("shaft_support", np.uint8, MOTION_JOINTS),  # ... and the shaft
        ("r_trocar", np.float64, 3),  # trocar point [m], world
        ("q_lower", np.float64, MOTION_JOINTS),  # position limits [rad]
        ("q_upper", np.float64, MOTION_JOINTS),
        ("inv_step_limit", np.float64, MOTION_JOINTS),  # 1 / (velocity limit x dt) [1/rad]
        ("pull", np.float64, MOTION_JOINTS),  # null-space pull toward q_rest per tick (negative, per joint) [1]
        ("q_rest", np.float64, MOTION_JOINTS),  # the rest posture the pull goes to [rad]
        ("max_tcp_step_sq", np.float64),  # largest TCP step per tick, squared [m^2]
        ("max_rotation_step_sq", np.float64),  # largest TCP rotation per tick, squared [rad^2]
        ("damping_max", np.float64),  # largest damping lambda of the damped least squares
        ("manipulability_threshold", np.float64),  # sqrt(det(J_a J_a^T)) below which damping starts
        # per posture (update_posture)
        ("trocar_in_shaft", np.float64, 3),  # the trocar point in shaft coordinates [m]; (x, y) its lateral offset
        ("J_a", np.float64, (TASK_ROWS, MOTION_JOINTS)),
        ("L", np.float64, (TASK_ROWS, TASK_ROWS)),  # lower Cholesky factor of J_a J_a^T
        ("manipulability", np.float64),  # sqrt(det(J_a J_a^T)); 0 where J_a is singular
        ("damping", np.float64),  # the damping lambda at this posture (0 above the threshold)
        # per tick
        ("task_error", np.float64, TASK_ROWS),  # e, its TCP rows capped to the largest step by ik_step
        ("dq", np.float64, MOTION_JOINTS),  # the joint step [rad]
        ("q_next", np.float64, MOTION_JOINTS),  # the motion joints' next positions, within the limits [rad]
    ],
    align=True,
)

# tick's result bits
VELOCITY_LIMITED, POSITION_LIMITED = 1, 2
UNSOLVED = -1  # the step could not be solved (no factor: damping_max = 0 at an exact singularity)


@njit(cache=True)
def _cholesky(M: np.ndarray, L: np.ndarray) -> bool:
    """Lower factor L of a symmetric M (L L^T = M); False if M is not positive definite."""
    n = M.shape[0]
    for j in range(n):
        s = M[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            t = M[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
        for i in range(j):
            L[i, j] = 0.0
    return True


@njit(cache=True)
def cholesky_solve(L: np.ndarray, b: np.ndarray, x: np.ndarray) -> None:
    """x = (L L^T)^-1 b, b and x (n,)."""
    n = L.shape[0]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]


@njit(cache=True)
def _gram(J: np.ndarray) -> np.ndarray:
    """J J^T."""
    rows, n = J.shape
    M = np.empty((rows, rows))
    for i in range(rows):
        for j in range(i + 1):
            s = 0.0
            for c in range(n):
                s += J[i, c] * J[j, c]
            M[i, j] = M[j, i] = s
    return M


@njit(cache=True)
def factor(J: np.ndarray, L: np.ndarray) -> float:
    """L, the lower Cholesky factor of J J^T; returns sqrt(det(J J^T)), 0 (L invalid) where J J^T is singular."""
    if not _cholesky(_gram(J), L):
        return 0.0
    product = 1.0
    for i in range(L.shape[0]):
        product *= L[i, i]
    return product


@njit(cache=True)
def update_posture(ik: np.ndarray, J_world: np.ndarray, T_world_tcp: np.ndarray, T_world_shaft: np.ndarray) -> float:
    """J_a, its factor, the manipulability and the damping of the posture whose J_world and poses are given.

    The TCP rows are the TCP's twist, v + w x p_tcp; the trocar rows the velocity of the shaft point
    at the trocar, v + w x r_trocar, along the shaft's x and y axes. Returns the manipulability.
    """
    k = ik[0]
    px, py, pz = T_world_tcp[0, 3], T_world_tcp[1, 3], T_world_tcp[2, 3]
    rx, ry, rz = k.r_trocar[0], k.r_trocar[1], k.r_trocar[2]
    for i in range(3):  # R_shaft^T (r_trocar - p_shaft)
        k.trocar_in_shaft[i] = (
            T_world_shaft[0, i] * (rx - T_world_shaft[0, 3])
            + T_world_shaft[1, i] * (ry - T_world_shaft[1, 3])
            + T_world_shaft[2, i] * (rz - T_world_shaft[2, 3])
        )
    J_a = k.J_a
    for c in range(MOTION_JOINTS):
        j = k.columns[c]
        vx, vy, vz, wx, wy, wz = J_world[0, j], J_world[1, j], J_world[2, j], J_world[3, j], J_world[4, j], J_world[5, j]
        if k.tcp_support[c]:
            ax, ay, az = cross(wx, wy, wz, px, py, pz)
            J_a[0, c], J_a[1, c], J_a[2, c] = vx + ax, vy + ay, vz + az
            J_a[3, c], J_a[4, c], J_a[5, c] = wx, wy, wz
        else:
            J_a[0:6, c] = 0.0
        if k.shaft_support[c]:
            ax, ay, az = cross(wx, wy, wz, rx, ry, rz)
            ux, uy, uz = vx + ax, vy + ay, vz + az
            J_a[6, c] = T_world_shaft[0, 0] * ux + T_world_shaft[1, 0] * uy + T_world_shaft[2, 0] * uz
            J_a[7, c] = T_world_shaft[0, 1] * ux + T_world_shaft[1, 1] * uy + T_world_shaft[2, 1] * uz
        else:
            J_a[6, c] = J_a[7, c] = 0.0
    m = factor(J_a, k.L)
    k.manipulability = m
    threshold = k.manipulability_threshold
    k.damping = k.damping_max * (1.0 - m / threshold) if m < threshold else 0.0
    return m


@njit(cache=True)
def task_error(ik: np.ndarray, T_des: np.ndarray, T: np.ndarray, e: np.ndarray) -> None:
    """e = [p_des - p; log(R_des R^T); trocar x, y] (8,), from the desired and the reached TCP pose (4 x 4)."""
    k = ik[0]
    for i in range(3):
        e[i] = T_des[i, 3] - T[i, 3]
    R_err = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            R_err[i, j] = T_des[i, 0] * T[j, 0] + T_des[i, 1] * T[j, 1] + T_des[i, 2] * T[j, 2]
    e[3], e[4], e[5] = log3(R_err)
    e[6], e[7] = k.trocar_in_shaft[0], k.trocar_in_shaft[1]


@njit(cache=True)
def ik_step(ik: np.ndarray, q: np.ndarray, nullspace: bool) -> bool:
    """One damped-least-squares step from the task error in the record, into its dq.

    dq = J_a^T (J_a J_a^T + damping^2 I)^-1 (e - J_a z) + z, with z = pull (q - q_rest) the null-space
    pull of the motion joints (their columns of q). With `nullspace` the pull acts and the TCP rows
    of e are first capped (in place) to the largest step; without, z = 0 and e is taken whole. The
    posture's factor of J_a J_a^T is used when the damping is 0; returns False if the system cannot
    be solved (no valid factor).
    """
    k = ik[0]
    e, J_a, dq = k.task_error, k.J_a, k.dq
    z = np.zeros(MOTION_JOINTS)
    if nullspace:
        p2 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
        if p2 > k.max_tcp_step_sq:
            scale = math.sqrt(k.max_tcp_step_sq / p2)
            for i in range(3):
                e[i] *= scale
        w2 = e[3] * e[3] + e[4] * e[4] + e[5] * e[5]
        if w2 > k.max_rotation_step_sq:
            scale = math.sqrt(k.max_rotation_step_sq / w2)
            for i in range(3, 6):
                e[i] *= scale
        for c in range(MOTION_JOINTS):
            z[c] = k.pull[c] * (q[k.columns[c]] - k.q_rest[c])
    rhs = np.empty(TASK_ROWS)
    for r in range(TASK_ROWS):
        s = e[r]
        for c in range(MOTION_JOINTS):
            s -= J_a[r, c] * z[c]
        rhs[r] = s
    y = np.empty(TASK_ROWS)
    damping = k.damping
    if damping > 0.0:
        M = _gram(J_a)
        for i in range(TASK_ROWS):
            M[i, i] += damping * damping
        L = np.empty_like(M)
        if not _cholesky(M, L):
            return False
        cholesky_solve(L, rhs, y)
    elif k.manipulability > 0.0:
        cholesky_solve(k.L, rhs, y)
    else:
        return False
    for c in range(MOTION_JOINTS):
        s = z[c]
        for r in range(TASK_ROWS):
            s += J_a[r, c] * y[r]
        dq[c] = s
    return True


@njit(cache=True)
def limit_step(ik: np.ndarray, q: np.ndarray) -> int:
    """The motion joints' next positions q + dq into q_next, dq scaled down (in place) to the velocity
    limits and the result clipped to the position limits; returns VELOCITY_LIMITED | POSITION_LIMITED bits."""
    k = ik[0]
    dq = k.dq
    ratio = 0.0
    for c in range(MOTION_JOINTS):
        ratio = max(ratio, abs(dq[c]) * k.inv_step_limit[c])
    limited = 0
    if ratio > 1.0:
        limited |= VELOCITY_LIMITED
        for c in range(MOTION_JOINTS):
            dq[c] /= ratio
    for c in range(MOTION_JOINTS):
        value = q[k.columns[c]] + dq[c]
        clipped = min(max(value, k.q_lower[c]), k.q_upper[c])
        if clipped != value:
            limited |= POSITION_LIMITED
        k.q_next[c] = clipped
    return limited


@njit(cache=True)
def tick(ik: np.ndarray, T_des: np.ndarray, T_world_tcp: np.ndarray, q: np.ndarray) -> int:
    """One tick's IK toward T_des from the posture (q, its reached TCP pose): task_error, ik_step with
    the null-space pull and limit_step. Returns UNSOLVED, else limit_step's bits (q_next holds the result)."""
    task_error(ik, T_des, T_world_tcp, ik[0].task_error)
    if not ik_step(ik, q, True):
        return UNSOLVED
    return limit_step(ik, q)


# ------------------------------------------------------------------------ paper 001, eq. (1)
@njit(cache=True)
def add_joint_torques(
    ik: np.ndarray, J_world: np.ndarray, support: np.ndarray, px: float, py: float, pz: float, wrench: np.ndarray, tau: np.ndarray
) -> None:
    """tau += J_poi^T [f; m] over the motion joints: a wrench [f; m] (world axes, m about the world point p [m])
    on a body that the motion joints flagged (non-zero) in `support` move. Per joint, tau_c += v . f + w . (m + p x f)."""
    k = ik[0]
    fx, fy, fz = wrench[0], wrench[1], wrench[2]
    ax, ay, az = cross(px, py, pz, fx, fy, fz)
    mx, my, mz = wrench[3] + ax, wrench[4] + ay, wrench[5] + az
    for c in range(MOTION_JOINTS):
        if support[c]:
            j = k.columns[c]
            tau[c] += (
                J_world[0, j] * fx + J_world[1, j] * fy + J_world[2, j] * fz + J_world[3, j] * mx + J_world[4, j] * my + J_world[5, j] * mz
            )


@njit(cache=True)
def task_wrench(ik: np.ndarray, tau: np.ndarray, out: np.ndarray) -> bool:
    """(w_tcp; w_trocar) = (J_a J_a^T)^-1 J_a tau into out (8,), with the posture's factor; False where J_a is singular."""
    k = ik[0]
    if k.manipulability == 0.0:
        return False
    J_a = k.J_a
    b = np.empty(TASK_ROWS)
    for r in range(TASK_ROWS):
        s = 0.0
        for c in range(MOTION_JOINTS):
            s += J_a[r, c] * tau[c]
        b[r] = s
    cholesky_solve(k.L, b, out)
    return True
