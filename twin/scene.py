"""Scene files: where the robot, trocar, pad, pins, rings, the benchmark path and the path fixture's curve are.

A scene is a TOML file, a shipped one by name (``assets/scenes/dlr.toml`` is ``dlr``) or any path
(:func:`load_scene`). Every number of the benchmark layout lives in such a file; this module
declares its tables as frozen dataclasses, one per table, read and checked by the one reader
(:mod:`twinscope.twin.config`). All positions are in the ``world`` frame, SI units. ``[roles]``
says which robot frame and which objects play the SCT roles, so nothing outside the data names
this scene's objects. Every key is described in docs/guide.md#scene.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from twinscope.twin import assets
from twinscope.twin.config import Declaration, check_ranges, check_value, parameter, read_asset
from twinscope.twin.errors import AssetError, ParameterError, UnknownNameError
from twinscope.twin.scene_checks import check_layout

Vector3 = tuple[float, float, float]
_POSITION = Declaration(unit="m")


@dataclass(frozen=True, kw_only=True)
class SceneInfo:
    """The ``[scene]`` table: the scene's name and what it shows."""

    name: str
    description: str
    sct: Path = parameter(asset="sct_set", default=Path("dlr"))  # the SCT set: a shipped one's name, or a folder beside this file


@dataclass(frozen=True, kw_only=True)
class RobotPlacement:
    """The robot description and where its base stands."""

    urdf_path: Path = parameter(key="urdf", asset="robot")  # a shipped robot's name, or a path beside the scene file
    base_position: Vector3 = parameter("m")  # world
    base_rpy: Vector3 = parameter("rad")  # fixed-axis roll, pitch, yaw
    tcp_frame: str
    shaft_frame: str
    pois: tuple[str, ...] = parameter(min_items=1)
    seed_joint_positions: dict[str, float] = parameter("rad")

    def __post_init__(self) -> None:
        check_ranges(self)

    @property
    def T_world_base(self) -> np.ndarray:
        return homogeneous(rpy_to_matrix(self.base_rpy), self.base_position)


@dataclass(frozen=True, kw_only=True)
class Trocar:
    """The incision point the instrument shaft must always pass through."""

    position: Vector3 = parameter("m")  # world
    axis: Vector3 = parameter("-")  # into the patient, world; normalised on construction
    min_tcp_depth: float = parameter("m", 0.0)  # along axis

    def __post_init__(self) -> None:
        check_ranges(self)
        axis = np.array(self.axis, dtype=float)
        norm = float(np.linalg.norm(axis))
        if norm < 1e-9:
            raise ParameterError(f"must not be the zero vector, got {list(self.axis)}", owner="Trocar", field="axis")
        object.__setattr__(self, "axis", tuple(float(v) for v in axis / norm))


@dataclass(frozen=True, kw_only=True)
class StartPose:
    """TCP pose and gripper opening at the start of a trial."""

    tcp_position: Vector3 = parameter("m")  # world
    tcp_rpy: Vector3 = parameter("rad")
    gripper_angle: float = parameter("rad", 0.0)

    def __post_init__(self) -> None:
        check_ranges(self)

    @property
    def T_world_tcp(self) -> np.ndarray:
        return homogeneous(rpy_to_matrix(self.tcp_rpy), self.tcp_position)


@dataclass(frozen=True, kw_only=True)
class Instrument:
    """Contact properties of the instrument's jaws (their geometry is in the robot description)."""

    jaw_friction: float = parameter("-", 0.0)  # friction coefficient of the jaw faces

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclass(frozen=True, kw_only=True)
class Pad:
    """The training pad, a box.

    The pad gives under what presses on it: each contact point with it is a spring of
    ``contact_stiffness`` [N/m] and a damper of ``contact_damping`` [N s/m] (None: a rigid pad).
    """

    center: Vector3 = parameter("m")  # world, centre of the box
    size: Vector3 = parameter("m", 0.0, low_open=True)  # edge lengths
    friction: float = parameter("-", 0.0)
    contact_stiffness: float | None = parameter("N/m", 0.0, low_open=True, default=None)  # per contact point
    contact_damping: float | None = parameter("N s/m", 0.0, low_open=True, default=None)  # per contact point

    def __post_init__(self) -> None:
        check_ranges(self)
        given = [name for name in ("contact_stiffness", "contact_damping") if getattr(self, name) is not None]
        if len(given) == 1:
            raise ParameterError(f"needs both contact_stiffness and contact_damping, or neither; it has only {given[0]}", owner="Pad")

    @property
    def top_z(self) -> float:
        return self.center[2] + 0.5 * self.size[2]


@dataclass(frozen=True, kw_only=True)
class Table:
    """The table the pad lies on: a box whose top is the pad's bottom face, centred under the pad."""

    size: Vector3 = parameter("m", 0.0, low_open=True)  # edge lengths
    friction: float = parameter("-", 0.0)

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclass(frozen=True, kw_only=True)
class Pin:
    """An upright cylinder standing on the pad."""

    name: str
    base: Vector3 = parameter("m")  # world, centre of the pin's base
    radius: float = parameter("m", 0.0, low_open=True)
    height: float = parameter("m", 0.0, low_open=True)

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclass(frozen=True, kw_only=True)
class Ring:
    """A torus lying flat (its axis along world z) at the start of a trial."""

    name: str
    center: Vector3 = parameter("m")  # world
    major_radius: float = parameter("m", 0.0, low_open=True)  # centre of the torus to the centre of the tube
    tube_radius: float = parameter("m", 0.0, low_open=True)
    density: float = parameter("kg/m^3", 0.0, low_open=True)
    friction: float = parameter("-", 0.0)

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.tube_radius >= self.major_radius:
            raise ParameterError(
                f"must be below major_radius {self.major_radius!r} m, got {self.tube_radius!r}", owner="Ring", field="tube_radius"
            )

    @property
    def mass(self) -> float:
        """Mass from the torus volume 2 pi^2 R r^2 [kg]."""
        return self.density * 2.0 * math.pi**2 * self.major_radius * self.tube_radius**2


@dataclass(frozen=True, kw_only=True)
class SinePath:
    """Benchmark two's path: y = y_center + amplitude sin(2 pi periods s), s in [0, 1] along x.

    The amplitude is signed: a negative one mirrors the sine (it first swings toward -y).
    """

    kind: Literal["sine"]
    x_start: float = parameter("m")
    x_end: float = parameter("m")
    z: float = parameter("m")
    y_center: float = parameter("m")
    amplitude: float = parameter("m")  # signed
    periods: float = parameter("-", 0.0, low_open=True)

    def __post_init__(self) -> None:
        check_ranges(self)

    def point(self, s: np.ndarray | float) -> np.ndarray:
        """Point(s) on the path at normalised arc parameter s in [0, 1], world [m], shape (..., 3)."""
        s = np.asarray(s, dtype=float)
        x = self.x_start + (self.x_end - self.x_start) * s
        y = self.y_center + self.amplitude * np.sin(2.0 * math.pi * self.periods * s)
        return np.stack([x, y, np.full_like(x, self.z)], axis=-1)


@dataclass(frozen=True, kw_only=True)
class SplinePath:
    """A curve through waypoints: the natural cubic spline through them (twinscope.fixtures.paths.SplineCurve)."""

    kind: Literal["spline"]
    points: tuple[Vector3, ...] = parameter(min_items=2, what="a list of at least two [x, y, z] waypoints [m]")  # world

    def __post_init__(self) -> None:
        for point in self.points:
            check_value(point, _POSITION, owner="SplinePath", field="points")
        for i, (a, b) in enumerate(itertools.pairwise(self.points)):
            if a == b:
                raise ParameterError(
                    f"repeats waypoint {i} {list(a)}; consecutive waypoints must differ", owner="SplinePath", field="points"
                )


@dataclass(frozen=True, kw_only=True)
class LogFrames:
    """How the frames of recorded trials (the DLR logs) relate to this scene's; world is shared.

    The logged TCP frame has its z axis along the jaws, like ours, but may be turned about it:
    ``tcp_yaw`` is the angle about z from the logged TCP frame to ours [rad], chosen so that the
    jaws close along our x axis with the grasped ring's centre on its +x side.
    """

    tcp_yaw: float = parameter("rad", default=0.0)

    def __post_init__(self) -> None:
        check_ranges(self)

    @property
    def T_logtcp_tcp(self) -> np.ndarray:
        """Our TCP frame in the logged one (a turn about z): T_world_tcp = T_world_logtcp @ this."""
        return homogeneous(rpy_to_matrix((0.0, 0.0, self.tcp_yaw)), (0.0, 0.0, 0.0))


@dataclass(frozen=True, kw_only=True)
class TaskStep:
    """One step of the task (``[[roles.steps]]``): the objects playing the SCT roles while it lasts."""

    ring: str  # the ring to move
    goal_pin: str  # the pin it goes on


@dataclass(frozen=True, kw_only=True)
class Roles:
    """Which robot frame and which scene objects play the SCT roles (paper 001, Table 2), step by step.

    A task moves the rings one after another: step k's ring onto step k's goal pin, each step through
    the whole SCT sequence of the benchmark.
    """

    tcp: str  # the robot frame SCOPE measures from
    steps: tuple[TaskStep, ...] = parameter(min_items=1)

    def objects(self, step: int = 0) -> dict[str, str]:
        """Role -> name in the twin during a step, as the SCOPE engine takes it."""
        return {"tcp": self.tcp, "ring": self.steps[step].ring, "goal_pin": self.steps[step].goal_pin}


@dataclass(frozen=True, kw_only=True)
class Scene:
    """A whole scene file: one field per table (``[scene]`` is :attr:`info`), and the file it came from."""

    info: SceneInfo = parameter(key="scene")
    source: Path  # the scene file (given by the loader, not a key in the file)
    robot: RobotPlacement
    trocar: Trocar
    start: StartPose
    instrument: Instrument
    pad: Pad
    table: Table | None = None  # without one, what falls off the pad falls forever
    pins: tuple[Pin, ...] = parameter(min_items=1)
    rings: tuple[Ring, ...] = parameter(min_items=1)
    path: SinePath | None = None  # the path drawn on the pad for tasks along it (benchmark two); None: the scene has none
    path_fixture: SinePath | SplinePath | None = None  # the curve the path fixture pulls toward (None: `path`)
    roles: Roles
    logs: LogFrames = LogFrames()  # identity when absent

    def __post_init__(self) -> None:
        names = [p.name for p in self.pins] + [r.name for r in self.rings]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ParameterError(f"object names must be unique; repeated: {', '.join(duplicates)}", owner="Scene")
        if self.table is not None and (self.table.size[0] < self.pad.size[0] or self.table.size[1] < self.pad.size[1]):
            raise ParameterError(
                f"{list(self.table.size)} is smaller than the pad {list(self.pad.size)} it carries", owner="Scene", field="table.size"
            )
        if self.path is None and self.path_fixture is not None:
            raise ParameterError(
                "is given, but [path] is not: the path fixture pulls toward a drawn path's curve", owner="Scene", field="path_fixture"
            )
        roles = self.roles
        if roles.tcp != self.robot.tcp_frame:
            raise ParameterError(
                f"is {roles.tcp!r}; it must be the robot's tcp_frame {self.robot.tcp_frame!r}", owner="Scene", field="roles.tcp"
            )
        for index, step in enumerate(roles.steps):
            for role, value, valid in (
                ("ring", step.ring, [r.name for r in self.rings]),
                ("goal_pin", step.goal_pin, [p.name for p in self.pins]),
            ):
                if value not in valid:
                    raise ParameterError(
                        f"is {value!r}; valid choices are: {', '.join(valid)}", owner="Scene", field=f"roles.steps[{index}].{role}"
                    )
        check_layout(self)

    @property
    def name(self) -> str:
        return self.info.name

    def drawn_path(self, purpose: str) -> SinePath:
        """The path drawn on the pad; a scene without one raises :class:`AssetError` saying what needed it."""
        if self.path is None:
            raise AssetError(f"{self.source.name}: has no [path] table; {purpose} needs the path drawn on the pad")
        return self.path

    def pin(self, name: str) -> Pin:
        for pin in self.pins:
            if pin.name == name:
                return pin
        raise UnknownNameError("pin", name, [p.name for p in self.pins])

    def ring(self, name: str) -> Ring:
        for ring in self.rings:
            if ring.name == name:
                return ring
        raise UnknownNameError("ring", name, [r.name for r in self.rings])


def rpy_to_matrix(rpy: Vector3) -> np.ndarray:
    """Rotation matrix of fixed-axis roll, pitch, yaw (URDF convention): Rz(yaw) Ry(pitch) Rx(roll)."""
    roll, pitch, yaw = rpy
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def homogeneous(rotation: np.ndarray, translation: Vector3 | np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rotation
    T[:3, 3] = translation
    return T


def scene_names() -> list[str]:
    """Names of the shipped scenes (assets/scenes)."""
    return assets.names("scene")


def load_scene(name_or_path: str | Path = "dlr") -> Scene:
    """A shipped scene by name (``dlr``) or a scene file by path; checked whole (:class:`AssetError` naming file and key)."""
    return read_asset(Scene, "scene", name_or_path, with_source=True)
