"""The arithmetic of the RDT's tick, compiled (numba): augmented Jacobian, its factor, one IK step.

Each function works on small arrays in place of a dozen NumPy and LAPACK calls, each of which costs
more in call overhead than in arithmetic at these sizes (8 x 9). The maths is that of
:mod:`twinscope.twin.rdt`, which calls these; see its docstring for J_a and the task.

Legend: J_a (8 x n) rows [v_tcp; w_tcp; v_trocar (shaft x, y)], world axes; L the lower Cholesky
factor of J_a J_a^T; e the task error [p_des - p; log(R_des R^T); trocar lateral offset] [m, rad].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def log3(R: np.ndarray, out: np.ndarray) -> None:
    """Rotation vector [rad] of a rotation matrix, into out (3,); exact near 0 and near pi."""
    vx, vy, vz = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]  # 2 sin(angle) axis
    cos_angle = min(1.0, max(-1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))
    angle = math.atan2(0.5 * math.sqrt(vx * vx + vy * vy + vz * vz), cos_angle)
    if angle < 1e-4:  # sin(angle) / angle = 1 - angle^2 / 6
        scale = 0.5 * (1.0 + angle * angle / 6.0)
        out[0], out[1], out[2] = scale * vx, scale * vy, scale * vz
    elif angle < math.pi - 1e-3:
        scale = 0.5 * angle / math.sin(angle)
        out[0], out[1], out[2] = scale * vx, scale * vy, scale * vz
    else:  # near a half turn: the axis from the symmetric part, (R + R^T) / 2 - cos I = (1 - cos) a a^T
        k = 0
        if R[1, 1] > R[k, k]:
            k = 1
        if R[2, 2] > R[k, k]:
            k = 2
        bx = 0.5 * (R[0, k] + R[k, 0]) - (cos_angle if k == 0 else 0.0)
        by = 0.5 * (R[1, k] + R[k, 1]) - (cos_angle if k == 1 else 0.0)
        bz = 0.5 * (R[2, k] + R[k, 2]) - (cos_angle if k == 2 else 0.0)
        norm = math.sqrt(bx * bx + by * by + bz * bz)
        if bx * vx + by * vy + bz * vz < 0.0:  # the skew part is 2 sin(angle) a, sin(angle) >= 0
            norm = -norm
        out[0], out[1], out[2] = angle * bx / norm, angle * by / norm, angle * bz / norm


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
def fill_and_factor(
    J_tcp: np.ndarray, J_shaft: np.ndarray, columns: np.ndarray, trocar: np.ndarray, J_a: np.ndarray, L: np.ndarray
) -> float:
    """J_a from the TCP's (world axes) and the shaft's (shaft axes) 6 x nv Jacobians, their motion
    joints' columns; L its factor. Returns sqrt(det(J_a J_a^T)), 0 where it is singular.

    The trocar rows are the velocity of the shaft point at the trocar, v = v_s + w x r (shaft axes,
    r the trocar in shaft coordinates), keeping its x and y components.
    """
    n = J_a.shape[1]
    rx, ry, rz = trocar[0], trocar[1], trocar[2]
    for c in range(n):
        j = columns[c]
        for r in range(6):
            J_a[r, c] = J_tcp[r, j]
        J_a[6, c] = J_shaft[0, j] + rz * J_shaft[4, j] - ry * J_shaft[5, j]
        J_a[7, c] = J_shaft[1, j] - rz * J_shaft[3, j] + rx * J_shaft[5, j]
    M = _gram(J_a)
    if not _cholesky(M, L):
        return 0.0
    product = 1.0
    for i in range(L.shape[0]):
        product *= L[i, i]
    return product


@njit(cache=True)
def task_error(T_des: np.ndarray, T: np.ndarray, trocar: np.ndarray, e: np.ndarray) -> None:
    """e = [p_des - p; log(R_des R^T); trocar x, y] (8,), from the desired and the reached TCP pose (4 x 4)."""
    for i in range(3):
        e[i] = T_des[i, 3] - T[i, 3]
    R_err = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            R_err[i, j] = T_des[i, 0] * T[j, 0] + T_des[i, 1] * T[j, 1] + T_des[i, 2] * T[j, 2]
    log3(R_err, e[3:6])
    e[6], e[7] = trocar[0], trocar[1]


@njit(cache=True)
def ik_step(
    J_a: np.ndarray,
    L: np.ndarray,
    factor_ok: bool,
    damping: float,
    e: np.ndarray,
    q: np.ndarray,
    columns: np.ndarray,
    q_rest: np.ndarray,
    pull: np.ndarray,
    max_tcp_step_sq: float,
    max_rotation_step_sq: float,
    dq: np.ndarray,
) -> bool:
    """One damped-least-squares step, dq = J_a^T (J_a J_a^T + damping^2 I)^-1 (e - J_a z) + z, into dq;
    z = pull (q - q_rest) is the null-space pull of the motion joints (their columns of q).

    The TCP rows of e are first capped (in place) to the largest step. L, the factor of J_a J_a^T,
    is used when damping is 0; returns False if the system cannot be solved (no valid factor).
    """
    p2 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
    if p2 > max_tcp_step_sq:
        scale = math.sqrt(max_tcp_step_sq / p2)
        for i in range(3):
            e[i] *= scale
    w2 = e[3] * e[3] + e[4] * e[4] + e[5] * e[5]
    if w2 > max_rotation_step_sq:
        scale = math.sqrt(max_rotation_step_sq / w2)
        for i in range(3, 6):
            e[i] *= scale
    rows, n = J_a.shape
    z = np.empty(n)
    for c in range(n):
        z[c] = pull[c] * (q[columns[c]] - q_rest[c])
    rhs = np.empty(rows)
    for r in range(rows):
        s = e[r]
        for c in range(n):
            s -= J_a[r, c] * z[c]
        rhs[r] = s
    y = np.empty(rows)
    if damping > 0.0:
        M = _gram(J_a)
        for i in range(M.shape[0]):
            M[i, i] += damping * damping
        factor = np.empty_like(M)
        if not _cholesky(M, factor):
            return False
        cholesky_solve(factor, rhs, y)
    elif factor_ok:
        cholesky_solve(L, rhs, y)
    else:
        return False
    for c in range(n):
        s = z[c]
        for r in range(rows):
            s += J_a[r, c] * y[r]
        dq[c] = s
    return True


@njit(cache=True)
def limit_step(
    q: np.ndarray, columns: np.ndarray, dq: np.ndarray, inv_step_limit: np.ndarray, lower: np.ndarray, upper: np.ndarray, out: np.ndarray
) -> tuple[bool, bool]:
    """The motion joints' next positions q + dq into out, dq scaled down to the velocity limits and
    the result clipped to the position limits; returns (velocity limited, position limited)."""
    n = dq.shape[0]
    ratio = 0.0
    for i in range(n):
        ratio = max(ratio, abs(dq[i]) * inv_step_limit[i])
    velocity_limited = ratio > 1.0
    if velocity_limited:
        for i in range(n):
            dq[i] /= ratio
    position_limited = False
    for i in range(n):
        value = q[columns[i]] + dq[i]
        clipped = min(max(value, lower[i]), upper[i])
        position_limited = position_limited or clipped != value
        out[i] = clipped
    return velocity_limited, position_limited


@njit(cache=True)
def tick(
    T_des: np.ndarray,
    T: np.ndarray,
    trocar: np.ndarray,
    J_a: np.ndarray,
    L: np.ndarray,
    factor_ok: bool,
    damping: float,
    q: np.ndarray,
    columns: np.ndarray,
    q_rest: np.ndarray,
    pull: np.ndarray,
    max_tcp_step_sq: float,
    max_rotation_step_sq: float,
    inv_step_limit: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    e: np.ndarray,
    dq: np.ndarray,
    out: np.ndarray,
) -> int:
    """One tick's IK: task_error, ik_step and limit_step in one call (the arguments are theirs).

    Returns -1 if the step could not be solved, else velocity limited + 2 x position limited.
    """
    task_error(T_des, T, trocar, e)
    if not ik_step(J_a, L, factor_ok, damping, e, q, columns, q_rest, pull, max_tcp_step_sq, max_rotation_step_sq, dq):
        return -1
    velocity_limited, position_limited = limit_step(q, columns, dq, inv_step_limit, lower, upper, out)
    return int(velocity_limited) + 2 * int(position_limited)
