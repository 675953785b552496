"""Teleoperation mapping: the haptic device's handle and grip -> the TCP command and gripper angle.

Relative (clutched) position-position mapping, as in paper 003 eq. (2) with a hand-eye rotation:

    p_world_tcp   = p_anchor_tcp + s R_world_device (p_device_handle - p_anchor_handle)
    R_world_tcp   = R_world_device (R_device_handle R_anchor_handle^T) R_world_device^T R_anchor_tcp
    gripper angle = linear map of the device grip angle (the robot twin clamps it to the jaws' range)

with s the motion scaling and R_world_device the hand-eye rotation (the device frame as the operator
sees it in the endoscope image, expressed in world). Orientation is not scaled. The anchors are the
handle pose and the TCP command when the mapping was last engaged.

Clutch (paper 003): while the clutch is pressed the TCP command and the gripper hold and the handle
can be re-centred freely; on release the mapping re-anchors at the current handle pose and the held
command. Every press is counted.

Safety: the commanded TCP position is kept inside the patient, between ``insertion_margin`` deeper
than the trocar's minimum depth and ``max_insertion_depth`` along the trocar axis, by moving it along
the axis; so no handle motion can command a target behind the trocar.

Station presets (scaling, hand-eye rotation, grip ranges, insertion range) are TOML files, a shipped
one by name (``assets/teleop/dlr.toml`` is ``dlr``) or any path (:func:`load_teleop`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from twinscope.app.operator.teleop_kernel import MAPPING, insertion_clamp, jaw_opening, teleop_command
from twinscope.twin.assets import names
from twinscope.twin.config import check_ranges, parameter, read_asset
from twinscope.twin.errors import InvalidCommandError, ParameterError
from twinscope.twin.scene import Trocar, rpy_to_matrix


@dataclass(frozen=True, kw_only=True)
class TeleopParameters:
    """Mapping parameters of the operator station."""

    motion_scaling: float = parameter("-", 0.0, 10.0, low_open=True)  # TCP displacement per handle displacement
    hand_eye_rpy: tuple[float, float, float] = parameter("rad", -2.0 * math.pi, 2.0 * math.pi)  # R_world_device, fixed-axis rpy
    device_grip_closed: float = parameter("rad", 0.0)  # device grip angle at and below which the jaws are closed
    device_grip_open: float = parameter("rad", 0.0, low_open=True)  # device grip angle at and above which they are open
    gripper_angle_closed: float = parameter("rad", 0.0)  # instrument jaw opening when closed
    gripper_angle_open: float = parameter("rad", 0.0, low_open=True)  # instrument jaw opening when open
    insertion_margin: float = parameter("m", 0.0)  # kept beyond the trocar's minimum TCP depth
    max_insertion_depth: float = parameter("m", 0.0, low_open=True)  # deepest TCP command along the trocar axis

    def __post_init__(self) -> None:
        if len(self.hand_eye_rpy) != 3:
            raise ParameterError(f"must have 3 entries [rad], got {self.hand_eye_rpy!r}", owner="TeleopParameters", field="hand_eye_rpy")
        check_ranges(self)
        for closed, opened in (("device_grip_closed", "device_grip_open"), ("gripper_angle_closed", "gripper_angle_open")):
            if not getattr(self, closed) < getattr(self, opened):
                raise ParameterError(
                    f"{getattr(self, closed)!r} must be below {opened} {getattr(self, opened)!r} [rad]",
                    owner="TeleopParameters",
                    field=closed,
                )

    @property
    def R_world_device(self) -> np.ndarray:
        """The hand-eye rotation: device axes expressed in world."""
        return rpy_to_matrix(self.hand_eye_rpy)


def teleop_names() -> list[str]:
    """Names of the shipped teleoperation presets (assets/teleop)."""
    return names("teleop")


def load_teleop(name_or_path: str | Path = "dlr") -> TeleopParameters:
    """A shipped teleoperation preset by name (``dlr``) or a preset file by path; checked whole."""
    return read_asset(TeleopParameters, "teleop", name_or_path)


class TeleopCommand(NamedTuple):
    """What the mapping commands this tick."""

    T_world_tcp: np.ndarray  # 4x4 TCP command
    gripper_angle: float  # commanded jaw opening [rad] (the robot twin clamps it to the jaws' range)
    clutched: bool  # the clutch is pressed (the command is held)
    insertion_clamped: bool  # the position was moved along the trocar axis to stay in the safe range


class Teleoperation:
    """The device -> TCP mapping with clutch and insertion clamp; :meth:`reset` before the first step."""

    def __init__(self, params: TeleopParameters, trocar: Trocar) -> None:
        self.params = params
        min_depth = trocar.min_tcp_depth + params.insertion_margin
        if not min_depth < params.max_insertion_depth:
            raise ParameterError(
                f"TeleopParameters.max_insertion_depth {params.max_insertion_depth!r} m must exceed the trocar's minimum depth "
                f"plus insertion_margin ({min_depth!r} m)"
            )
        self._mapping = np.zeros(1, MAPPING)  # the anchors are set by _anchor
        m = self._mapping[0]
        m["motion_scaling"] = params.motion_scaling
        self._R_world_device = params.R_world_device
        m["R_world_device"] = self._R_world_device
        m["trocar_axis"] = trocar.axis
        m["trocar_depth"] = float(np.dot(trocar.position, trocar.axis))
        m["min_depth"], m["max_depth"] = min_depth, params.max_insertion_depth
        m["device_grip_closed"], m["gripper_angle_closed"] = params.device_grip_closed, params.gripper_angle_closed
        m["grip_gain"] = (params.gripper_angle_open - params.gripper_angle_closed) / (params.device_grip_open - params.device_grip_closed)
        self._clutch_count = 0
        self._clutched = False
        self._reset_done = False

    @property
    def clutch_count(self) -> int:
        """Clutch presses since the last reset."""
        return self._clutch_count

    @property
    def clutched(self) -> bool:
        return self._clutched

    def gripper_angle(self, device_grip_angle: float) -> float:
        """Instrument jaw opening [rad] for a device grip angle [rad] (linear; the robot twin clamps it to the jaws' range)."""
        return jaw_opening(self._mapping, device_grip_angle)

    def reset(self, T_device_handle: np.ndarray, T_world_tcp: np.ndarray, device_grip_angle: float) -> TeleopCommand:
        """Anchor the mapping: the handle pose now corresponds to the TCP pose T_world_tcp."""
        T_handle = self._checked(T_device_handle, "T_device_handle")
        T_tcp = self._checked(T_world_tcp, "T_world_tcp")
        self._clutch_count = 0
        self._clutched = False
        self._reset_done = True
        command = T_tcp.copy()
        clamped = insertion_clamp(self._mapping, command)
        self._anchor(T_handle, command)
        self._held = TeleopCommand(command, self.gripper_angle(device_grip_angle), False, clamped)
        return self._held

    def step(self, T_device_handle: np.ndarray, device_grip_angle: float, clutch_pressed: bool) -> TeleopCommand:
        """The TCP command for the current handle pose, grip angle and clutch button."""
        if not self._reset_done:
            raise InvalidCommandError("Teleoperation.step before reset: anchor the mapping first")
        if T_device_handle.shape != (4, 4):
            raise InvalidCommandError(f"the device handle pose must be a 4x4 transform, got shape {T_device_handle.shape}")
        if clutch_pressed:
            if not self._clutched:
                self._clutched = True
                self._clutch_count += 1
                self._held = self._held._replace(clutched=True)
            return self._held
        if self._clutched:
            self._clutched = False
            self._anchor(T_device_handle, self._held.T_world_tcp)
        command = np.empty((4, 4))
        clamped, gripper_angle = teleop_command(self._mapping, T_device_handle, device_grip_angle, command)
        self._held = TeleopCommand(command, gripper_angle, False, clamped)
        return self._held

    def _anchor(self, T_device_handle: np.ndarray, T_world_tcp: np.ndarray) -> None:
        """Engage the mapping at this handle pose and TCP pose.

        R_world_tcp = R_world_device R_device_handle R_handle_tcp, with
        R_handle_tcp = R_anchor_handle^T R_world_device^T R_anchor_tcp constant until the next anchor.
        """
        m = self._mapping[0]
        m["p_anchor_handle"] = T_device_handle[:3, 3]
        m["p_anchor_tcp"] = T_world_tcp[:3, 3]
        m["R_handle_tcp"] = T_device_handle[:3, :3].T @ self._R_world_device.T @ T_world_tcp[:3, :3]

    @staticmethod
    def _checked(T: np.ndarray, name: str) -> np.ndarray:
        T = np.asarray(T, dtype=float)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise InvalidCommandError(f"{name} must be a finite 4x4 homogeneous transform")
        return T


__all__ = ["TeleopCommand", "TeleopParameters", "Teleoperation", "load_teleop", "teleop_names"]
