"""The digital twin: the robot twin (RDT) as master and the object twin (ODT) following it each tick.

One tick, ``DigitalTwin.step(T_world_tcp_command, gripper_angle)``:

1. the RDT tracks the command (trocar-constrained IK) and reports the TCP pose and gripper angle it
   reached;
2. the ODT's jaws are driven to that TCP pose and gripper angle, and the physics takes one step;
3. the consistency check: the ODT's TCP must sit at the RDT's TCP within the sync tolerance. Off
   by more while the jaws touch the pad, the table under it or a pin, the instrument is blocked by a rigid object the
   robot twin does not know (the operator pushes into it): an ``instrument_blocked`` event, and
   :attr:`DigitalTwin.blocked` is set. Off by more in free space is :class:`TwinSyncError`.

The context C of Algorithm 2 (paper 001, ``getContextInformation``) comes from
:meth:`DigitalTwin.context`: for a robot component as reference (``tcp``, ``wrist``, any frame of the
robot description) its pose and the gripper angle come from the RDT (``get_update_rdt``), the
target's pose and the interaction wrench from the ODT (``get_update_odt``); for an object as
reference (``ring``) all of it comes from the ODT.

Legend: ``T_a_b`` is the 4x4 pose of frame b in frame a. ``wrench_ref_tar`` is the ``[f; m]``
[N, N m] that the target exerts on the reference, world axes, moment about the reference's origin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np

from twinscope.twin.errors import AssetError, TwinscopeError, UnknownNameError
from twinscope.twin.odt import INSTRUMENT, ObjectTwin, OdtEvent, OdtEventKind, OdtSettings
from twinscope.twin.rdt import IkSettings, RdtState, RobotTwin
from twinscope.twin.scene import Scene


class TwinSyncError(TwinscopeError):
    """The object twin's jaws are not where the robot twin's TCP is."""


@dataclass(frozen=True, kw_only=True)
class SyncTolerance:
    """How far the ODT's TCP may be from the RDT's after a tick."""

    position: float = 1e-4  # [m]
    orientation: float = 2e-3  # [rad]

    def __post_init__(self) -> None:
        for name in ("position", "orientation"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise TwinscopeError(f"SyncTolerance.{name} must be a positive finite number, got {value!r}")


@dataclass(frozen=True, kw_only=True, eq=False)
class RdtUpdate:
    """getUpdateRDT(O_ref): what the robot twin knows of a robot component."""

    gripper_angle: float  # [rad]
    T_world_ref: np.ndarray


@dataclass(frozen=True, kw_only=True, eq=False)
class OdtUpdate:
    """getUpdateODT(O_ref, O_tar): poses and interaction wrench from the object twin."""

    T_world_ref: np.ndarray
    T_world_tar: np.ndarray
    wrench_ref_tar: np.ndarray  # [f; m] the target exerts on the reference [N, N m], world axes


class Context(NamedTuple):
    """The context C of Algorithm 2 for one reference and target, at one tick.

    Distances are target minus reference origin, world axes [m]; force and torque are the norms of
    the wrench's two halves [N, N m]; gripper is the RDT's gripper angle [rad]. The net wrench of a
    ring squeezed between the jaws is only its weight (the two jaws' pushes cancel), so the grip is
    reported apart as squeeze: the weaker jaw's normal force [N].
    """

    reference: str
    target: str
    T_world_ref: np.ndarray
    T_world_tar: np.ndarray
    wrench_ref_tar: np.ndarray
    gripper: float
    d: float
    dxy: float
    dx: float
    dy: float
    dz: float
    force: float
    torque: float
    squeeze: float  # [N] the weaker jaw's normal force on the target ring; 0 unless ref is the instrument


class ObjectModel(Protocol):
    """Where someone's model of the objects has them, apart from where the object twin simulates them."""

    def position(self, name: str, time_s: float, p_world: np.ndarray, held: bool, p_world_tcp: np.ndarray) -> np.ndarray | None:
        """Object `name`'s position (3,) [m, world] in the model at time_s [s]; p_world: where the object
        twin has it, held: in the jaws, p_world_tcp: the TCP's position. None: where it is simulated."""
        ...


class DigitalTwin:
    """One robot twin and one object twin, synchronised tick by tick (the RDT is the master)."""

    def __init__(
        self,
        scene: Scene,
        *,
        ik_settings: IkSettings | None = None,
        odt_settings: OdtSettings | None = None,
        sync_tolerance: SyncTolerance | None = None,
        T_world_rings: dict[str, np.ndarray] | None = None,
    ) -> None:
        self.scene = scene
        self.robot = RobotTwin(scene, ik_settings)
        self.objects = ObjectTwin(scene, odt_settings, T_world_rings)
        if abs(self.robot.settings.dt - self.objects.settings.dt) > 1e-12:
            raise TwinscopeError(
                f"the robot twin ticks at dt = {self.robot.settings.dt} s but the object twin at {self.objects.settings.dt} s"
            )
        self.sync_tolerance = sync_tolerance or SyncTolerance()
        self._frames = {str(frame.name) for frame in self.robot.model.frames}
        self._rings = {ring.name for ring in scene.rings}
        self._objects = frozenset(self.objects.object_names)  # the scene's: the same after every reset
        clash = sorted(self._frames & self._objects)
        if clash:
            raise AssetError(f"{scene.source.name}: names {clash} are both robot frames and scene objects")
        self.state = self.robot.reset()
        self.objects.place_instrument(self.state.T_world_tcp, self.state.gripper_angle)
        self.blocked = False  # the pad or a pin keeps the ODT's jaws from the RDT's TCP
        self._model: ObjectModel | None = None  # see reset()

    def reset(
        self,
        T_world_tcp: np.ndarray | None = None,
        gripper_angle: float | None = None,
        T_world_rings: dict[str, np.ndarray] | None = None,
        model: ObjectModel | None = None,
    ) -> RdtState:
        """Robot at a TCP pose (default: the scene's start), objects rebuilt (rings at T_world_rings).

        model: where the context reports objects (targets, and references that are objects) other
        than where the object twin simulates them. A replay gives SCOPE the real SCOPE's model of
        the pad while the physics has the pad where it stood.
        """
        self.state = self.robot.reset(T_world_tcp, gripper_angle)
        self.objects.reset(T_world_rings, self.state.T_world_tcp, self.state.gripper_angle)
        self.blocked = False
        self._model = model
        return self.state

    def step(self, T_world_tcp_command: np.ndarray, gripper_angle: float) -> RdtState:
        """One tick: RDT IK, ODT jaws to the RDT's TCP, physics step, consistency check."""
        state = self.robot.step(T_world_tcp_command, gripper_angle)
        self.state = state
        self.objects.drive_jaws(state.T_world_tcp, state.gripper_angle)
        self.objects.step()
        if self.objects.valid:
            self.check_sync()
        return state

    def check_sync(self) -> tuple[float, float]:
        """Position [m] and orientation [rad] error of the ODT's TCP against the RDT's (see the module doc)."""
        objects = self.objects
        position, orientation = objects.instrument_offset(self.state.T_world_tcp)
        tolerance = self.sync_tolerance
        if position <= tolerance.position and orientation <= tolerance.orientation:
            self.blocked = False
            return position, orientation
        obstacle = objects.instrument_obstacle()
        if obstacle is not None:
            if not self.blocked:
                detail = f"the jaws are held {position * 1e3:.3f} mm from the robot's TCP by {obstacle!r}"
                objects.record_event(OdtEventKind.INSTRUMENT_BLOCKED, INSTRUMENT, detail)
            self.blocked = True
            return position, orientation
        raise TwinSyncError(
            f"at t = {objects.time:.3f} s the object twin's TCP is {position * 1e3:.3f} mm and "
            f"{math.degrees(orientation):.3f} deg from the robot twin's in free space (tolerance "
            f"{tolerance.position * 1e3:g} mm, {math.degrees(tolerance.orientation):g} deg)"
        )

    # ------------------------------------------------------------------ Algorithm 2
    def is_robot_component(self, name: str) -> bool:
        return name in self._frames

    def _check_name(self, name: str) -> None:
        if name not in self._frames and name not in self.objects.object_names:
            valid = [*self.objects.object_names, *sorted(self._frames)]
            raise UnknownNameError("robot component or object", name, valid)

    def get_update_rdt(self, ref: str) -> RdtUpdate:
        """Gripper angle and pose of a robot component (a frame of the robot description)."""
        return RdtUpdate(gripper_angle=self.state.gripper_angle, T_world_ref=self.robot.frame_pose(ref))

    def get_update_odt(self, ref: str, tar: str) -> OdtUpdate:
        """Poses of reference and target and the wrench the target exerts on the reference.

        A robot component as reference stands for the instrument in the ODT: its pose is the RDT's
        and the wrench is moved to its origin.
        """
        return self._odt_update(ref, tar, self.robot.frame_pose(ref) if self.is_robot_component(ref) else None)

    def _odt_update(self, ref: str, tar: str, T_world_robot_ref: np.ndarray | None) -> OdtUpdate:
        self._check_name(ref)
        self._check_name(tar)
        if self.is_robot_component(tar):
            raise UnknownNameError("target object", tar, list(self.objects.object_names))
        T_world_tar = self.objects.pose(tar)
        if T_world_robot_ref is None:
            return OdtUpdate(T_world_ref=self.objects.pose(ref), T_world_tar=T_world_tar, wrench_ref_tar=self.objects.wrench(ref, tar))
        wrench = self._instrument_wrench_about(tar, T_world_robot_ref)
        return OdtUpdate(T_world_ref=T_world_robot_ref, T_world_tar=T_world_tar, wrench_ref_tar=wrench)

    def _instrument_wrench_about(self, tar: str, T_world_ref: np.ndarray) -> np.ndarray:
        """What tar exerts on the instrument, the moment about a robot component's origin (pose T_world_ref).

        The ODT takes the instrument's wrench about the TCP the RDT reached; moved to the
        reference's origin: m_ref = m_tcp + (p_tcp - p_ref) x f.
        """
        wrench = self.objects.wrench(INSTRUMENT, tar)
        (_, _, _, tx), (_, _, _, ty), (_, _, _, tz), _ = self.state.T_world_tcp.tolist()
        (_, _, _, px), (_, _, _, py), (_, _, _, pz), _ = T_world_ref.tolist()
        rx, ry, rz = tx - px, ty - py, tz - pz
        fx, fy, fz, mx, my, mz = wrench.tolist()
        wrench[3], wrench[4], wrench[5] = mx + (ry * fz - rz * fy), my + (rz * fx - rx * fz), mz + (rx * fy - ry * fx)
        return wrench

    def context(self, reference: str, target: str) -> Context:
        """getContextInformation(O_ref, O_tar), Algorithm 2 of paper 001.

        What :meth:`get_update_rdt` and :meth:`get_update_odt` report, read without building them
        (SCOPE asks for the context every few ticks).
        """
        robot = reference in self._frames
        if target not in self._objects or not (robot or reference in self._objects):
            self._check_name(reference)
            self._check_name(target)
            raise UnknownNameError("target object", target, list(self.objects.object_names))
        objects, state = self.objects, self.state
        T_world_tar = objects.pose(target)
        if self._model is not None:
            T_world_tar = self._modelled(target, T_world_tar)
        if robot:
            T_world_ref = self.robot.frame_pose(reference)
            wrench = self._instrument_wrench_about(target, T_world_ref)
            squeeze = min(objects.jaw_forces(target)) if target in self._rings else 0.0
        else:
            T_world_ref = objects.pose(reference)
            if self._model is not None:
                T_world_ref = self._modelled(reference, T_world_ref)
            wrench = objects.wrench(reference, target)
            squeeze = 0.0
        fx, fy, fz, mx, my, mz = wrench.tolist()
        (_, _, _, px), (_, _, _, py), (_, _, _, pz), _ = T_world_ref.tolist()
        (_, _, _, qx), (_, _, _, qy), (_, _, _, qz), _ = T_world_tar.tolist()
        dx, dy, dz = qx - px, qy - py, qz - pz
        return Context(
            reference, target, T_world_ref, T_world_tar, wrench, state.gripper_angle,
            math.sqrt(dx * dx + dy * dy + dz * dz), math.hypot(dx, dy), dx, dy, dz,
            math.sqrt(fx * fx + fy * fy + fz * fz), math.sqrt(mx * mx + my * my + mz * mz), squeeze,
        )  # fmt: skip

    def _modelled(self, name: str, T_world: np.ndarray) -> np.ndarray:
        """The pose the context reports for an object: the simulated one, moved to where the model has it (see :meth:`reset`)."""
        assert self._model is not None
        held = name in self._rings and bool(self.objects.semantic("ring_grasped", name))
        position = self._model.position(name, self.objects.time, T_world[:3, 3], held, self.state.T_world_tcp[:3, 3])
        if position is None:
            return T_world
        T_model = T_world.copy()
        T_model[:3, 3] = position
        return T_model

    def semantic(self, state: str, obj: str) -> bool | str | None:
        """A semantic state of an object (see :meth:`ObjectTwin.semantic`)."""
        return self.objects.semantic(state, obj)

    @property
    def time(self) -> float:
        """Simulated time since the last reset [s]."""
        return self.objects.time

    @property
    def valid(self) -> bool:
        """False after a physics blow-up: the trial is invalid."""
        return self.objects.valid

    @property
    def events(self) -> list[OdtEvent]:
        return self.objects.events
