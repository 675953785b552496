"""Object-centric digital twin (ODT): training pad, pins, rings and the instrument's jaws in PyBullet.

The physics half of the digital twin (paper 001, Section 3.3): it simulates the pad, the pins and the
rings, carries the instrument's jaws at the robot twin's TCP, and reports object poses, interaction
wrenches and semantic states ("ring grasped", "ring on pin goal", ...). The robot twin is the master:
the ODT never moves the robot. Why the model is built so, with its figures: docs/calibration.md#odt.

How it is modelled
- One PyBullet client per twin (DIRECT mode, no global state), fixed step ``dt``, gravity along -z.
- Pad: a static box whose contacts are a spring and a damper per contact point (scene [pad]
  contact_stiffness, contact_damping: silicone gives under a jaw tip); pins: static cylinders. The
  table under the pad (scene [table]) joins the physics only once a ring or the low jaws come over
  the pad's edge.
- A ring: a torus built from ``ring_segments`` capsules whose axes form a regular polygon of mean
  radius = the major radius (a capsule is an exact swept sphere in Bullet, so the tube radius is
  exact); a free body with the torus's mass and inertia.
- Instrument: one body made of the clevis (the URDF's jaw parent link) and the two jaws on their
  revolute joints, geometry, masses and grip torque (the joints' effort limit) read from the URDF.
  The clevis is driven kinematically: every tick it starts at the last commanded pose with the twist
  that reaches the new one in exactly one step, so the contact solver sees the true jaw velocity; it
  is heavy (``instrument_mass``) so contacts barely deflect it within a step. The jaws are a
  critically damped position servo of the opening (and of their symmetry, as the URDF's mimic
  joint), torques limited to the effort: they squeeze with a bounded grip and stop at what they
  close on. The servo acts on the jaw drive's reflected inertia (``jaw_drive_inertia``).
- Grasp: a ring becomes grasped only when both jaws press on it with at least ``grasp_force`` while
  the gripper is commanded closed below the jaws' actual opening (for ``grasp_ticks`` ticks); the
  drives then squeeze with their full grip torque (the URDF effort) at where the jaws touch it. A fixed
  hold constraint (pivot at the TCP) then carries the ring; the jaws stay where they closed and
  their contacts with the ring pause, so that the squeeze does not fight the constraint. The hold
  stands for the friction of the grasp: it gives at most the squeeze's sliding capacity mu N, so a
  larger load moves the ring in the jaws (pressed onto the pad or a pin it slides up the jaws or
  turns between the faces; pulled, it slides out). A slip beyond ``hold_max_slip`` /
  ``hold_max_slip_angle``: while the ring's tube is still between the faces the hold takes it where
  it went and holds it there, and it breaks once the tube has left them. Each step starts the clevis
  at its commanded pose, and a held ring moves with it, so that an instrument held back by the pad
  or a pin (it lags its command) does not read as a slip. The constraint carries the torques of a
  grasp; pushed against the pad or a pin, a ring turns in the jaws and the hold takes it so.
  After a break the jaws stay at the opening they held and only their contacts hold the ring,
  so it can slip and drop. Opening the gripper past the held opening by ``release_margin`` releases
  it. After a hold ends, the jaws' contacts with the ring come back only once jaws and ring are
  apart: the ring may have turned in the jaws while the hold carried it, and contacts switched on
  inside each other would fling the light ring out.
- Small objects are handled at the physics boundary, never by scaling the world: every box and
  cylinder gets ``collision_margin`` (capsules are their own margin).

Legend: ``T_a_b`` is the 4x4 pose of frame b in frame a. Wrenches are ``[f; m]`` [N, N m] in world
axes; ``wrench(ref, tar)`` is what ``tar`` exerts on ``ref``, the moment taken about ``ref``'s point:
the TCP for the instrument, the centre for a ring, the base centre for a pin, the top-face centre for
the pad. PyBullet's quaternions (x, y, z, w) are read and made only at the PyBullet boundary (the
section below, and the compiled arithmetic of the tick in :mod:`twinscope.twin.odt_kernel`, whose
arguments in that order are named ``xyzw``); the rest of the module holds matrices or w-x-y-z.
"""

from __future__ import annotations

import math
import os
import sys
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Literal

import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient

from twinscope.twin.errors import AssetError, InvalidCommandError, TwinscopeError, UnknownNameError
from twinscope.twin.odt_kernel import bullet_quaternion, carried_pose, clevis_twist, command_pose, hold_slip, pose_from_bullet, tcp_offset
from twinscope.twin.scene import Pin, Ring, Scene, homogeneous, rpy_to_matrix
from twinscope.twin.scene_checks import CONTACT_TOLERANCE
from twinscope.twin.spatial import clamp, transform_point

INSTRUMENT = "instrument"
PAD = "pad"
TABLE = "table"  # under the pad; not an object of SCOPE's (it is in no SCT)
JAW_JOINTS = ("jaw_upper", "jaw_lower")  # the gripper opening is q_upper - q_lower, as in the RDT
_MAX_COMPOUND_CHILDREN = 16  # PyBullet silently drops the children of a compound shape beyond this
# A held ring is carried by hand only when the clevis ended its step farther than this from its
# command [m] (or turned by more than CARRY_SLACK / 10 mm, quaternion test): free in the air it ends
# within about 0.4 um, and the constraint alone keeps the ring with it.
CARRY_SLACK = 1e-6
_CARRY_DOT = math.cos(0.5 * CARRY_SLACK / 0.01)

SEMANTIC_STATES: dict[str, Literal["ring", "instrument"]] = {
    "ring_on_pad": "ring",
    "ring_grasped": "ring",
    "ring_on_pin": "ring",
    "ring_dropped": "ring",
    "instrument_touching_pad": "instrument",
    "instrument_touching_pin": "instrument",
}


class SceneOverlapError(AssetError):
    """Objects of a scene intersect at the start, or a ring is not above the pad."""


class PhysicsBlowupError(TwinscopeError):
    """The physics state went invalid (an object moved impossibly fast); nothing it reports is usable."""


class OdtEventKind(Enum):
    GRASP = "grasp"
    RELEASE = "release"
    HOLD_BROKEN = "hold_broken"
    BLOWUP = "blowup"
    INSTRUMENT_BLOCKED = "instrument_blocked"  # the pad or a pin keeps the jaws from the robot's TCP


@dataclass(frozen=True, kw_only=True)
class OdtEvent:
    """Something that happened in the ODT, at simulated time `time` [s]."""

    time: float
    kind: OdtEventKind
    obj: str
    detail: str


@dataclass(frozen=True, kw_only=True)
class OdtSettings:
    """Parameters of the physics world and of the grasp logic."""

    dt: float = 0.001  # physics step [s]
    gravity: float = 9.81  # [m/s^2], along world -z
    # Sequential-impulse passes per step. 20 costs half of PyBullet's default 50 and gives the same
    # resting drift, placements and grasp/drop decisions (`twinscope bench odt`); 10 lets a single
    # jaw's press force wander by half (0.52 N against 0.99 N at 50, 1.22 N at 20).
    solver_iterations: int = 20
    collision_margin: float = 1e-4  # [m], boxes and cylinders; must stay below half the thinnest box
    ring_segments: int = 16  # capsules per torus, at most 16 (PyBullet's limit of children per compound)
    instrument_mass: float = 1.0  # [kg], the clevis body: heavy against a ring of a fraction of a gram
    instrument_inertia: float = 1e-2  # [kg m^2] about each axis of the clevis body
    jaw_drive_inertia: float = 1e-5  # [kg m^2] reflected inertia of each jaw's drive about its joint axis
    jaw_bandwidth: float = 30.0  # [Hz] of the jaws' position servo (critically damped)
    touch_force: float = 1e-3  # [N] a contact normal force at least this large counts as touching
    touch_distance: float = 2e-5  # [m] the instrument touches what is at most this far from its surface
    grasp_force: float = 0.5  # [N] each jaw must press on the ring at least this hard for a grasp
    grasp_ticks: int = 5  # consecutive ticks the grasp condition must hold
    squeeze_margin: float = 0.005  # [rad] command below the jaws' opening by this = closing on something
    hold_max_slip: float = 5e-4  # [m] displacement of the ring in the jaws after which the hold takes it where it went
    hold_max_slip_angle: float = 0.1  # [rad] rotation of the ring in the jaws, the same
    release_margin: float = 0.02  # [rad] gripper command past the held opening that lets the ring go
    max_speed: float = 5.0  # [m/s] a ring faster than this is a physics blow-up
    max_angular_speed: float = 2000.0  # [rad/s]
    spawn_tolerance: float = CONTACT_TOLERANCE  # [m] penetration between objects tolerated at the start (what a scene is checked with)

    def __post_init__(self) -> None:
        positive = (
            "dt", "gravity", "collision_margin", "instrument_mass", "instrument_inertia", "jaw_drive_inertia",
            "jaw_bandwidth",
            "touch_force", "touch_distance", "grasp_force", "squeeze_margin", "hold_max_slip", "hold_max_slip_angle",
            "release_margin",
            "max_speed", "max_angular_speed", "spawn_tolerance",
        )  # fmt: skip
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise TwinscopeError(f"OdtSettings.{name} must be a positive finite number, got {value!r}")
        for name, low in (("solver_iterations", 1), ("ring_segments", 6), ("grasp_ticks", 1)):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= low):
                raise TwinscopeError(f"OdtSettings.{name} must be an integer >= {low}, got {value!r}")
        if self.ring_segments > _MAX_COMPOUND_CHILDREN:
            raise TwinscopeError(f"OdtSettings.ring_segments must be <= {_MAX_COMPOUND_CHILDREN}, got {self.ring_segments}")
        if self.grasp_force < self.touch_force:
            raise TwinscopeError("OdtSettings.grasp_force must be >= touch_force")


# ---------------------------------------------------------------------------------- PyBullet boundary
def pin_through(T_world_ring: np.ndarray, ring: Ring, pins: Sequence[Pin]) -> str | None:
    """The pin that passes through the ring's hole within the pin's height (ring pose T_world_ring), or None."""
    nx, ny, nz = T_world_ring[:3, 2].tolist()  # the ring's axis (its z), world
    cx, cy, cz = T_world_ring[:3, 3].tolist()
    if abs(nz) < 0.5:
        return None  # a ring standing on edge is on no pin
    for pin in pins:
        bx, by, bz = pin.base
        height = (nx * (cx - bx) + ny * (cy - by) + nz * (cz - bz)) / nz  # where the pin's axis crosses the ring's plane
        dx, dy, dz = bx - cx, by - cy, bz + height - cz  # from the centre to that crossing
        clearance = ring.major_radius - ring.tube_radius - pin.radius / abs(nz)
        if 0.0 <= height <= pin.height and math.sqrt(dx * dx + dy * dy + dz * dz) < clearance:
            return pin.name
    return None


def _connect() -> BulletClient:
    """A DIRECT-mode client of its own. PyBullet's C core prints "argv[0]=" to the process's stdout on
    every connection, which would corrupt machine-readable output (``--json``), so file descriptor 1
    points to the null device while it connects."""
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        return BulletClient(connection_mode=pybullet.DIRECT)
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def _to_bullet(T: np.ndarray) -> tuple[Sequence[float], tuple[float, float, float, float]]:
    """4x4 pose -> PyBullet (position, quaternion x y z w)."""
    return T[:3, 3].tolist(), bullet_quaternion(T)


def _from_bullet(position: tuple[float, ...], xyzw: tuple[float, ...]) -> np.ndarray:
    """PyBullet (position, quaternion x y z w) -> a new 4x4 pose; the quaternion is normalised first."""
    T = np.empty((4, 4))
    pose_from_bullet(position, xyzw, T)
    return T


_NOT_FINITE = "instrument: the TCP pose or gripper angle contains NaN or inf"


class _Api:
    """The PyBullet calls of the tick, bound to one client once (BulletClient re-binds on every access)."""

    def __init__(self, client: BulletClient) -> None:
        self.reset_base = client.resetBasePositionAndOrientation
        self.reset_velocity = client.resetBaseVelocity
        self.motors = client.setJointMotorControlArray
        self.step = client.stepSimulation
        self.joint_states = client.getJointStates
        self.base_pose = client.getBasePositionAndOrientation
        self.base_velocity = client.getBaseVelocity
        self.contacts = client.getContactPoints
        self.constraint_state = client.getConstraintState


# ---------------------------------------------------------------------------------- the instrument
@dataclass(frozen=True, kw_only=True, eq=False)
class CollisionShape:
    """A primitive collision shape of a link, placed at T_link_shape."""

    kind: Literal["box", "cylinder", "sphere"]
    half_extents: tuple[float, float, float]  # box [m]
    radius: float  # cylinder, sphere [m]
    length: float  # cylinder, along its z [m]
    T_link_shape: np.ndarray


@dataclass(frozen=True, kw_only=True, eq=False)
class JawModel:
    """One jaw: its revolute joint on the clevis and its link."""

    joint: str
    link: str
    T_clevis_joint: np.ndarray  # joint frame in the clevis frame at q = 0
    axis: tuple[float, float, float]  # in the joint frame
    axis_index: int  # which coordinate axis of the link frame the joint turns about
    lower: float  # [rad]
    upper: float  # [rad]
    grip_torque: float  # [N m], the URDF effort limit
    mass: float  # [kg]
    com: tuple[float, float, float]  # [m], link frame
    inertia: tuple[float, float, float]  # [kg m^2], principal moments at the centre of mass
    shapes: tuple[CollisionShape, ...]


@dataclass(frozen=True, kw_only=True, eq=False)
class InstrumentModel:
    """The part of the instrument the ODT simulates: clevis and jaws, read from the robot description."""

    clevis_link: str
    clevis_shapes: tuple[CollisionShape, ...]
    jaws: tuple[JawModel, JawModel]  # upper, lower
    T_clevis_tcp: np.ndarray

    @property
    def clevis_axes(self) -> tuple[int, int, int]:
        """Indices of the clevis axes: the jaws' opening direction, their hinge axis, their length."""
        hinge = self.jaws[0].axis_index
        length = int(np.argmax(np.abs(self.T_clevis_tcp[:3, 3])))
        return (3 - hinge - length, hinge, length)

    @property
    def jaw_half_width(self) -> float:
        """Half the jaws' width along their hinge axis [m]."""
        hinge = self.jaws[0].axis_index
        return min(max(_half_extent(shape, hinge) for shape in jaw.shapes) for jaw in self.jaws)

    @property
    def jaw_reach(self) -> float:
        """Distance [m] from the hinge to the jaws' tips, along their length."""
        along = self.clevis_axes[2]
        return max(float(s.T_link_shape[along, 3]) + _half_extent(s, along) for jaw in self.jaws for s in jaw.shapes)

    @property
    def jaw_thickness(self) -> float:
        """A jaw's thickness [m] along the opening direction."""
        opening = self.clevis_axes[0]
        return max(2.0 * _half_extent(s, opening) for jaw in self.jaws for s in jaw.shapes)


def _half_extent(shape: CollisionShape, axis: int) -> float:
    """Half the extent [m] of a collision shape along an axis of its link frame."""
    R = shape.T_link_shape[:3, :3]
    if shape.kind == "box":
        return float(np.abs(R[axis]).dot(shape.half_extents))
    if shape.kind == "cylinder":
        return float(shape.radius * math.sqrt(max(0.0, 1.0 - R[axis, 2] ** 2)) + 0.5 * shape.length * abs(R[axis, 2]))
    return shape.radius


def _floats(text: str | None, count: int, where: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in (text or "").split())
    except ValueError:
        values = ()
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise AssetError(f"{where}: expected {count} finite numbers, got {text!r}")
    return values


def _origin(element: ET.Element | None, where: str) -> np.ndarray:
    origin = None if element is None else element.find("origin")
    if origin is None:
        return np.eye(4)
    xyz = _floats(origin.get("xyz", "0 0 0"), 3, f"{where} origin xyz")
    rpy = _floats(origin.get("rpy", "0 0 0"), 3, f"{where} origin rpy")
    return homogeneous(rpy_to_matrix(rpy), xyz)  # type: ignore[arg-type]


def _link_shapes(link: ET.Element, where: str) -> tuple[CollisionShape, ...]:
    shapes = []
    for collision in link.findall("collision"):
        geometry = collision.find("geometry")
        primitive = None if geometry is None else next(iter(geometry), None)
        if primitive is None:
            raise AssetError(f"{where}: a collision element has no geometry")
        T = _origin(collision, where)
        if primitive.tag == "box":
            size = _floats(primitive.get("size"), 3, f"{where} box size")
            shapes.append(CollisionShape(kind="box", half_extents=tuple(0.5 * s for s in size), radius=0.0, length=0.0, T_link_shape=T))  # type: ignore[arg-type]
        elif primitive.tag == "cylinder":
            (radius,) = _floats(primitive.get("radius"), 1, f"{where} cylinder radius")
            (length,) = _floats(primitive.get("length"), 1, f"{where} cylinder length")
            shapes.append(CollisionShape(kind="cylinder", half_extents=(0.0, 0.0, 0.0), radius=radius, length=length, T_link_shape=T))
        elif primitive.tag == "sphere":
            (radius,) = _floats(primitive.get("radius"), 1, f"{where} sphere radius")
            shapes.append(CollisionShape(kind="sphere", half_extents=(0.0, 0.0, 0.0), radius=radius, length=0.0, T_link_shape=T))
        else:
            raise AssetError(f"{where}: collision geometry {primitive.tag!r} is not supported; use box, cylinder or sphere")
    return tuple(shapes)


def read_instrument(urdf_path: Path, tcp_frame: str) -> InstrumentModel:
    """Clevis, jaws and TCP offset from a robot description (joints ``jaw_upper``, ``jaw_lower``)."""
    try:
        root = ET.parse(urdf_path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise AssetError(f"robot description {urdf_path} could not be read: {exc}") from exc
    joints = {j.get("name"): j for j in root.findall("joint")}
    links = {link.get("name"): link for link in root.findall("link")}
    where = urdf_path.name

    def child_of(joint: ET.Element) -> str:
        child = joint.find("child")
        return "" if child is None else child.get("link", "")

    def parent_of(joint: ET.Element) -> str:
        parent = joint.find("parent")
        return "" if parent is None else parent.get("link", "")

    jaws = []
    for name in JAW_JOINTS:
        joint = joints.get(name)
        if joint is None or joint.get("type") != "revolute":
            raise AssetError(
                f"{where}: the gripper needs a revolute joint {name!r}; joints are: {', '.join(sorted(j for j in joints if j))}"
            )
        limit = joint.find("limit")
        if limit is None:
            raise AssetError(f"{where}: joint {name!r} has no <limit>")
        (lower,) = _floats(limit.get("lower"), 1, f"{where} joint {name} lower")
        (upper,) = _floats(limit.get("upper"), 1, f"{where} joint {name} upper")
        (effort,) = _floats(limit.get("effort"), 1, f"{where} joint {name} effort")
        if effort <= 0.0 or lower >= upper:
            raise AssetError(f"{where}: joint {name!r} needs effort > 0 and lower < upper")
        axis_element = joint.find("axis")
        axis = _floats("1 0 0" if axis_element is None else axis_element.get("xyz"), 3, f"{where} joint {name} axis")
        if sorted(abs(a) for a in axis) != [0.0, 0.0, 1.0]:
            raise AssetError(f"{where}: joint {name!r} must turn about a coordinate axis of its link, got axis {axis}")
        link = links.get(child_of(joint))
        if link is None:
            raise AssetError(f"{where}: joint {name!r} has no child link")
        inertial = link.find("inertial")
        mass_element = None if inertial is None else inertial.find("mass")
        inertia_element = None if inertial is None else inertial.find("inertia")
        if inertial is None or mass_element is None or inertia_element is None:
            raise AssetError(f"{where}: link {link.get('name')!r} needs <inertial> with <mass> and <inertia>")
        (mass,) = _floats(mass_element.get("value"), 1, f"{where} link {link.get('name')} mass")
        inertia = tuple(_floats(inertia_element.get(k), 1, f"{where} link {link.get('name')} {k}")[0] for k in ("ixx", "iyy", "izz"))
        com = tuple(_origin(inertial, where)[:3, 3].tolist())
        shapes = _link_shapes(link, f"{where} link {link.get('name')}")
        if not shapes:
            raise AssetError(f"{where}: jaw link {link.get('name')!r} has no collision geometry")
        jaws.append(
            JawModel(
                joint=name, link=link.get("name", ""), T_clevis_joint=_origin(joint, where), axis=axis, axis_index=[abs(a) for a in axis].index(1.0),  # type: ignore[arg-type]
                lower=lower, upper=upper,
                grip_torque=effort, mass=mass, com=com, inertia=inertia, shapes=shapes,  # type: ignore[arg-type]
            )
        )  # fmt: skip
    clevis = parent_of(joints[JAW_JOINTS[0]])
    if parent_of(joints[JAW_JOINTS[1]]) != clevis or clevis not in links:
        raise AssetError(f"{where}: both jaw joints must hang from the same link")
    tcp_joint = next((j for j in joints.values() if child_of(j) == tcp_frame), None)
    if tcp_joint is None or tcp_joint.get("type") != "fixed" or parent_of(tcp_joint) != clevis:
        raise AssetError(f"{where}: the TCP frame {tcp_frame!r} must be fixed to the jaws' link {clevis!r}")
    clevis_shapes = _link_shapes(links[clevis], f"{where} link {clevis}")
    if not clevis_shapes:  # PyBullet does not drive the joints of a body whose base has no shape
        raise AssetError(f"{where}: the jaws' link {clevis!r} needs collision geometry")
    return InstrumentModel(
        clevis_link=clevis,
        clevis_shapes=clevis_shapes,
        jaws=(jaws[0], jaws[1]),
        T_clevis_tcp=_origin(tcp_joint, where),
    )


# ---------------------------------------------------------------------------------- the twin
def torus_inertia(mass: float, major_radius: float, tube_radius: float) -> tuple[float, float, float]:
    """Principal moments [kg m^2] of a solid torus about its centre, axis along z."""
    R2, r2 = major_radius**2, tube_radius**2
    lateral = mass * (0.5 * R2 + 0.625 * r2)
    return (lateral, lateral, mass * (R2 + 0.75 * r2))


class _Hold:
    """The constraint that carries a grasped ring, where it keeps it, and the most it carries."""

    def __init__(self, constraint: int, T_clevis_ring: np.ndarray, force_limit: float) -> None:
        self.anchor(constraint, T_clevis_ring)
        self.force_limit = force_limit  # [N] the grasp's sliding capacity mu N, the constraint's largest force
        # Wrench the ring exerts on the instrument through the hold, last step: force [N] in world
        # axes, moment [N m] about the TCP in clevis axes (PyBullet's convention for the parent).
        self.reaction: tuple[float, ...] = (0.0,) * 6

    def anchor(self, constraint: int, T_clevis_ring: np.ndarray) -> None:
        """The constraint now keeps the ring at T_clevis_ring."""
        self.constraint = constraint
        self.T_clevis_ring = T_clevis_ring.copy()


class _RingState:
    """Per-ring bookkeeping of the grasp logic."""

    def __init__(self, ring: Ring, body: int) -> None:
        self.ring = ring
        self.body = body
        self.reach = ring.major_radius + ring.tube_radius  # [m] from its centre to its outer edge
        self.jaw_forces = (0.0, 0.0)  # normal force of the upper and lower jaw on the ring [N]
        self.hold: _Hold | None = None
        self.armed = True  # a new grasp may start (after a break the jaws must let go first)
        self.clearing = False  # a hold has ended; the jaws' contacts with the ring wait until they are apart
        self.grasp_count = 0
        self.released = False  # the ring has left a grasp since the last reset


class ObjectTwin:
    """The object-centric twin: a PyBullet world of the scene with the instrument's jaws in it."""

    def __init__(
        self,
        scene: Scene,
        settings: OdtSettings | None = None,
        T_world_rings: Mapping[str, np.ndarray] | None = None,
    ) -> None:
        self.scene = scene
        self.settings = settings or OdtSettings()
        self.instrument = read_instrument(scene.robot.urdf_path, scene.robot.tcp_frame)
        self._T_tcp_clevis = np.linalg.inv(self.instrument.T_clevis_tcp)
        self._p_clevis_tcp = self.instrument.T_clevis_tcp[:3, 3].copy()
        self._p_clevis_tcp_floats = tuple(self._p_clevis_tcp.tolist())
        self._jaw_reach = self.instrument.jaw_reach
        self._inv_dt = 1.0 / self.settings.dt
        self._gravity_dt = self.settings.gravity * self.settings.dt  # [m/s] gravity's pull on the clevis in one step
        self._max_speed2 = self.settings.max_speed**2
        self._max_spin2 = self.settings.max_angular_speed**2
        self._client = _connect()
        self._api = _Api(self._client)
        reserved = {INSTRUMENT, PAD, TABLE} & ({p.name for p in scene.pins} | {r.name for r in scene.rings})
        if reserved:
            raise AssetError(f"{scene.source.name}: object names {sorted(reserved)} are reserved by the twin")
        self.reset(T_world_rings)

    # ------------------------------------------------------------------ building the world
    def reset(
        self,
        T_world_rings: Mapping[str, np.ndarray] | None = None,
        T_world_tcp: np.ndarray | None = None,
        gripper_angle: float | None = None,
    ) -> None:
        """Rebuild the world: rings at T_world_rings (default: the scene), instrument at T_world_tcp.

        The instrument defaults to the scene's start pose and gripper angle. Raises
        SceneOverlapError when objects intersect or a ring is not above the pad.
        """
        scene, settings = self.scene, self.settings
        poses = dict(T_world_rings or {})
        for name in poses:
            scene.ring(name)
        for name, T in poses.items():
            self._check_pose(name, T)
        c = self._client
        c.resetSimulation()
        c.setGravity(0.0, 0.0, -settings.gravity)
        c.setPhysicsEngineParameter(
            fixedTimeStep=settings.dt,
            numSubSteps=0,
            numSolverIterations=settings.solver_iterations,
            deterministicOverlappingPairs=1,
        )
        self.time = 0.0
        self._tick = 0
        self.events: list[OdtEvent] = []
        self._invalid: str | None = None
        self._contacts_tick = -1
        self._contacts: tuple[tuple, ...] = ()
        # What was read from the physics since it last changed (see _forget): PyBullet's base poses by
        # body, poses and wrenches by name, the instrument's contacts with a free ring by its body.
        self._base_poses: dict[int, tuple[tuple[float, ...], tuple[float, ...]]] = {}
        self._poses: dict[str, np.ndarray] = {}
        self._wrenches: dict[tuple[str, str], np.ndarray] = {}
        self._ring_contacts: dict[int, tuple[tuple, ...]] = {}

        pad = scene.pad
        half = [0.5 * s for s in pad.size]
        pad_shape = self._with_margin(c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half))
        self._pad = self._static_body(pad_shape, pad.center, pad.friction)
        if pad.contact_stiffness is not None and pad.contact_damping is not None:
            c.changeDynamics(self._pad, -1, contactStiffness=pad.contact_stiffness, contactDamping=pad.contact_damping)
        self._T_world_pad = homogeneous(np.eye(3), (pad.center[0], pad.center[1], pad.top_z))
        self._pad_box = (pad.center[0], pad.center[1], 0.5 * pad.size[0], 0.5 * pad.size[1])  # centre, half size [m]
        self._jaws_below_z = pad.top_z + self._jaw_reach  # [m] the clevis lower than this: the jaws reach below the top
        self._pins: dict[str, int] = {}
        self._T_world_pins: dict[str, np.ndarray] = {}
        for pin in scene.pins:
            shape = self._with_margin(c.createCollisionShape(pybullet.GEOM_CYLINDER, radius=pin.radius, height=pin.height))
            center = (pin.base[0], pin.base[1], pin.base[2] + 0.5 * pin.height)
            self._pins[pin.name] = self._static_body(shape, center, pad.friction)
            self._T_world_pins[pin.name] = homogeneous(np.eye(3), pin.base)
        self._rings: dict[str, _RingState] = {}
        for ring in scene.rings:
            T = poses.get(ring.name, homogeneous(np.eye(3), ring.center))
            self._rings[ring.name] = _RingState(ring, self._ring_body(ring, T))
        self._build_instrument()
        self._table: int | None = None  # built once something comes over the pad's edge (see _bring_table)
        self._table_waiting = scene.table is not None
        self._body_names = {self._pad: PAD, self._instrument: INSTRUMENT}
        self._body_names.update({body: name for name, body in self._pins.items()})
        self._body_names.update({state.body: name for name, state in self._rings.items()})
        T_tcp = scene.start.T_world_tcp if T_world_tcp is None else np.asarray(T_world_tcp, dtype=float)
        angle = scene.start.gripper_angle if gripper_angle is None else float(gripper_angle)
        self.place_instrument(T_tcp, angle)
        self._check_overlaps()

    def _check_pose(self, name: str, T: np.ndarray) -> None:
        T = np.asarray(T, dtype=float)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise InvalidCommandError(f"ring {name!r}: the start pose must be a finite 4x4 transform, got {T!r}")
        R = T[:3, :3]
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0.0 or not np.allclose(T[3], (0, 0, 0, 1)):
            raise InvalidCommandError(f"ring {name!r}: the start pose's rotation is not a rotation matrix")

    def _static_body(self, shape: int, position: tuple[float, ...], friction: float) -> int:
        c = self._client
        body = c.createMultiBody(0.0, shape, basePosition=list(position))
        c.changeDynamics(body, -1, lateralFriction=friction, restitution=0.0)
        return body

    def _with_margin(self, shape: int) -> int:
        """Give a collision shape (and the children of a compound) the settings' collision margin.

        PyBullet 3.2.7 sets margins only through a body's base (for a link it changes the base), so
        the shape is lent to a temporary body for the call; the shape outlives the body.
        """
        c = self._client
        body = c.createMultiBody(0.0, shape)
        c.changeDynamics(body, -1, collisionMargin=self.settings.collision_margin)
        c.removeBody(body)
        return shape

    def _ring_body(self, ring: Ring, T_world_ring: np.ndarray) -> int:
        """A torus as capsules along a regular polygon whose mean radius is the major radius."""
        c, n = self._client, self.settings.ring_segments
        half_angle = math.pi / n
        vertex_radius = 2.0 * ring.major_radius / (1.0 + math.cos(half_angle))
        mid_radius = vertex_radius * math.cos(half_angle)
        positions, orientations = [], []
        for i in range(n):
            angle = 2.0 * math.pi * (i + 0.5) / n
            positions.append([mid_radius * math.cos(angle), mid_radius * math.sin(angle), 0.0])
            # capsule axis (its z) along the tangent of the polygon at this segment
            orientations.append(_to_bullet(homogeneous(rpy_to_matrix((0.5 * math.pi, 0.0, angle)), (0.0, 0.0, 0.0)))[1])
        shape = c.createCollisionShapeArray(
            [pybullet.GEOM_CAPSULE] * n,
            radii=[ring.tube_radius] * n,
            lengths=[2.0 * vertex_radius * math.sin(half_angle)] * n,
            collisionFramePositions=positions,
            collisionFrameOrientations=orientations,
        )
        position, orientation = _to_bullet(T_world_ring)
        body = c.createMultiBody(ring.mass, shape, basePosition=position, baseOrientation=orientation)
        c.changeDynamics(
            body, -1,
            localInertiaDiagonal=torus_inertia(ring.mass, ring.major_radius, ring.tube_radius),
            lateralFriction=ring.friction, restitution=0.0, rollingFriction=0.0, spinningFriction=0.0,
            linearDamping=0.0, angularDamping=0.0, activationState=pybullet.ACTIVATION_STATE_DISABLE_SLEEPING,
        )  # fmt: skip
        return body

    def _shape_array(self, shapes: tuple[CollisionShape, ...]) -> int:
        kinds = {"box": pybullet.GEOM_BOX, "cylinder": pybullet.GEOM_CYLINDER, "sphere": pybullet.GEOM_SPHERE}
        placements = [_to_bullet(s.T_link_shape) for s in shapes]
        return self._with_margin(
            self._client.createCollisionShapeArray(
                [kinds[s.kind] for s in shapes],
                radii=[s.radius for s in shapes],
                halfExtents=[list(s.half_extents) for s in shapes],
                lengths=[s.length for s in shapes],
                collisionFramePositions=[p for p, _ in placements],
                collisionFrameOrientations=[q for _, q in placements],
            )
        )

    def _build_instrument(self) -> None:
        c, settings, model = self._client, self.settings, self.instrument
        jaws = model.jaws
        joints = [_to_bullet(jaw.T_clevis_joint) for jaw in jaws]
        body = c.createMultiBody(
            baseMass=settings.instrument_mass,
            baseCollisionShapeIndex=self._shape_array(model.clevis_shapes),
            basePosition=[0.0, 0.0, 0.0],
            linkMasses=[jaw.mass for jaw in jaws],
            linkCollisionShapeIndices=[self._shape_array(jaw.shapes) for jaw in jaws],
            linkVisualShapeIndices=[-1, -1],
            linkPositions=[p for p, _ in joints],
            linkOrientations=[q for _, q in joints],
            linkInertialFramePositions=[list(jaw.com) for jaw in jaws],
            linkInertialFrameOrientations=[bullet_quaternion(np.eye(3))] * 2,
            linkParentIndices=[0, 0],
            linkJointTypes=[pybullet.JOINT_REVOLUTE] * 2,
            linkJointAxis=[list(jaw.axis) for jaw in jaws],
        )
        c.changeDynamics(body, -1, localInertiaDiagonal=[settings.instrument_inertia] * 3, linearDamping=0.0, angularDamping=0.0)
        axis_inertia = []
        for link, jaw in enumerate(jaws):
            inertia = list(jaw.inertia)
            inertia[jaw.axis_index] += settings.jaw_drive_inertia
            c.changeDynamics(
                body, link, localInertiaDiagonal=inertia, lateralFriction=self.scene.instrument.jaw_friction,
                restitution=0.0, jointLowerLimit=jaw.lower, jointUpperLimit=jaw.upper,
            )  # fmt: skip
            offset = np.asarray(jaw.com)
            axis_inertia.append(inertia[jaw.axis_index] + jaw.mass * float(offset.dot(offset) - offset[jaw.axis_index] ** 2))
        self._instrument = body
        self._jaw_links = (0, 1)
        c.setJointMotorControlArray(body, self._jaw_links, pybullet.VELOCITY_CONTROL, forces=(0.0, 0.0))  # torque control only
        self._grip_torques = tuple(jaw.grip_torque for jaw in jaws)
        self._jaw_limits = tuple((jaw.lower, jaw.upper) for jaw in jaws)
        # Servo of the two jaw modes, opening o = q_u - q_l and centre s = (q_u + q_l) / 2, whose
        # inertias are I / 2 and 2 I: critically damped at the bandwidth, torques limited per jaw.
        omega = 2.0 * math.pi * settings.jaw_bandwidth
        jaw_inertia = 0.5 * (axis_inertia[0] + axis_inertia[1])
        self._servo = (0.5 * jaw_inertia * omega**2, jaw_inertia * omega, 2.0 * jaw_inertia * omega**2, 4.0 * jaw_inertia * omega)

    def _near_pad_edge(self, x: float, y: float, reach: float) -> bool:
        """Whether a point [m] (world x, y) is within `reach` of the pad's edge or beyond it."""
        cx, cy, half_x, half_y = self._pad_box
        return abs(x - cx) > half_x - reach or abs(y - cy) > half_y - reach

    def _bring_table(self) -> None:
        """Put the scene's table under the pad, once a ring or the jaws come over the pad's edge.

        Bullet pairs every two bodies less than its contact-breaking distance (2 cm) apart, and the
        table's pair with a ring lying on the pad (2 cm above the table) reorders the solver's contact
        rows, which turns knife-edge outcomes (a ring squeezed out of a one-jaw press, a slipping
        hold) although the table carries nothing. Until a ring or the instrument can reach it, the
        table is left out of the physics, so the world on the pad is the same with or without it.
        """
        c, pad, table = self._client, self.scene.pad, self.scene.table
        assert table is not None
        shape = self._with_margin(c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[0.5 * v for v in table.size]))
        center = (pad.center[0], pad.center[1], pad.center[2] - 0.5 * pad.size[2] - 0.5 * table.size[2])
        self._table = self._static_body(shape, center, table.friction)
        self._table_waiting = False

    def _check_overlaps(self) -> None:
        """Objects must not intersect at the start (pins stand on the pad); rings must be above the pad."""
        pad = self.scene.pad
        for name, state in self._rings.items():
            x, y = self._client.getBasePositionAndOrientation(state.body)[0][:2]
            if abs(x - pad.center[0]) > 0.5 * pad.size[0] or abs(y - pad.center[1]) > 0.5 * pad.size[1]:
                raise SceneOverlapError(f"{self.scene.source.name}: ring {name!r} at ({x:.4f}, {y:.4f}) is not above the pad")
        order = {"ring": 0, "instrument": 1, "pin": 2, "pad": 3}  # name the movable object first
        bodies = sorted(self._body_names.items(), key=lambda item: (order[self._kind(item[1])], item[0]))
        for i, (body_a, name_a) in enumerate(bodies):
            for body_b, name_b in bodies[i + 1 :]:
                kinds = {self._kind(name_a), self._kind(name_b)}
                if kinds == {"pad", "pin"}:
                    continue
                points = self._client.getClosestPoints(body_a, body_b, 0.0)
                depth = -min((p[8] for p in points), default=0.0)
                if depth > self.settings.spawn_tolerance:
                    raise SceneOverlapError(
                        f"{self.scene.source.name}: {self._kind(name_a)} {name_a!r} intersects "
                        f"{self._kind(name_b)} {name_b!r} by {depth * 1e3:.2f} mm at the start; objects must not overlap"
                    )

    # ------------------------------------------------------------------ the tick
    def place_instrument(self, T_world_tcp: np.ndarray, gripper_angle: float) -> None:
        """Teleport the instrument (no motion seen by the physics) to a TCP pose with the jaws at an opening.

        A ring held by the jaws is let go first (a teleport is no motion the ring could follow).
        """
        self._check_command(T_world_tcp, gripper_angle)
        for name, state in self._rings.items():
            if state.hold is not None:
                self._end_hold(name, state, OdtEventKind.RELEASE, "the instrument was placed elsewhere")
        T = T_world_tcp @ self._T_tcp_clevis
        self._target, self._target_bullet = T, _to_bullet(T)
        self._start, self._start_bullet = self._target, self._target_bullet
        self._forget()
        angle = float(gripper_angle)
        self._gripper_command = self._gripper_previous = angle
        c = self._client
        c.resetBasePositionAndOrientation(self._instrument, *self._start_bullet)
        c.resetBaseVelocity(self._instrument, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        targets = self._jaw_targets(angle)
        for link, target in zip(self._jaw_links, targets, strict=True):
            c.resetJointState(self._instrument, link, target, 0.0)
        self._jaw_state = (targets[0], targets[1], 0.0, 0.0)
        self._opening = targets[0] - targets[1]
        self._held_opening: float | None = None

    def drive_jaws(self, T_world_tcp: np.ndarray, gripper_angle: float) -> None:
        """Command the instrument for the next step: TCP pose (4x4, world) and gripper opening [rad].

        The clevis reaches the pose at the end of the step; the jaws move toward the opening with a
        grip torque limited to the URDF effort, so they stop at what they close on. The opening is taken
        as given: the robot twin keeps it in the jaws' range (:class:`~twinscope.twin.rdt.RobotTwin`).
        """
        self._check_shape(T_world_tcp)
        if T_world_tcp.dtype != np.float64:
            T_world_tcp = T_world_tcp.astype(np.float64)
        T = np.empty((4, 4))
        finite, position, xyzw = command_pose(T_world_tcp, self._T_tcp_clevis, T)
        if not (finite and math.isfinite(gripper_angle)):
            raise InvalidCommandError(_NOT_FINITE)
        self._target, self._target_bullet = T, (position, xyzw)
        self._gripper_command = float(gripper_angle)

    @classmethod
    def _check_command(cls, T_world_tcp: np.ndarray, gripper_angle: float) -> None:
        cls._check_shape(T_world_tcp)
        if not (math.isfinite(T_world_tcp.sum()) and math.isfinite(gripper_angle)):
            raise InvalidCommandError(_NOT_FINITE)

    @staticmethod
    def _check_shape(T_world_tcp: np.ndarray) -> None:
        if not isinstance(T_world_tcp, np.ndarray) or T_world_tcp.shape != (4, 4):
            raise InvalidCommandError(f"instrument: the TCP pose must be a 4x4 array, got {getattr(T_world_tcp, 'shape', T_world_tcp)!r}")

    def _jaw_targets(self, angle: float) -> tuple[float, float]:
        """Joint positions of the upper and lower jaw [rad] for an opening, each within its joint limits."""
        (low_u, high_u), (low_l, high_l) = self._jaw_limits
        return clamp(0.5 * angle, low_u, high_u), clamp(-0.5 * angle, low_l, high_l)

    def step(self) -> None:
        """Advance the physics by one step dt and update grasps, releases and the blow-up check."""
        if self._invalid is not None:
            raise PhysicsBlowupError(f"the object twin is invalid since t = {self.time:.3f} s: {self._invalid}")
        api, instrument = self._api, self._instrument
        T0, T1 = self._start, self._target
        velocity, spin = clevis_twist(T0, T1, self._inv_dt, self._gravity_dt)  # gravity acts on the clevis during the step
        for state in self._rings.values():
            if state.hold is not None:
                self._carry(state)
        api.reset_base(instrument, *self._start_bullet)
        api.reset_velocity(instrument, velocity, spin)
        angle = self._gripper_command
        held = self._held_opening
        if held is not None:
            if angle >= held and not any(s.hold is not None for s in self._rings.values()):
                self._held_opening = None  # opened past where they held the ring
            else:
                angle = max(angle, held)  # the jaws stay where they closed on the ring
        rate = (angle - self._gripper_previous) * self._inv_dt
        q_u, q_l, w_u, w_l = self._jaw_state
        k_open, d_open, k_center, d_center = self._servo
        opening = k_open * (angle - q_u + q_l) + d_open * (rate - w_u + w_l)
        center = -k_center * 0.5 * (q_u + q_l) - d_center * 0.5 * (w_u + w_l)
        limit_u, limit_l = self._grip_torques
        torques = (clamp(0.5 * center + opening, -limit_u, limit_u), clamp(0.5 * center - opening, -limit_l, limit_l))
        api.motors(instrument, self._jaw_links, pybullet.TORQUE_CONTROL, forces=torques)
        api.step()
        self._start, self._start_bullet = T1, self._target_bullet
        if self._table_waiting:
            x, y, z = self._start_bullet[0]
            if z < self._jaws_below_z and self._near_pad_edge(x, y, self._jaw_reach):
                self._bring_table()  # the jaws are low enough to reach under the pad's top, at its edge
        self._gripper_previous = angle
        self._tick += 1
        self.time = self._tick * self.settings.dt
        self._forget()
        upper, lower = api.joint_states(instrument, self._jaw_links)
        self._jaw_state = (upper[0], lower[0], upper[1], lower[1])
        self._opening = opening = upper[0] - lower[0]
        closing = self._gripper_command < opening - self.settings.squeeze_margin
        for name, state in self._rings.items():
            self._update_ring(name, state, closing)
            if self._invalid is not None:
                return

    def _carry(self, state: _RingState) -> None:
        """Move a held ring with the jaws as the step puts them back on their command.

        Each step starts the clevis at its commanded pose; pressed onto the pad or a pin it ended the
        last one short of it, and a held ring moved by the constraint alone would lag that reset, the
        lag read as a slip in the grasp. A clevis that ended within CARRY_SLACK of its command needs none.
        """
        position, xyzw = clevis = self._base_pose(self._instrument)
        (x, y, z), q = self._start_bullet
        dx, dy, dz = position[0] - x, position[1] - y, position[2] - z
        dot = abs(xyzw[0] * q[0] + xyzw[1] * q[1] + xyzw[2] * q[2] + xyzw[3] * q[3])
        if dx * dx + dy * dy + dz * dz <= CARRY_SLACK * CARRY_SLACK and dot >= _CARRY_DOT:
            return
        self._api.reset_base(state.body, *carried_pose(self._start, *clevis, *self._base_pose(state.body)))

    def _forget(self) -> None:
        """Drop what was read from the physics since it last changed."""
        self._base_poses.clear()
        self._poses.clear()
        self._wrenches.clear()
        self._ring_contacts.clear()

    def _update_ring(self, name: str, state: _RingState, closing: bool) -> None:
        api, settings, body = self._api, self.settings, state.body
        position, orientation = pose = api.base_pose(body)
        self._base_poses[body] = pose
        (vx, vy, vz), (wx, wy, wz) = api.base_velocity(body)
        speed2 = vx * vx + vy * vy + vz * vz
        spin2 = wx * wx + wy * wy + wz * wz
        if not (speed2 <= self._max_speed2 and spin2 <= self._max_spin2 and math.isfinite(position[0] + position[1] + position[2])):
            self._invalid = (
                f"ring {name!r} moves at {math.sqrt(speed2):.3g} m/s and {math.sqrt(spin2):.3g} rad/s "
                f"(limits {settings.max_speed:g} m/s, {settings.max_angular_speed:g} rad/s)"
            )
            self.record_event(OdtEventKind.BLOWUP, name, self._invalid)
            return
        if self._table_waiting and self._near_pad_edge(position[0], position[1], state.reach):
            self._bring_table()
        hold = state.hold
        if hold is None and state.clearing:
            if self._client.getClosestPoints(self._instrument, body, settings.touch_distance):
                return
            self._set_jaw_contacts(body, enabled=True)
            state.clearing = False
        if hold is None:
            upper = lower = 0.0
            contacts = self._ring_contacts[body] = api.contacts(self._instrument, body)
            for point in contacts:
                if point[3] == 0:
                    upper += point[9]
                elif point[3] == 1:
                    lower += point[9]
            state.jaw_forces = (upper, lower)
            if state.armed and closing and min(upper, lower) >= settings.grasp_force:
                state.grasp_count += 1
                if state.grasp_count >= settings.grasp_ticks:
                    self._start_hold(name, state, position, orientation)
            else:
                state.grasp_count = 0
                if not state.armed and (not closing or max(upper, lower) < settings.touch_force):
                    state.armed = True
            return
        assert self._held_opening is not None
        if self._gripper_command > self._held_opening + settings.release_margin:
            self._end_hold(name, state, OdtEventKind.RELEASE, "the gripper opened")
            return
        hold.reaction = api.constraint_state(hold.constraint)
        # Against where the hold keeps the ring on the jaws as the physics has them (pressed onto the
        # pad or a pin, the instrument lags its command by what blocks it).
        T_world_clevis = _from_bullet(*self._base_pose(self._instrument))
        slip, turn = hold_slip(T_world_clevis, hold.T_clevis_ring, position, orientation)
        if slip <= settings.hold_max_slip and turn <= settings.hold_max_slip_angle:
            return
        # A load beyond the grip's friction (the hold gives at most mu N) moved the ring in the jaws:
        # pushed onto the pad or a pin it slides and turns between the jaw faces, pulled it slides out.
        # The grasp holds it where it went as long as its tube is still between the faces.
        if self._tube_between_jaws(state, T_world_clevis, position, orientation):
            self._reanchor(state, T_world_clevis, position, orientation)
            return
        reason = f"the ring slid out of the jaws (slipped {slip * 1e3:.2f} mm, turned {math.degrees(turn):.1f} deg)"
        self._end_hold(name, state, OdtEventKind.HOLD_BROKEN, reason)
        state.armed = False

    def _tube_between_jaws(
        self, state: _RingState, T_clevis: np.ndarray, position: tuple[float, ...], orientation: tuple[float, ...]
    ) -> bool:
        """Whether the ring's tube still passes between the jaw faces (within their width and length), the clevis at T_clevis (world)."""
        T_world_ring = _from_bullet(position, orientation)
        center, axis = T_world_ring[:3, 3], T_world_ring[:3, 2]
        tcp = T_clevis[:3, :3].dot(self._p_clevis_tcp) + T_clevis[:3, 3]
        radial = tcp - center
        radial -= radial.dot(axis) * axis
        length = float(np.linalg.norm(radial))
        if length < 1e-9:
            return False  # the TCP on the ring's axis: no tube at the jaws
        tube = center + state.ring.major_radius * radial / length  # the tube's centre line nearest the TCP
        p = T_clevis[:3, :3].T.dot(tube - T_clevis[:3, 3])
        instrument = self.instrument
        opening, hinge, along = instrument.clevis_axes
        if not (abs(p[hinge]) <= instrument.jaw_half_width and 0.0 <= p[along] <= instrument.jaw_reach):
            return False
        # across: within the gap the jaws hold open at that distance from the hinge, the tube's radius and
        # a jaw's thickness more
        gap = p[along] * math.tan(0.5 * (self._held_opening or 0.0))
        return abs(p[opening]) <= gap + state.ring.tube_radius + instrument.jaw_thickness

    def _hold_constraint(
        self, state: _RingState, T_world_clevis: np.ndarray, T_world_ring: np.ndarray, force_limit: float
    ) -> tuple[int, np.ndarray]:
        """A fixed constraint (pivot at the TCP) that keeps the ring where it is in the jaws, the clevis at
        T_world_clevis; and T_clevis_ring. It carries at most the grasp's sliding capacity: a larger load
        moves the ring in the jaws, as friction gives."""
        T_clevis_ring = np.linalg.solve(T_world_clevis, T_world_ring)
        T_ring_tcp = np.linalg.solve(T_clevis_ring, self.instrument.T_clevis_tcp)
        parent_position, parent_orientation = _to_bullet(self.instrument.T_clevis_tcp)
        child_position, child_orientation = _to_bullet(T_ring_tcp)
        constraint = self._client.createConstraint(
            self._instrument, -1, state.body, -1, pybullet.JOINT_FIXED, [0.0, 0.0, 0.0],
            parent_position, child_position, parent_orientation, child_orientation,
        )  # fmt: skip
        self._client.changeConstraint(constraint, maxForce=force_limit)
        return constraint, T_clevis_ring

    def _reanchor(self, state: _RingState, T_world_clevis: np.ndarray, position: tuple[float, ...], orientation: tuple[float, ...]) -> None:
        hold = state.hold
        assert hold is not None
        self._client.removeConstraint(hold.constraint)
        constraint, T_clevis_ring = self._hold_constraint(state, T_world_clevis, _from_bullet(position, orientation), hold.force_limit)
        hold.anchor(constraint, T_clevis_ring)

    def _start_hold(self, name: str, state: _RingState, position: tuple[float, ...], orientation: tuple[float, ...]) -> None:
        # Capacity of the grasp from the squeeze N = N_upper + N_lower (the engine's friction
        # coefficient is the product of the two bodies'): sliding mu N.
        mu = state.ring.friction * self.scene.instrument.jaw_friction
        force_limit = mu * self._full_grip(state.body)
        T_world_clevis = _from_bullet(*self._base_pose(self._instrument))
        constraint, T_clevis_ring = self._hold_constraint(state, T_world_clevis, _from_bullet(position, orientation), force_limit)
        state.hold = _Hold(constraint, T_clevis_ring, force_limit)
        # The hold now carries the ring and the jaws stay where they closed on it; their contacts with
        # the ring are switched off so that they do not fight the constraint (the squeeze is internal
        # to the grasp and would only show in the constraint's reaction as solver noise).
        self._held_opening = self._gripper_previous = self._opening
        self._set_jaw_contacts(state.body, enabled=False)
        state.grasp_count = 0
        upper, lower = state.jaw_forces
        self.record_event(OdtEventKind.GRASP, name, f"jaw normal forces {upper:.3g} N and {lower:.3g} N")

    def _full_grip(self, body: int) -> float:
        """Squeeze [N] of both jaws at their drives' grip torque, at where they touch the ring.

        The grasp forms when both jaws press with grasp_force; the drive, commanded closed, then
        tightens to its torque limit (the jaws' position servo alone would stop short of it).
        """
        T_world_clevis = self._start
        contacts = self._api.contacts(self._instrument, body)
        squeeze = 0.0
        for link, jaw in enumerate(self.instrument.jaws):
            hinge = T_world_clevis[:3, :3].dot(jaw.T_clevis_joint[:3, 3]) + T_world_clevis[:3, 3]
            axis = T_world_clevis[:3, :3].dot(jaw.T_clevis_joint[:3, :3].dot(jaw.axis))
            levers = []
            for point in contacts:
                if point[3] == link:
                    arm = np.asarray(point[5]) - hinge
                    levers.append(float(np.linalg.norm(arm - arm.dot(axis) * axis)))
            if levers:
                squeeze += jaw.grip_torque / max(float(np.mean(levers)), 1e-3)
        return squeeze

    def _end_hold(self, name: str, state: _RingState, kind: OdtEventKind, reason: str) -> None:
        assert state.hold is not None
        self._client.removeConstraint(state.hold.constraint)
        state.hold = None
        state.clearing = True
        state.jaw_forces = (0.0, 0.0)
        state.released = True
        where = self._pin_through(state)
        self.record_event(kind, name, f"{reason}; ring {'on pin ' + repr(where) if where else 'away from the pins'}")

    def _set_jaw_contacts(self, body: int, *, enabled: bool) -> None:
        for link in (-1, *self._jaw_links):
            self._client.setCollisionFilterPair(self._instrument, body, link, -1, int(enabled))

    def record_event(self, kind: OdtEventKind, obj: str, detail: str) -> None:
        """Append an event at the current simulated time."""
        self.events.append(OdtEvent(time=self.time, kind=kind, obj=obj, detail=detail))

    # ------------------------------------------------------------------ disturbances
    def apply_external_force(self, obj: str, force_world: np.ndarray, point_world: np.ndarray | None = None) -> None:
        """Push a ring with a force [N] (world axes) at a point (default its centre) during the next step."""
        state = self._ring_state(obj)
        force = np.asarray(force_world, dtype=float)
        if force.shape != (3,) or not np.isfinite(force).all():
            raise InvalidCommandError(f"ring {obj!r}: the external force must be 3 finite numbers [N], got {force_world!r}")
        point = self.pose(obj)[:3, 3] if point_world is None else np.asarray(point_world, dtype=float)
        self._client.applyExternalForce(state.body, -1, force.tolist(), point.tolist(), pybullet.WORLD_FRAME)

    # ------------------------------------------------------------------ queries
    @property
    def valid(self) -> bool:
        """False once a physics blow-up was detected; then every query raises PhysicsBlowupError."""
        return self._invalid is None

    @property
    def object_names(self) -> tuple[str, ...]:
        return (INSTRUMENT, PAD, *self._pins, *self._rings)

    @property
    def jaw_opening(self) -> float:
        """Actual opening angle between the jaws [rad] (the gripper command may be smaller: blocked)."""
        return self._opening

    def jaw_forces(self, ring: str) -> tuple[float, float]:
        """Normal force [N] of the upper and of the lower jaw on a ring, last step.

        While a hold carries the ring, the squeeze measured when the grasp formed (the jaws stay put).
        """
        self._require_valid()
        return self._ring_state(ring).jaw_forces

    def _require_valid(self) -> None:
        if self._invalid is not None:
            raise PhysicsBlowupError(f"the object twin is invalid since t = {self.time:.3f} s: {self._invalid}")

    def _kind(self, name: str) -> str:
        if name == INSTRUMENT:
            return "instrument"
        if name == PAD:
            return "pad"
        return "pin" if name in self._pins else "ring"

    def _body(self, name: str) -> int:
        if name == INSTRUMENT:
            return self._instrument
        if name == PAD:
            return self._pad
        if name in self._pins:
            return self._pins[name]
        if name in self._rings:
            return self._rings[name].body
        raise UnknownNameError("object", name, self.object_names)

    def _ring_state(self, name: str) -> _RingState:
        try:
            return self._rings[name]
        except KeyError:
            raise UnknownNameError("ring", name, list(self._rings)) from None

    def pose(self, name: str) -> np.ndarray:
        """4x4 pose in world of an object: the instrument's TCP, a ring's centre, a pin's base, the pad's top.

        Read-only: one array serves every reader until the next step.
        """
        if self._invalid is not None:
            self._require_valid()
        T = self._poses.get(name)
        if T is not None:
            return T
        if name == PAD:
            return self._T_world_pad.copy()
        if name in self._pins:
            return self._T_world_pins[name].copy()
        T = _from_bullet(*self._base_pose(self._body(name)))
        if name == INSTRUMENT:
            T = T.dot(self.instrument.T_clevis_tcp)
        T.flags.writeable = False  # shared by every reader until the next step
        self._poses[name] = T
        return T

    def _base_pose(self, body: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """PyBullet's (position, quaternion x y z w) of a body's base, read once after each step."""
        pose = self._base_poses.get(body)
        if pose is None:
            pose = self._base_poses[body] = self._api.base_pose(body)
        return pose

    def instrument_offset(self, T_world_tcp: np.ndarray) -> tuple[float, float]:
        """How far the physics' TCP is from a pose (4x4, world): position [m], orientation [rad].

        Compiled (:func:`twinscope.twin.odt_kernel.tcp_offset`): the twin checks its sync with this on every tick.
        """
        if self._invalid is not None:
            self._require_valid()
        position, xyzw = self._api.base_pose(self._instrument)
        return tcp_offset(position, xyzw, T_world_tcp, self.instrument.T_clevis_tcp)

    def jaw_poses(self) -> dict[str, np.ndarray]:
        """4x4 world poses of the jaw links (URDF link frames), as the physics has them."""
        self._require_valid()
        poses = {}
        for jaw, link in zip(self.instrument.jaws, self._jaw_links, strict=True):
            state = self._client.getLinkState(self._instrument, link, computeForwardKinematics=True)
            poses[jaw.link] = _from_bullet(state[4], state[5])
        return poses

    def clearance(self, a: str, b: str, max_distance: float = 0.01) -> float:
        """Signed distance [m] between two objects' surfaces (negative: penetration), capped at max_distance."""
        self._require_valid()
        points = self._client.getClosestPoints(self._body(a), self._body(b), max_distance)
        return min((p[8] for p in points), default=max_distance)

    def velocity(self, name: str) -> np.ndarray:
        """Twist [v; w] [m/s, rad/s] of a ring's centre, world axes."""
        self._require_valid()
        linear, angular = self._client.getBaseVelocity(self._ring_state(name).body)
        return np.array([*linear, *angular])

    def wrench(self, ref: str, tar: str) -> np.ndarray:
        """[f; m] that object `tar` exerts on object `ref` [N, N m]: world axes, moment about ref's point.

        Sums the normal and friction forces of every contact point between the two, and the
        reaction of the hold constraint when one is a ring grasped by the instrument. The
        instrument's point is the TCP as commanded (the RDT's).
        """
        if self._invalid is not None:
            self._require_valid()
        key = (ref, tar)
        cached = self._wrenches.get(key)
        if cached is None:
            cached = self._wrenches[key] = self._contact_wrench(ref, tar)
        return cached.copy()

    def _contact_wrench(self, ref: str, tar: str) -> np.ndarray:
        ref_body, tar_body = self._body(ref), self._body(tar)
        px, py, pz = self._reference_point(ref)
        fx = fy = fz = mx = my = mz = 0.0
        # Without a body filter PyBullet reports each contact in the order the solver used: the force
        # on body A is N n + f1 d1 + f2 d2 (with a filter, the friction directions are not re-signed).
        # The filtered list, shorter to fetch than all contacts, tells whether there are any.
        instrument = self._instrument
        ring_body = tar_body if ref_body == instrument else ref_body if tar_body == instrument else None
        pair = self._ring_contacts.get(ring_body) if ring_body is not None else None
        if pair is None:
            pair = self._api.contacts(ref_body, tar_body)
        for contact in self._all_contacts() if pair else ():
            if contact[1] == ref_body and contact[2] == tar_body:
                sign, (rx, ry, rz) = 1.0, contact[5]
            elif contact[1] == tar_body and contact[2] == ref_body:
                sign, (rx, ry, rz) = -1.0, contact[6]
            else:
                continue
            n, normal, f1, d1, f2, d2 = contact[7], contact[9], contact[10], contact[11], contact[12], contact[13]
            gx = sign * (normal * n[0] + f1 * d1[0] + f2 * d2[0])
            gy = sign * (normal * n[1] + f1 * d1[1] + f2 * d2[1])
            gz = sign * (normal * n[2] + f1 * d1[2] + f2 * d2[2])
            rx, ry, rz = rx - px, ry - py, rz - pz
            fx, fy, fz = fx + gx, fy + gy, fz + gz
            mx, my, mz = mx + ry * gz - rz * gy, my + rz * gx - rx * gz, mz + rx * gy - ry * gx
        if INSTRUMENT in (ref, tar):
            other = tar if ref == INSTRUMENT else ref
            hold = self._rings[other].hold if other in self._rings else None
            if hold is not None:
                # The reaction acts on the instrument at the TCP, its moment in clevis axes.
                sign = 1.0 if ref == INSTRUMENT else -1.0
                gx, gy, gz = (sign * v for v in hold.reaction[:3])
                hx, hy, hz = (sign * self._start[:3, :3].dot(hold.reaction[3:])).tolist()
                tx, ty, tz = self._reference_point(INSTRUMENT)
                rx, ry, rz = tx - px, ty - py, tz - pz
                fx, fy, fz = fx + gx, fy + gy, fz + gz
                mx, my, mz = mx + hx + ry * gz - rz * gy, my + hy + rz * gx - rx * gz, mz + hz + rx * gy - ry * gx
        return np.array([fx, fy, fz, mx, my, mz])

    def _reference_point(self, name: str) -> tuple[float, float, float]:
        """The point [m] a wrench on an object is taken about (see the module docstring)."""
        if name == INSTRUMENT:
            return transform_point(self._start, *self._p_clevis_tcp_floats)
        if name in self._rings:
            return self._base_pose(self._rings[name].body)[0]  # type: ignore[return-value]
        T = self._T_world_pad if name == PAD else self._T_world_pins[name]
        return tuple(T[:3, 3].tolist())

    def _all_contacts(self) -> tuple[tuple, ...]:
        if self._contacts_tick != self._tick:
            self._contacts = self._api.contacts()
            self._contacts_tick = self._tick
        return self._contacts

    def _normal_force(self, body_a: int, body_b: int) -> float:
        return sum(p[9] for p in self._client.getContactPoints(body_a, body_b))

    def instrument_obstacle(self) -> str | None:
        """What keeps the instrument from its command: ``pad``, ``table`` (off the pad), a pin's name, or None."""
        self._require_valid()
        if self._touching(self._pad):
            return PAD
        if self._table is not None and self._touching(self._table):
            return TABLE
        return self._pin_touched()

    def _pin_touched(self) -> str | None:
        """The pin the instrument touches, or None."""
        return next((name for name, body in self._pins.items() if self._touching(body)), None)

    def _touching(self, body: int) -> bool:
        distance = self.settings.touch_distance
        return bool(self._client.getClosestPoints(self._instrument, body, distance))

    def _pin_through(self, state: _RingState) -> str | None:
        """The pin that passes through the ring's hole within its height, or None."""
        return pin_through(_from_bullet(*self._base_pose(state.body)), state.ring, self.scene.pins)

    def semantic(self, state: str, obj: str) -> bool | str | None:
        """A semantic state by name, derived from the physics; see SEMANTIC_STATES for the object kind.

        ring_on_pad, ring_grasped, ring_dropped (lost from the jaws away from a pin),
        instrument_touching_pad -> bool; ring_on_pin, instrument_touching_pin -> the pin's name or None.
        A ring is on the pad when the pad carries it (contact force); the instrument, which moves
        kinematically and so feels no force while it rests pressed on something, touches by distance.
        """
        kind = SEMANTIC_STATES.get(state)
        if kind is None:
            raise UnknownNameError("semantic state", state, list(SEMANTIC_STATES))
        self._require_valid()
        touch = self.settings.touch_force
        if kind == "instrument":
            if obj != INSTRUMENT:
                raise UnknownNameError(f"object for {state}", obj, [INSTRUMENT])
            if state == "instrument_touching_pad":
                return self._touching(self._pad)
            return self._pin_touched()
        ring = self._ring_state(obj)
        if state == "ring_on_pad":
            return self._normal_force(ring.body, self._pad) >= touch
        if state == "ring_grasped":
            return ring.hold is not None
        if state == "ring_on_pin":
            return self._pin_through(ring)
        return ring.released and ring.hold is None and max(ring.jaw_forces) < touch and self._pin_through(ring) is None
