"""The teleoperation mapping's tick, compiled (numba): device handle and grip -> TCP command and jaw opening.

:data:`MAPPING` is the record the kernel reads: the station's constants and the anchors of the
current engagement. :class:`~twinscope.app.operator.teleop.Teleoperation` holds one as an array of
shape (1,), sets the anchors on every engagement and calls :func:`teleop_command` once a tick; the
mapping is described in :mod:`twinscope.app.operator.teleop`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from twinscope.twin.errors import InvalidCommandError
from twinscope.twin.spatial import mul3

_F8 = np.float64

MAPPING = np.dtype(
    [
        ("motion_scaling", _F8),  # TCP displacement per handle displacement [-]
        ("R_world_device", _F8, (3, 3)),  # the hand-eye rotation
        ("p_anchor_handle", _F8, (3,)),  # handle position at the anchor, device [m]
        ("p_anchor_tcp", _F8, (3,)),  # TCP command at the anchor, world [m]
        ("R_handle_tcp", _F8, (3, 3)),  # R_anchor_handle^T R_world_device^T R_anchor_tcp, fixed between anchors
        ("R_world_handle", _F8, (3, 3)),  # R_world_device R_device_handle of the last command
        ("trocar_axis", _F8, (3,)),  # into the patient, world, unit
        ("trocar_depth", _F8),  # trocar position along its axis [m]: a TCP's depth is p . axis minus this
        ("min_depth", _F8),  # shallowest TCP command along the axis [m]
        ("max_depth", _F8),  # deepest TCP command along the axis [m]
        ("device_grip_closed", _F8),  # device grip angle mapped to gripper_angle_closed [rad]
        ("gripper_angle_closed", _F8),  # [rad]
        ("grip_gain", _F8),  # jaw opening per device grip angle [-]
    ],
    align=True,
)


@njit(cache=True)
def teleop_command(mapping: np.ndarray, T_device_handle: np.ndarray, device_grip_angle: float, command: np.ndarray) -> tuple[bool, float]:
    """The TCP command T_world_tcp into command (4, 4), and the instrument's jaw opening [rad].

    mapping: a :data:`MAPPING` array of shape (1,). Returns (the position was moved along the trocar
    axis into the depth range, the jaw opening). Raises InvalidCommandError for a non-finite handle
    position or grip angle.
    """
    m = mapping[0]
    T, R, s = T_device_handle, m.R_world_device, m.motion_scaling
    d0, d1, d2 = T[0, 3] - m.p_anchor_handle[0], T[1, 3] - m.p_anchor_handle[1], T[2, 3] - m.p_anchor_handle[2]
    x = m.p_anchor_tcp[0] + s * (R[0, 0] * d0 + R[0, 1] * d1 + R[0, 2] * d2)
    y = m.p_anchor_tcp[1] + s * (R[1, 0] * d0 + R[1, 1] * d1 + R[1, 2] * d2)
    z = m.p_anchor_tcp[2] + s * (R[2, 0] * d0 + R[2, 1] * d1 + R[2, 2] * d2)
    if not math.isfinite(x + y + z + device_grip_angle):
        raise InvalidCommandError("the device handle position or grip angle is NaN or inf")
    mul3(R, T, m.R_world_handle)
    mul3(m.R_world_handle, m.R_handle_tcp, command)
    command[0, 3], command[1, 3], command[2, 3] = x, y, z
    command[3, 0], command[3, 1], command[3, 2], command[3, 3] = 0.0, 0.0, 0.0, 1.0
    return insertion_clamp(mapping, command), jaw_opening(mapping, device_grip_angle)


@njit(cache=True)
def insertion_clamp(mapping: np.ndarray, command: np.ndarray) -> bool:
    """Move the position of the TCP command (4, 4) along the trocar axis into the depth range, in place; whether it moved."""
    m = mapping[0]
    axis = m.trocar_axis
    x, y, z = command[0, 3], command[1, 3], command[2, 3]
    depth = x * axis[0] + y * axis[1] + z * axis[2] - m.trocar_depth
    if m.min_depth <= depth <= m.max_depth:
        return False
    shift = (m.min_depth if depth < m.min_depth else m.max_depth) - depth
    command[0, 3], command[1, 3], command[2, 3] = x + shift * axis[0], y + shift * axis[1], z + shift * axis[2]
    return True


@njit(cache=True)
def jaw_opening(mapping: np.ndarray, device_grip_angle: float) -> float:
    """The jaw opening [rad] commanded by a device grip angle [rad]: the station's linear map (the robot twin clamps it)."""
    m = mapping[0]
    return m.gripper_angle_closed + m.grip_gain * (device_grip_angle - m.device_grip_closed)


__all__ = ["MAPPING", "insertion_clamp", "jaw_opening", "teleop_command"]
