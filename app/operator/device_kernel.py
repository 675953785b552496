"""The virtual device's tick, compiled (numba): one semi-implicit Euler step with implicit, push-only walls.

:data:`DEVICE` is the record the kernel works on: the parameters, in sub-records ``translation``,
``rotation`` and ``grip`` with the field names of :mod:`twinscope.app.operator.device`'s
``*Parameters``, and the device's ``state``. :class:`~twinscope.app.operator.device.VirtualDevice`
holds one as an array of shape (1,) and calls :func:`device_step` once a tick; the model is
described in :mod:`twinscope.app.operator.device`.

Device frame throughout; wrenches are [f; m] [N, N m], the moment about the handle origin.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from twinscope.twin.errors import InvalidCommandError
from twinscope.twin.spatial import clamp, exp3, limit_norm, log3, mul3

_F8 = np.float64

TRANSLATION = np.dtype(
    [
        ("mass", _F8),  # [kg]
        ("damping", _F8),  # [N s/m]
        ("workspace_radius", _F8),  # [m]
        ("wall_stiffness", _F8),  # [N/m]
        ("wall_damping", _F8),  # [N s/m]
        ("force_limit", _F8),  # largest rendered force [N]
    ],
    align=True,
)
ROTATION = np.dtype(
    [
        ("inertia", _F8),  # [kg m^2]
        ("damping", _F8),  # [N m s/rad]
        ("limits", _F8, (3,)),  # |rotation vector| per device axis [rad]
        ("wall_stiffness", _F8),  # [N m/rad]
        ("wall_damping", _F8),  # [N m s/rad]
        ("torque_limit", _F8),  # largest rendered torque [N m]
        ("free_trace", _F8),  # trace of R_device_handle above which no rotation wall can be reached within a tick
    ],
    align=True,
)
GRIP = np.dtype(
    [
        ("inertia", _F8),  # [kg m^2]
        ("damping", _F8),  # [N m s/rad]
        ("lever_arm", _F8),  # pivot to finger pad [m]
        ("angle_min", _F8),  # closed end stop [rad]
        ("angle_max", _F8),  # open end stop [rad]
        ("wall_stiffness", _F8),  # of the end stops [N m/rad]
        ("wall_damping", _F8),  # [N m s/rad]
        ("force_limit", _F8),  # largest rendered grip force [N]
    ],
    align=True,
)
STATE = np.dtype(
    [
        ("T_device_handle", _F8, (4, 4)),  # handle pose
        ("v_device_handle", _F8, (3,)),  # [m/s]
        ("w_device_handle", _F8, (3,)),  # [rad/s]
        ("grip_angle", _F8),  # [rad], 0 closed
        ("grip_velocity", _F8),  # [rad/s]
        ("rendered_wrench", _F8, (6,)),  # applied last tick, after the actuator limits [N, N m]
        ("rendered_grip_force", _F8),  # applied last tick [N], positive opening
        ("at_workspace_limit", np.bool_),  # a translation or rotation wall pushed last tick
    ],
    align=True,
)
DEVICE = np.dtype([("dt", _F8), ("translation", TRANSLATION), ("rotation", ROTATION), ("grip", GRIP), ("state", STATE)], align=True)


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
    device: np.ndarray, hand_wrench: np.ndarray, hand_grip_force: float, rendered_wrench: np.ndarray, rendered_grip_force: float
) -> tuple[bool, float, float, float]:
    """One tick of the device (a :data:`DEVICE` array of shape (1,)), in place.

    hand_wrench, rendered_wrench (6,): the hand's and the requested rendered wrench (zeros when
    assistance is off); the rendered ones are limited to the actuators' force, torque and grip-force
    limits, direction kept. Returns (a workspace wall pushed, grip angle [rad], grip velocity [rad/s],
    rendered grip force [N]). Raises InvalidCommandError for non-finite input, and then nothing changes.
    """
    d = device[0]
    dt, tr, rot, grip, s = d.dt, d.translation, d.rotation, d.grip, d.state
    T = s.T_device_handle

    fx, fy, fz, _ = limit_norm(rendered_wrench[0], rendered_wrench[1], rendered_wrench[2], tr.force_limit)
    mx, my, mz, _ = limit_norm(rendered_wrench[3], rendered_wrench[4], rendered_wrench[5], rot.torque_limit)
    h = hand_wrench
    total = h[0] + h[1] + h[2] + h[3] + h[4] + h[5] + fx + fy + fz + mx + my + mz + hand_grip_force + rendered_grip_force
    if not math.isfinite(total):
        raise InvalidCommandError("device input contains NaN or inf")
    grip_render = clamp(rendered_grip_force, -grip.force_limit, grip.force_limit)

    # Translation: free motion first, then the workspace wall along the outward normal.
    p, v = T[:3, 3], s.v_device_handle
    dt_mass = dt / tr.mass
    vx = v[0] + dt_mass * (fx + h[0] - tr.damping * v[0])
    vy = v[1] + dt_mass * (fy + h[1] - tr.damping * v[1])
    vz = v[2] + dt_mass * (fz + h[2] - tr.damping * v[2])
    at_limit = False
    qx, qy, qz = p[0] + dt * vx, p[1] + dt * vy, p[2] + dt * vz
    r = math.sqrt(qx * qx + qy * qy + qz * qz)
    if r > tr.workspace_radius:
        nx, ny, nz = qx / r, qy / r, qz / r
        speed = vx * nx + vy * ny + vz * nz
        depth = p[0] * nx + p[1] * ny + p[2] * nz - tr.workspace_radius
        change = _wall_speed(depth, speed, dt, tr.mass, tr.wall_stiffness, tr.wall_damping) - speed
        if change != 0.0:
            vx, vy, vz = vx + change * nx, vy + change * ny, vz + change * nz
            at_limit = True

    # Rotation: torques about the device axes; the walls act on the rotation vector's components.
    w = s.w_device_handle
    dt_inertia = dt / rot.inertia
    wx = w[0] + dt_inertia * (h[3] + mx - rot.damping * w[0])
    wy = w[1] + dt_inertia * (h[4] + my - rot.damping * w[1])
    wz = w[2] + dt_inertia * (h[5] + mz - rot.damping * w[2])
    if T[0, 0] + T[1, 1] + T[2, 2] < rot.free_trace:
        phi = log3(T)
        k, c, limits = rot.wall_stiffness, rot.wall_damping, rot.limits
        walled = (
            _rotation_wall(phi[0], wx, limits[0], dt, rot.inertia, k, c),
            _rotation_wall(phi[1], wy, limits[1], dt, rot.inertia, k, c),
            _rotation_wall(phi[2], wz, limits[2], dt, rot.inertia, k, c),
        )
        if walled[0] != wx or walled[1] != wy or walled[2] != wz:
            at_limit = True
        wx, wy, wz = walled
    turn = np.empty((3, 3))
    exp3(wx * dt, wy * dt, wz * dt, turn)
    R = np.empty((3, 3))
    mul3(turn, T, R)  # R_device_handle after the tick: exp(w dt) R

    # Grip: the lever, then its end stops.
    g, g_rate = s.grip_angle, s.grip_velocity
    g_rate += dt * (grip.lever_arm * (hand_grip_force + grip_render) - grip.damping * g_rate) / grip.inertia
    if g + dt * g_rate < grip.angle_min:
        g_rate = -_wall_speed(grip.angle_min - g, -g_rate, dt, grip.inertia, grip.wall_stiffness, grip.wall_damping)
    elif g + dt * g_rate > grip.angle_max:
        g_rate = _wall_speed(g - grip.angle_max, g_rate, dt, grip.inertia, grip.wall_stiffness, grip.wall_damping)
    g += dt * g_rate

    T[:3, :3] = R
    p[0], p[1], p[2] = p[0] + dt * vx, p[1] + dt * vy, p[2] + dt * vz
    v[0], v[1], v[2] = vx, vy, vz
    w[0], w[1], w[2] = wx, wy, wz
    s.grip_angle, s.grip_velocity = g, g_rate
    rendered = s.rendered_wrench
    rendered[0], rendered[1], rendered[2], rendered[3], rendered[4], rendered[5] = fx, fy, fz, mx, my, mz
    s.rendered_grip_force, s.at_workspace_limit = grip_render, at_limit
    return at_limit, g, g_rate, grip_render


__all__ = ["DEVICE", "GRIP", "ROTATION", "STATE", "TRANSLATION", "device_step"]
