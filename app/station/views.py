"""The station's two cameras, as pure functions of the scene and the viewport: the endoscope and the free view.

The endoscope comes in through a port of its own on the body wall, as a laparoscope does in a real
MIRS set-up: the port sits at the instrument trocar's height, on the robot's side of the pad, on the
line that reaches the pad's centre at :data:`ENDOSCOPE_TILT` from vertical (the instrument then
comes in from the image's top, as in a laparoscope's picture). The camera is the scope's tip,
pushed in along that line until the pad and the start pose's jaws fill the free part of the view
(:data:`ENDOSCOPE_DEPTH` bounds the tip's distance from the pad), with the laparoscope's
:data:`ENDOSCOPE_FOV`. The free view looks from nearly above (:data:`FREE_TILT`) with a long lens
(:data:`FREE_FOV`), so that the pad fills the view and the trocar, 26 cm above it in the shipped
scenes, is still in it.

Both are framed for a viewport whose right side viser's control panel covers (:data:`PANEL_PX`):
the pad is centred in the part left of the panel and fits inside it. A view is a
:class:`CameraPose` (viser's ``position``, ``look_at``, ``up_direction``, vertical ``fov``).

Legend: c: the pad top's centre; P: the port; positions [m], world frame; pixels from the top left.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

from twinscope.twin.errors import ParameterError
from twinscope.twin.scene import Scene

__all__ = [
    "ENDOSCOPE_FOV",
    "PANEL_PX",
    "VIEWS",
    "CameraPose",
    "EndoscopePort",
    "View",
    "Viewport",
    "camera_pose",
    "endoscope_port",
    "pad_corners",
    "project",
]

View = Literal["endoscope", "free"]
VIEWS: tuple[View, ...] = get_args(View)
PANEL_PX = 400  # viser's control panel (control_width "large": 384 px and its 15 px margin) on the right [px]
ENDOSCOPE_FOV = math.radians(70.0)  # vertical field of view of a laparoscope [rad]
ENDOSCOPE_TILT = math.radians(35.0)  # of the scope's axis from vertical [rad]
ENDOSCOPE_DEPTH = (0.10, 0.20)  # the tip's distance from the pad's centre, least and most [m]
FREE_FOV = math.radians(25.0)  # [rad]
FREE_TILT = math.radians(15.0)  # of the free camera's line of sight from vertical [rad]
FREE_AZIMUTH = math.radians(-30.0)  # of the free camera about the pad, from the endoscope's side (+ counterclockwise) [rad]
MARGIN = 0.03  # of the free region's width and the viewport's height left around what a view frames [-]
UP = np.array((0.0, 0.0, 1.0))


@dataclass(frozen=True, kw_only=True)
class Viewport:
    """A browser's canvas [px] and how much of its right side viser's panel covers."""

    width: int
    height: int
    panel_px: int = PANEL_PX

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ParameterError(f"must be positive, got {self.width} x {self.height} px", owner="Viewport", field="size")
        if not 0 <= self.panel_px < self.width:
            raise ParameterError(f"must be 0 to {self.width - 1} px, got {self.panel_px}", owner="Viewport", field="panel_px")

    @property
    def aspect(self) -> float:
        return self.width / self.height

    @property
    def free_width(self) -> int:
        """The width left of the panel [px]."""
        return self.width - self.panel_px


DEFAULT_VIEWPORT = Viewport(width=1400, height=900)  # before a browser has said its size


@dataclass(frozen=True, kw_only=True)
class CameraPose:
    """A camera as viser takes it: where it is, the point it looks at, its up direction (world), vertical fov [rad]."""

    position: tuple[float, float, float]  # [m], world
    look_at: tuple[float, float, float]  # [m], world
    up: tuple[float, float, float]  # world
    fov: float  # [rad]


@dataclass(frozen=True, kw_only=True)
class EndoscopePort:
    """The endoscope's port on the body wall and its axis into the patient (unit, world)."""

    position: tuple[float, float, float]  # [m], world
    axis: tuple[float, float, float]


def pad_corners(scene: Scene) -> np.ndarray:
    """The pad box's eight corners (8, 3) [m], world."""
    center, half = np.array(scene.pad.center), 0.5 * np.array(scene.pad.size)
    signs = np.array([(x, y, z) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
    return center + signs * half


def _pad_top_center(scene: Scene) -> np.ndarray:
    return np.array((scene.pad.center[0], scene.pad.center[1], scene.pad.top_z))


def _away_from_robot(scene: Scene) -> np.ndarray:
    """The horizontal unit vector from the robot's base toward the pad (the side a camera sees the task from, unobstructed)."""
    away = _pad_top_center(scene)[:2] - np.array(scene.robot.base_position[:2])
    norm = float(np.linalg.norm(away))
    return np.array((1.0, 0.0, 0.0)) if norm < 1e-6 else np.array((away[0] / norm, away[1] / norm, 0.0))


def _line_of_sight(horizontal: np.ndarray, tilt: float) -> np.ndarray:
    """The unit direction looking down at `tilt` from vertical, coming from the side `horizontal` points to."""
    return -(math.sin(tilt) * horizontal + math.cos(tilt) * UP)


def endoscope_port(scene: Scene) -> EndoscopePort:
    """The endoscope's port: at the trocar's height, on the line to the pad's centre at ENDOSCOPE_TILT from vertical."""
    c = _pad_top_center(scene)
    axis = _line_of_sight(-_away_from_robot(scene), ENDOSCOPE_TILT)
    height = scene.trocar.position[2] - c[2]
    P = c - axis * (height / math.cos(ENDOSCOPE_TILT))
    return EndoscopePort(position=tuple(float(v) for v in P), axis=tuple(float(v) for v in axis))  # type: ignore[arg-type]


def project(points: np.ndarray, pose: CameraPose, viewport: Viewport) -> np.ndarray:
    """Pixels (n, 2) of world points (n, 3) in a pinhole camera of `pose` (viser's: right-handed, up kept vertical); NaN behind it."""
    forward = np.array(pose.look_at) - np.array(pose.position)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.array(pose.up))
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    relative = np.asarray(points, dtype=float) - np.array(pose.position)
    depth = relative @ forward
    f = 0.5 * viewport.height / math.tan(0.5 * pose.fov)  # [px]
    u = 0.5 * viewport.width + f * (relative @ right) / depth
    v = 0.5 * viewport.height + f * (relative @ down) / depth
    behind = depth <= 0.0
    return np.stack((np.where(behind, np.nan, u), np.where(behind, np.nan, v)), axis=1)


def _fit(pixels: np.ndarray, viewport: Viewport) -> bool:
    """Whether `pixels` lie inside the free region, MARGIN kept (none behind the camera)."""
    if np.isnan(pixels).any():
        return False
    mx, my = MARGIN * viewport.free_width, MARGIN * viewport.height
    return bool(
        pixels[:, 0].min() >= mx
        and pixels[:, 0].max() <= viewport.free_width - mx
        and pixels[:, 1].min() >= my
        and pixels[:, 1].max() <= viewport.height - my
    )


def _centred(at: np.ndarray, direction: np.ndarray, distance: float, fov: float, viewport: Viewport, framed: np.ndarray) -> CameraPose:
    """The camera `distance` back from `at` along `direction`, turned so the box around `framed`'s pixels is centred in the free region.

    The camera keeps its position and turns its look-at point (along its right and down axes): a
    scope pivots, it does not slide sideways.
    """
    position = at - direction * distance
    target_px = np.array((0.5 * viewport.free_width, 0.5 * viewport.height))

    def error(look: np.ndarray) -> np.ndarray:
        pixels = project(framed, CameraPose(position=_t(position), look_at=_t(look), up=_t(UP), fov=fov), viewport)
        return np.asarray(0.5 * (pixels.min(axis=0) + pixels.max(axis=0)) - target_px)

    look = at.copy()
    for _ in range(20):  # Newton's steps on the look-at point, by finite differences in the image
        e = error(look)
        if float(np.abs(e).max()) < 0.25:
            break
        forward = (look - position) / np.linalg.norm(look - position)
        right = np.cross(forward, UP)
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        step = 1e-3 * float(np.linalg.norm(look - position))
        J = np.stack([(error(look + step * axis) - e) / step for axis in (right, down)], axis=1)
        look = look - np.linalg.solve(J, e) @ np.stack((right, down))
    return CameraPose(position=_t(position), look_at=_t(look), up=_t(UP), fov=fov)


def _t(v: np.ndarray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def _closest_fitting(framed: np.ndarray, near: float, far: float, make: Callable[[float], CameraPose], viewport: Viewport) -> CameraPose:
    """The pose of `make(distance)` at the least distance in [near, far] whose image of `framed` fits (far if none does)."""
    if _fit(project(framed, make(near), viewport), viewport):
        return make(near)
    lo, hi = near, far
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if _fit(project(framed, make(mid), viewport), viewport):
            hi = mid
        else:
            lo = mid
    return make(hi)


def camera_pose(view: View, scene: Scene, viewport: Viewport = DEFAULT_VIEWPORT) -> CameraPose:
    """The camera of `view` on `scene`, framed for `viewport`: the pad centred left of the panel and inside the view.

    endoscope: from the port's line (:func:`endoscope_port`), its tip ENDOSCOPE_DEPTH from the pad, the pad and
    the start pose's jaws in view;
    free: FREE_TILT from vertical, FREE_AZIMUTH about the pad from the endoscope's side, far enough
    back that the pad and the trocar point both fit.
    """
    c = _pad_top_center(scene)
    corners = pad_corners(scene)
    if view == "endoscope":
        axis = np.array(endoscope_port(scene).axis)

        framed = np.vstack((corners, np.array(scene.start.tcp_position)[None, :]))  # and the instrument's jaws at the start

        def scope(distance: float) -> CameraPose:
            return _centred(c, axis, distance, ENDOSCOPE_FOV, viewport, framed)

        return _closest_fitting(framed, *ENDOSCOPE_DEPTH, scope, viewport)
    if view == "free":
        side = _away_from_robot(scene)
        cos, sin = math.cos(FREE_AZIMUTH), math.sin(FREE_AZIMUTH)
        horizontal = np.array((cos * side[0] - sin * side[1], sin * side[0] + cos * side[1], 0.0))
        direction = _line_of_sight(horizontal, FREE_TILT)
        framed = np.vstack((corners, np.array(scene.trocar.position)[None, :]))
        height = scene.trocar.position[2] - c[2]
        at = c + 0.35 * height * UP  # aim between the pad and the trocar so that both are in view

        def free(distance: float) -> CameraPose:
            return _centred(at, direction, distance, FREE_FOV, viewport, framed)

        return _closest_fitting(framed, 0.1, 3.0, free, viewport)
    raise ParameterError(f"unknown view {view!r}; views are: {', '.join(VIEWS)}", owner="camera_pose", field="view")
