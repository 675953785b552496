"""A haptic device's description file: its handle, grip, workspace and what it renders.

A device is a TOML file, a shipped one by name (``assets/devices/sigma7.toml`` is ``sigma7``) or
any path (:func:`load_device`), one table per dataclass below. The virtual device
(:mod:`twinscope.app.operator.device`) takes its dynamics from it, and the fixtures take the most
they may ask of it from it (``[rendering]`` and the force, torque and grip-force limits:
:class:`twinscope.fixtures.params.DeviceLimits`), so each number lives in this one file.

Frames: ``device`` is fixed to the device base, origin at the centre of the translational
workspace, x toward the operator, y to the operator's right, z up (Force Dimension's convention).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from twinscope.twin import assets
from twinscope.twin.config import check_ranges, parameter, read_asset
from twinscope.twin.errors import ParameterError


@dataclass(frozen=True, kw_only=True)
class DeviceInfo:
    """The ``[device]`` table: the device's name and what it is."""

    name: str
    description: str


@dataclass(frozen=True, kw_only=True)
class TranslationParameters:
    """The handle's translation: inertia, damping, the spherical workspace and the force limit."""

    mass: float = parameter("kg", 0.0, low_open=True)  # effective mass at the handle
    damping: float = parameter("N s/m", 0.0)  # viscous damping of the mechanism
    workspace_radius: float = parameter("m", 0.0, low_open=True)  # radius of the workspace sphere
    wall_stiffness: float = parameter("N/m", 0.0, low_open=True)  # of the workspace boundary
    wall_damping: float = parameter("N s/m", 0.0)  # of the workspace boundary (push-only)
    force_limit: float = parameter("N", 0.0, low_open=True)  # largest rendered force

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclass(frozen=True, kw_only=True)
class RotationParameters:
    """The handle's rotation: inertia, damping, limits of the rotation vector, torque limit."""

    inertia: float = parameter("kg m^2", 0.0, low_open=True)  # about any axis through the handle origin
    damping: float = parameter("N m s/rad", 0.0)
    limits: tuple[float, float, float] = parameter("rad", 0.0, math.pi, low_open=True)  # |rotation vector| per device axis
    wall_stiffness: float = parameter("N m/rad", 0.0, low_open=True)
    wall_damping: float = parameter("N m s/rad", 0.0)
    torque_limit: float = parameter("N m", 0.0, low_open=True)  # largest rendered torque

    def __post_init__(self) -> None:
        if len(self.limits) != 3:
            raise ParameterError(f"must have 3 entries (x, y, z), got {self.limits!r}", owner="RotationParameters", field="limits")
        check_ranges(self)


@dataclass(frozen=True, kw_only=True)
class GripParameters:
    """The grip lever: inertia about its pivot, lever arm of the finger pads, end stops, force limit."""

    inertia: float = parameter("kg m^2", 0.0, low_open=True)
    damping: float = parameter("N m s/rad", 0.0)
    lever_arm: float = parameter("m", 0.0, low_open=True)  # pivot to finger pad: torque = lever_arm * force
    angle_min: float = parameter("rad", 0.0)  # fully closed
    angle_max: float = parameter("rad", 0.0, 1.5, low_open=True)  # fully open
    rest_angle: float = parameter("rad", 0.0)  # at reset
    wall_stiffness: float = parameter("N m/rad", 0.0, low_open=True)  # of the end stops
    wall_damping: float = parameter("N m s/rad", 0.0)
    force_limit: float = parameter("N", 0.0, low_open=True)  # largest rendered grip force

    def __post_init__(self) -> None:
        check_ranges(self)
        if not self.angle_min < self.angle_max:
            raise ParameterError(
                f"must be below angle_max {self.angle_max!r} rad, got {self.angle_min!r}", owner="GripParameters", field="angle_min"
            )
        if not self.angle_min <= self.rest_angle <= self.angle_max:
            raise ParameterError(
                f"must lie in [angle_min, angle_max] = [{self.angle_min!r}, {self.angle_max!r}] rad, got {self.rest_angle!r}",
                owner="GripParameters",
                field="rest_angle",
            )


@dataclass(frozen=True, kw_only=True)
class RenderingParameters:
    """The stiffest springs and strongest dampers the device renders stably (a fixture may ask no more)."""

    max_linear_stiffness: float = parameter("N/m", 0.0, low_open=True)
    max_angular_stiffness: float = parameter("N m/rad", 0.0, low_open=True)
    max_linear_damping: float = parameter("N s/m", 0.0, low_open=True)
    max_angular_damping: float = parameter("N m s/rad", 0.0, low_open=True)
    max_gripper_damping: float = parameter("N s/rad", 0.0, low_open=True)

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclass(frozen=True, kw_only=True)
class SafetyParameters:
    """The ``[safety]`` table: the watchdog, the stall cut-out and the rate limits (:mod:`twinscope.app.devices.guard`).

    A file without the table gets these defaults: the issue-21 promises (stale after 3 ms, zero within
    10 ms, a 30 ms stall cuts out) and rate limits that let the fixtures' own fastest change through
    (docs/calibration.md#device-safety).
    """

    stale_after: float = parameter("s", 0.0, 0.1, low_open=True, default=0.003)  # input older than this is stale
    fade_out: float = parameter("s", 0.0, 0.01, low_open=True, default=0.005)  # stale: the force ramps to zero over this
    fade_in: float = parameter("s", 0.0, 1.0, low_open=True, default=0.05)  # fresh again: it ramps back in over this
    stall_after: float = parameter("s", 0.002, 0.03, default=0.03)  # a loop period longer than this cuts out and aborts
    force_rate_limit: float = parameter("N/s", 0.0, low_open=True, default=2400.0)
    torque_rate_limit: float = parameter("N m/s", 0.0, low_open=True, default=40.0)
    grip_force_rate_limit: float = parameter("N/s", 0.0, low_open=True, default=1600.0)
    device_watchdog: float = parameter("s", 0.001, 0.03, default=0.02)  # the device zeroes its force after this without a reply
    device_lost_after: float = parameter("s", 0.01, 60.0, default=1.0)  # input this old: the device is gone, the trial aborts

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclass(frozen=True, kw_only=True)
class ButtonParameters:
    """The ``[buttons]`` table: which of a real device's buttons (the SDK's index, 0 the one on the grip) does what.

    A file without the table gets these defaults (:mod:`twinscope.app.devices.sigma7`).
    """

    clutch: int = parameter("-", 0, 31, default=0)  # held: the handle moves without moving the instrument
    estop: int = parameter("-", 0, 31, default=1)  # pressed: the emergency stop

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.clutch == self.estop:
            raise ParameterError(
                f"must differ from clutch {self.clutch!r} (one button cannot be both), got {self.estop!r}",
                owner="ButtonParameters",
                field="estop",
            )


@dataclass(frozen=True, kw_only=True)
class DeviceParameters:
    """A whole device file: one field per table (``[device]`` is :attr:`info`), and the file it came from."""

    info: DeviceInfo = parameter(key="device")
    source: Path  # the device file (given by the loader, not a key in the file)
    translation: TranslationParameters
    rotation: RotationParameters
    grip: GripParameters
    rendering: RenderingParameters
    safety: SafetyParameters = SafetyParameters()
    buttons: ButtonParameters = ButtonParameters()

    @property
    def name(self) -> str:
        return self.info.name


def device_names() -> list[str]:
    """Names of the shipped device descriptions (assets/devices)."""
    return assets.names("device")


def load_device(name_or_path: str | Path = "sigma7") -> DeviceParameters:
    """A shipped device by name (``sigma7``) or a device file by path; checked whole (:class:`AssetError` naming file and key)."""
    return read_asset(DeviceParameters, "device", name_or_path, with_source=True)


__all__ = [
    "ButtonParameters",
    "DeviceInfo",
    "DeviceParameters",
    "GripParameters",
    "RenderingParameters",
    "RotationParameters",
    "SafetyParameters",
    "TranslationParameters",
    "device_names",
    "load_device",
]
