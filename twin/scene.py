"""Scene files: where the robot, trocar, pad, pins, rings and the benchmark path are.

A scene is a TOML file under ``assets/scenes/`` (or any path a user gives). Every number of the
benchmark layout lives in such a file; this module only reads and validates it into frozen
dataclasses. All positions are in the ``world`` frame, SI units. Use :func:`load_scene` with a
shipped name (:func:`scene_names`) or a path; every key is described in docs/guide.md#scene.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np

from twinscope.twin.errors import AssetError, UnknownNameError

Vector3 = tuple[float, float, float]


@dataclass(frozen=True, kw_only=True)
class RobotPlacement:
    """The robot description and where its base stands."""

    urdf_path: Path
    base_position: Vector3  # [m], world
    base_rpy: Vector3  # [rad], fixed-axis roll, pitch, yaw
    tcp_frame: str
    shaft_frame: str
    pois: tuple[str, ...]
    seed_joint_positions: dict[str, float]  # [rad]

    @property
    def T_world_base(self) -> np.ndarray:
        return homogeneous(rpy_to_matrix(self.base_rpy), self.base_position)


@dataclass(frozen=True, kw_only=True)
class Trocar:
    """The incision point the instrument shaft must always pass through."""

    position: Vector3  # [m], world
    axis: Vector3  # unit vector into the patient, world
    min_tcp_depth: float  # [m], along axis


@dataclass(frozen=True, kw_only=True)
class StartPose:
    """TCP pose and gripper opening at the start of a trial."""

    tcp_position: Vector3  # [m], world
    tcp_rpy: Vector3  # [rad]
    gripper_angle: float  # [rad]

    @property
    def T_world_tcp(self) -> np.ndarray:
        return homogeneous(rpy_to_matrix(self.tcp_rpy), self.tcp_position)


@dataclass(frozen=True, kw_only=True)
class Instrument:
    """Contact properties of the instrument's jaws (their geometry is in the robot description)."""

    jaw_friction: float  # friction coefficient of the jaw faces


@dataclass(frozen=True, kw_only=True)
class Pad:
    """The training pad, a box.

    The pad gives under what presses on it: each contact point with it is a spring of
    ``contact_stiffness`` [N/m] and a damper of ``contact_damping`` [N s/m] (None: a rigid pad).
    """

    center: Vector3  # [m], world, centre of the box
    size: Vector3  # [m], edge lengths
    friction: float
    contact_stiffness: float | None = None  # [N/m] per contact point
    contact_damping: float | None = None  # [N s/m] per contact point

    @property
    def top_z(self) -> float:
        return self.center[2] + 0.5 * self.size[2]


@dataclass(frozen=True, kw_only=True)
class Table:
    """The table the pad lies on: a box whose top is the pad's bottom face, centred under the pad."""

    size: tuple[float, float, float]  # [m], edge lengths
    friction: float


@dataclass(frozen=True, kw_only=True)
class Pin:
    """An upright cylinder standing on the pad."""

    name: str
    base: Vector3  # [m], world, centre of the pin's base
    radius: float  # [m]
    height: float  # [m]


@dataclass(frozen=True, kw_only=True)
class Ring:
    """A torus lying flat (its axis along world z) at the start of a trial."""

    name: str
    center: Vector3  # [m], world
    major_radius: float  # [m], centre of the torus to the centre of the tube
    tube_radius: float  # [m]
    density: float  # [kg/m^3]
    friction: float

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
    x_start: float  # [m]
    x_end: float  # [m]
    z: float  # [m]
    y_center: float  # [m]
    amplitude: float  # [m], signed
    periods: float

    def point(self, s: np.ndarray | float) -> np.ndarray:
        """Point(s) on the path at normalised arc parameter s in [0, 1], world [m], shape (..., 3)."""
        s = np.asarray(s, dtype=float)
        x = self.x_start + (self.x_end - self.x_start) * s
        y = self.y_center + self.amplitude * np.sin(2.0 * math.pi * self.periods * s)
        return np.stack([x, y, np.full_like(x, self.z)], axis=-1)


@dataclass(frozen=True, kw_only=True)
class LogFrames:
    """How the frames of recorded trials (the DLR logs) relate to this scene's; world is shared.

    The logged TCP frame has its z axis along the jaws, like ours, but may be turned about it:
    ``tcp_yaw`` is the angle about z from the logged TCP frame to ours [rad], chosen so that the
    jaws close along our x axis with the grasped ring's centre on its +x side.
    """

    tcp_yaw: float = 0.0  # [rad]

    @property
    def T_logtcp_tcp(self) -> np.ndarray:
        """Our TCP frame in the logged one (a turn about z): T_world_tcp = T_world_logtcp @ this."""
        return homogeneous(rpy_to_matrix((0.0, 0.0, self.tcp_yaw)), (0.0, 0.0, 0.0))


@dataclass(frozen=True, kw_only=True)
class Roles:
    """Which robot frame and which scene objects play the SCT roles (paper 001, Table 2)."""

    tcp: str  # the robot frame SCOPE measures from
    ring: str  # the ring to move
    goal_pin: str  # the pin it goes on

    def objects(self) -> dict[str, str]:
        """Role -> name in the twin, as the SCOPE engine takes it."""
        return {"tcp": self.tcp, "ring": self.ring, "goal_pin": self.goal_pin}


@dataclass(frozen=True, kw_only=True)
class Scene:
    name: str
    description: str
    source: Path
    robot: RobotPlacement
    trocar: Trocar
    start: StartPose
    instrument: Instrument
    pad: Pad
    table: Table | None  # optional [table]; without one, what falls off the pad falls forever
    pins: tuple[Pin, ...]
    rings: tuple[Ring, ...]
    path: SinePath
    roles: Roles
    logs: LogFrames = LogFrames()  # optional [logs] table; identity when absent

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
    """Names of the scene presets shipped in assets/scenes."""
    folder = resources.files("twinscope.assets").joinpath("scenes")
    return sorted(p.name.removesuffix(".toml") for p in folder.iterdir() if p.name.endswith(".toml"))


def load_scene(name_or_path: str | Path = "dlr") -> Scene:
    """Load a scene preset by name (``dlr``) or from a TOML file path."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        if str(name_or_path) not in scene_names():
            raise UnknownNameError("scene", str(name_or_path), scene_names())
        path = Path(str(resources.files("twinscope.assets").joinpath("scenes", f"{name_or_path}.toml")))
    if not path.is_file():
        raise AssetError(f"scene file {path} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise AssetError(f"scene file {path} is not valid TOML: {exc}") from exc
    return _parse_scene(data, path)


class _Reader:
    """Typed access to a TOML table with error messages naming the file and the key path."""

    def __init__(self, data: dict[str, Any], source: Path, prefix: str = "") -> None:
        self.data = data
        self.source = source
        self.prefix = prefix

    def _where(self, key: str) -> str:
        return f"{self.source.name}: [{self.prefix}{key}]" if self.prefix else f"{self.source.name}: {key}"

    def _get(self, key: str) -> Any:
        if key not in self.data:
            raise AssetError(f"{self._where(key)} is missing")
        return self.data[key]

    def table(self, key: str) -> _Reader:
        value = self._get(key)
        if not isinstance(value, dict):
            raise AssetError(f"{self._where(key)} must be a table")
        return _Reader(value, self.source, f"{self.prefix}{key}.")

    def tables(self, key: str) -> list[_Reader]:
        value = self._get(key)
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value) or not value:
            raise AssetError(f"{self._where(key)} must be a non-empty array of tables ([[{key}]])")
        return [_Reader(v, self.source, f"{self.prefix}{key}[{i}].") for i, v in enumerate(value)]

    def string(self, key: str) -> str:
        value = self._get(key)
        if not isinstance(value, str) or not value:
            raise AssetError(f"{self._where(key)} must be a non-empty string, got {value!r}")
        return value

    def number(self, key: str, *, positive: bool = False, nonnegative: bool = False) -> float:
        value = self._get(key)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise AssetError(f"{self._where(key)} must be a finite number, got {value!r}")
        if positive and value <= 0.0:
            raise AssetError(f"{self._where(key)} must be > 0, got {value!r}")
        if nonnegative and value < 0.0:
            raise AssetError(f"{self._where(key)} must be >= 0, got {value!r}")
        return float(value)

    def vector3(self, key: str, *, positive: bool = False) -> Vector3:
        value = self._get(key)
        ok = isinstance(value, list) and len(value) == 3
        ok = ok and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
        if not ok:
            raise AssetError(f"{self._where(key)} must be a list of 3 finite numbers, got {value!r}")
        if positive and min(value) <= 0.0:
            raise AssetError(f"{self._where(key)} must have 3 positive entries, got {value!r}")
        return (float(value[0]), float(value[1]), float(value[2]))

    def strings(self, key: str) -> tuple[str, ...]:
        value = self._get(key)
        if not isinstance(value, list) or not value or not all(isinstance(v, str) and v for v in value):
            raise AssetError(f"{self._where(key)} must be a non-empty list of strings, got {value!r}")
        return tuple(value)

    def number_table(self, key: str) -> dict[str, float]:
        table = self.table(key)
        return {name: table.number(name) for name in table.data}


def _resolve_asset(relative: str, source: Path) -> Path:
    """A file named in a scene: relative to the scene file's folder, else to the packaged assets."""
    candidates = [source.parent / relative, Path(str(resources.files("twinscope.assets"))) / relative]
    for candidate in candidates:
        if candidate.is_file():
            return candidate.resolve()
    tried = ", ".join(str(c) for c in candidates)
    raise AssetError(f"{source.name}: file {relative!r} not found (tried {tried})")


def _parse_scene(data: dict[str, Any], source: Path) -> Scene:
    top = _Reader(data, source)
    meta = top.table("scene")

    robot = top.table("robot")
    urdf_path = _resolve_asset(robot.string("urdf"), source)
    placement = RobotPlacement(
        urdf_path=urdf_path,
        base_position=robot.vector3("base_position"),
        base_rpy=robot.vector3("base_rpy"),
        tcp_frame=robot.string("tcp_frame"),
        shaft_frame=robot.string("shaft_frame"),
        pois=robot.strings("pois"),
        seed_joint_positions=robot.number_table("seed_joint_positions"),
    )

    trocar_table = top.table("trocar")
    axis = np.array(trocar_table.vector3("axis"))
    norm = float(np.linalg.norm(axis))
    if norm < 1e-9:
        raise AssetError(f"{source.name}: [trocar.axis] must not be the zero vector")
    trocar = Trocar(
        position=trocar_table.vector3("position"),
        axis=tuple(float(v) for v in axis / norm),  # type: ignore[arg-type]
        min_tcp_depth=trocar_table.number("min_tcp_depth", nonnegative=True),
    )

    start_table = top.table("start")
    start = StartPose(
        tcp_position=start_table.vector3("tcp_position"),
        tcp_rpy=start_table.vector3("tcp_rpy"),
        gripper_angle=start_table.number("gripper_angle", nonnegative=True),
    )

    instrument = Instrument(jaw_friction=top.table("instrument").number("jaw_friction", nonnegative=True))

    pad_table = top.table("pad")
    compliance = [key for key in ("contact_stiffness", "contact_damping") if key in pad_table.data]
    if len(compliance) == 1:
        raise AssetError(f"{source.name}: [pad] needs both contact_stiffness and contact_damping, or neither; it has only {compliance[0]}")
    pad = Pad(
        center=pad_table.vector3("center"),
        size=pad_table.vector3("size", positive=True),
        friction=pad_table.number("friction", nonnegative=True),
        contact_stiffness=pad_table.number("contact_stiffness", positive=True) if compliance else None,
        contact_damping=pad_table.number("contact_damping", positive=True) if compliance else None,
    )

    table = None
    if "table" in data:
        table_table = top.table("table")
        table = Table(size=table_table.vector3("size", positive=True), friction=table_table.number("friction", nonnegative=True))
        if table.size[0] < pad.size[0] or table.size[1] < pad.size[1]:
            raise AssetError(f"{source.name}: [table.size] {list(table.size)} is smaller than the pad {list(pad.size)} it carries")

    pins = tuple(
        Pin(
            name=t.string("name"),
            base=t.vector3("base"),
            radius=t.number("radius", positive=True),
            height=t.number("height", positive=True),
        )
        for t in top.tables("pins")
    )
    rings = tuple(
        Ring(
            name=t.string("name"),
            center=t.vector3("center"),
            major_radius=t.number("major_radius", positive=True),
            tube_radius=t.number("tube_radius", positive=True),
            density=t.number("density", positive=True),
            friction=t.number("friction", nonnegative=True),
        )
        for t in top.tables("rings")
    )
    for ring in rings:
        if ring.tube_radius >= ring.major_radius:
            raise AssetError(f"{source.name}: ring {ring.name!r} has tube_radius >= major_radius")

    path_table = top.table("path")
    kind = path_table.string("kind")
    if kind != "sine":
        raise AssetError(f"{source.name}: [path.kind] is {kind!r}; valid kinds are: sine")
    path = SinePath(
        kind="sine",
        x_start=path_table.number("x_start"),
        x_end=path_table.number("x_end"),
        z=path_table.number("z"),
        y_center=path_table.number("y_center"),
        amplitude=path_table.number("amplitude"),
        periods=path_table.number("periods", positive=True),
    )

    logs = LogFrames()
    if "logs" in data:
        logs = LogFrames(tcp_yaw=top.table("logs").number("tcp_yaw"))

    names = [o.name for o in (*pins, *rings)]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise AssetError(f"{source.name}: object names must be unique; repeated: {', '.join(duplicates)}")

    roles_table = top.table("roles")
    roles = Roles(tcp=roles_table.string("tcp"), ring=roles_table.string("ring"), goal_pin=roles_table.string("goal_pin"))
    if roles.tcp != placement.tcp_frame:
        raise AssetError(f"{source.name}: [roles.tcp] is {roles.tcp!r}; it must be the robot's tcp_frame {placement.tcp_frame!r}")
    for key, value, valid in (("ring", roles.ring, [r.name for r in rings]), ("goal_pin", roles.goal_pin, [p.name for p in pins])):
        if value not in valid:
            raise AssetError(f"{source.name}: [roles.{key}] is {value!r}; valid choices are: {', '.join(valid)}")

    return Scene(
        name=meta.string("name"),
        description=meta.string("description"),
        source=source,
        robot=placement,
        trocar=trocar,
        start=start,
        instrument=instrument,
        pad=pad,
        table=table,
        pins=pins,
        rings=rings,
        path=path,
        roles=roles,
        logs=logs,
    )
