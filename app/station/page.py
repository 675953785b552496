"""`twinscope serve`: the browser training station, a thin viser adapter over :mod:`twinscope.app.station.runner`.

What the page shows (paper 001, Figures 2 and 3): the arm and instrument (the URDF's visuals, posed
by forward kinematics of the robot twin's joints), the trocar point, the training pad with the
drawn path (if the scene has one), the pins (the current step's goal pin red) and every ring; the fixtures of the current SCT state only -- attractive
cylinders blue, repulsive boxes yellow and translucent, the path fixture green, the always-on
workspace limit red; arrows at the TCP for the fixture force as computed (orange) and for the ring's
contact force on the jaws (cyan), and 1.5 cm above it for the fixture force as rendered to the device
(magenta, in TCP terms: zero with assistance off); a fading
trace of the TCP. For a person: the transform gizmo (the hand on the handle), the device's actual
handle as a ghost, the felt force on it (red) and the device's workspace (a faint sphere).

Panels: the trial's settings (the scene: the shipped ones and the one given to ``serve``; the
benchmarks of its SCT set) and start / reset / abort; the SCT state with the visited states and
their times; live plots (fixture force, distance to the target) and the loop's rate; the results
of the last trial and, for a person, the workload rating (:mod:`twinscope.app.station.workload_form`,
on the session's scale: OWS or NASA-TLX); this session's trials and
the session report; replay of a stored trial (the station's, ``twinscope trial``'s, or a human log
replayed by ``twinscope replay``) with the fixtures that were active at each moment, on its scene.
A stored trial's series has only the pose of the ring of each moment's step (``ring_pose``); the
replay puts every other ring where the series last had it (a ring of an earlier step) or where it
was when its own step began (a later step's), and a ring no begun step moved at its scene position.

The camera: each tab chooses its view at the top of the panel, the endoscope's (the first) or a
free one, framed for its canvas left of the panel (:mod:`twinscope.app.station.views`); below the
status, the first-run guidance; while the simulation prepares, :func:`serve` shows a message
instead (:mod:`twinscope.app.station.firstrun`).

While a trial runs, an E-STOP button above the tabs and the Escape key (a viser command's hotkey)
stop it from any tab (:meth:`Station.estop`). Only the tab that started a person's trial drives,
pauses or aborts it; another tab's moves of the shared gizmo and hand controls are put back.
Off loopback, :func:`start_viser` refuses every HTTP request and websocket handshake without the
access token (:mod:`twinscope.app.station.access`).

Threads: viser's own; the UI thread (:meth:`StationUi.run`, 30 Hz: reads the newest snapshot, sends
only what changed, inside ``server.atomic()``); the station's event thread; viser's callback pool.
Callbacks only send requests to the station; the simulation never waits for any of them.

Legend: p_* positions [m], world frame; forces drawn at 4 cm per newton, at most 10 cm.
"""

from __future__ import annotations

import contextlib
import html
import inspect
import io
import math
import socket
import sys
import threading
import time
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pinocchio as pin
import trimesh
import viser

from twinscope.app import stops
from twinscope.app.analysis.report import build_report
from twinscope.app.devices.choice import DeviceChoice
from twinscope.app.operator.trainee import trainee_presets
from twinscope.app.station.access import cookie_name, needs_token, request_token, station_token, token_matches
from twinscope.app.station.firstrun import GUIDANCE, PREPARING, compile_notice, kernels_cached
from twinscope.app.station.ghost import GHOST_OPACITY, ExpertGhost, ghost_trial
from twinscope.app.station.progress import Progress, learning_curves_image, progress_markdown, record_expert_trial, trainee_progress
from twinscope.app.station.runner import (
    GizmoMapping,
    Snapshot,
    Station,
    StationError,
    StationSettings,
)
from twinscope.app.station.views import DEFAULT_VIEWPORT, PANEL_PX, VIEWS, CameraPose, View, Viewport, camera_pose
from twinscope.app.station.workload_form import WorkloadForm
from twinscope.app.trials.store import TrialEvent, TrialRecord, TrialStore
from twinscope.app.trials.trainees import NOT_AUTHENTICATED, TraineeNameError, known_trainees, trainee_name
from twinscope.fixtures import FixtureParams
from twinscope.fixtures.params import AttractiveParams, GripperWallParams, RepulsiveParams
from twinscope.fixtures.paths import PathParams
from twinscope.scope.parametrize import FixtureFactory, workspace_limit
from twinscope.scope.sct import FixtureSpec, Sct, load_benchmark, load_benchmarks
from twinscope.twin import assets
from twinscope.twin.errors import TwinscopeError
from twinscope.twin.rdt import RobotTwin
from twinscope.twin.scene import homogeneous, load_scene
from twinscope.twin.spatial import quat_wxyz_from_matrix, rotation_from_quat_wxyz

__all__ = ["SceneChoice", "ServeError", "StationUi", "check_port", "scene_choices", "serve", "start_viser", "stop_viser"]

UI_RATE_HZ = 30.0  # scene updates
PANEL_RATE_HZ = 4.0  # text, plots
TRACE_RATE_HZ = 10.0
TRACE_SECONDS = 10.0  # of TCP trace, fading
PLOT_SECONDS = 30.0
REPLAY_CHOICES_PER_SOURCE = 40  # newest complete trials of each source offered for replay
REPLAY_LIST_EVERY_S = 10.0  # the replay list is re-read this often (trials stored by other commands appear) [s]
FORCE_SCALE = 0.04  # [m per N] of the force arrows
MAX_ARROW = 0.1  # [m]: longer arrows are drawn this long
RENDERED_ABOVE = np.array((0.0, 0.0, 0.015))  # the rendered-force arrow starts this far above the TCP (beside the computed one) [m]
MIN_ARROW_N = 0.05  # shorter arrows are hidden [N]
MOVED = 1e-5  # [m] and [rad]: smaller changes of a pose are not sent
ME = "me (gizmo)"
NEW_TRAINEE = "new"  # the trainee dropdown's choice of typing a name
NO_TRAINEES = "(none yet)"
BLUE, YELLOW, RED, GREEN = (40, 110, 230), (240, 200, 30), (220, 40, 40), (30, 170, 60)
GOAL_PIN, PIN, RING = (200, 60, 60), (150, 150, 150), (255, 120, 30)
ORANGE, MAGENTA, CYAN, FELT = (255, 140, 0), (200, 0, 200), (0, 170, 200), (230, 30, 30)
BACKGROUND = np.array((255, 255, 255), dtype=float)
TRACE_COLOR = np.array((90, 40, 160), dtype=float)


NoteColor = Literal["red", "blue", "yellow", "green"]  # of a notification in the page


class ServeError(TwinscopeError):
    """The station server cannot start (port in use, ...)."""


def _wxyz(R: np.ndarray) -> tuple[float, float, float, float]:
    return quat_wxyz_from_matrix(R)


def _frame_along(z: np.ndarray) -> np.ndarray:
    """A rotation whose z axis is the unit vector along `z` (world)."""
    z = z / np.linalg.norm(z)
    x = np.cross((0.0, 1.0, 0.0) if abs(z[0]) > 0.9 else (1.0, 0.0, 0.0), z)
    x /= np.linalg.norm(x)
    return np.stack((x, np.cross(z, x), z), axis=1)


def _mesh(geometry: Any) -> trimesh.Trimesh | None:
    """A trimesh of a Pinocchio visual (coal shapes, centred at their placement; cylinders along z)."""
    name = type(geometry).__name__
    if name == "Cylinder":
        return trimesh.creation.cylinder(radius=geometry.radius, height=2.0 * geometry.halfLength, sections=24)
    if name == "Box":
        return trimesh.creation.box(extents=2.0 * np.asarray(geometry.halfSide))
    if name == "Sphere":
        return trimesh.creation.icosphere(subdivisions=2, radius=geometry.radius)
    return None


@dataclass(frozen=True)
class _Frame:
    """One moment to draw, live or replayed."""

    t: float
    q: np.ndarray
    T_world_tcp: np.ndarray
    T_world_rings: Mapping[str, np.ndarray]  # every ring of the scene, by name
    goal_pin: str  # of the moment's task step
    computed_force: np.ndarray  # at the TCP, world [N]
    rendered_force: np.ndarray  # rendered to the device, in TCP terms, world [N]
    contact_force: np.ndarray  # ring on the jaws, world [N]
    handle: tuple[np.ndarray, np.ndarray] | None  # the device handle drawn in world (ghost)
    felt_force: np.ndarray | None  # on the handle, world axes [N]
    state: str
    distance_m: float
    fixture_force_N: float


class _Robot:
    """The URDF's visuals, one scene frame per moving joint, posed by forward kinematics."""

    def __init__(
        self,
        scene_api: viser.SceneApi,
        robot: RobotTwin,
        urdf: Path,
        root: str,
        *,
        opacity: float | None = None,
        from_frame: str | None = None,
    ) -> None:
        """`opacity` of every visual (None: opaque); `from_frame`: only the visuals of this frame's joint and the joints after it."""
        self.model = robot.model
        self.data = self.model.createData()
        visuals = pin.buildGeomFromUrdf(self.model, str(urdf), pin.GeometryType.VISUAL)
        self.frames: dict[int, Any] = {}
        self._last: dict[int, np.ndarray] = {}
        for index, item in enumerate(visuals.geometryObjects):
            mesh = _mesh(item.geometry)
            if mesh is None:
                continue
            joint = int(item.parentJoint)
            if from_frame is not None and joint < self.model.frames[self.model.getFrameId(from_frame)].parentJoint:
                continue
            if joint not in self.frames:
                self.frames[joint] = scene_api.add_frame(f"{root}/robot/j{joint}", show_axes=False)
            color = tuple(round(255 * c) for c in item.meshColor[:3])
            scene_api.add_mesh_simple(
                f"{root}/robot/j{joint}/v{index}",
                vertices=mesh.vertices.astype(np.float32),
                faces=mesh.faces.astype(np.uint32),
                color=color,
                opacity=opacity,
                position=tuple(item.placement.translation),
                wxyz=_wxyz(item.placement.rotation),
                cast_shadow=False,
                receive_shadow=False,
            )

    def update(self, q: np.ndarray) -> None:
        pin.forwardKinematics(self.model, self.data, q)
        for joint, frame in self.frames.items():
            M = self.data.oMi[joint]
            pose = np.concatenate((M.translation, M.rotation.ravel()))
            last = self._last.get(joint)
            if last is not None and np.abs(pose - last).max() < MOVED:
                continue
            self._last[joint] = pose
            frame.position = tuple(M.translation)
            frame.wxyz = _wxyz(M.rotation)


@dataclass(frozen=True)
class SceneChoice:
    """A scene the panel offers: its label, and the scene and SCT set a trial on it runs."""

    label: str
    scene: str  # a shipped scene's name or a scene file's absolute path
    sct: str | None  # an SCT set's name or absolute folder; None: the one the scene names


def scene_choices(scene: str = "dlr", sct: str | None = None) -> tuple[SceneChoice, ...]:
    """The shipped scenes, each with its own SCT set, after the given scene and SCT set if they are none of those."""
    shipped = tuple(SceneChoice(label=name, scene=name, sct=None) for name in assets.names("scene"))
    given = _choice(scene, sct)
    return shipped if given in shipped else (given, *shipped)


def _choice(scene: str, sct: str | None) -> SceneChoice:
    """The choice of a scene and SCT set as a trial spec holds them (an SCT set that is the scene's own: None)."""
    shown = assets.shown("scene", scene)
    own = assets.shown("sct_set", load_scene(scene).info.sct)
    if sct is None or assets.shown("sct_set", sct) == own:
        return SceneChoice(label=shown, scene=shown, sct=None)
    return SceneChoice(label=f"{shown} · SCT set {assets.shown('sct_set', sct)}", scene=shown, sct=assets.shown("sct_set", sct))


class _SceneView:
    """The nodes of one scene under ``/scene``: table, pad, pins, rings, drawn path, trocar, workspace limit, arm."""

    ROOT = "/scene"

    def __init__(self, scene_api: viser.SceneApi, name_or_path: str) -> None:
        scene = self.scene = load_scene(name_or_path)
        self.key = assets.shown("scene", name_or_path)
        sc, root = scene_api, self.ROOT
        self.root = sc.add_frame(root, show_axes=False)
        sc.add_grid(
            f"{root}/table",
            width=1.2,
            height=1.2,
            cell_size=0.05,
            position=(0.4, -0.5, scene.pad.center[2] - 0.5 * scene.pad.size[2] - 0.003),
        )
        pad = trimesh.creation.box(extents=scene.pad.size)
        sc.add_mesh_simple(
            f"{root}/pad", pad.vertices.astype(np.float32), pad.faces.astype(np.uint32), color=(235, 225, 205), position=scene.pad.center
        )
        self.goal_pin = scene.roles.steps[0].goal_pin
        self.pins: dict[str, Any] = {}  # name -> mesh handle
        for pin_ in scene.pins:
            mesh = trimesh.creation.cylinder(radius=pin_.radius, height=pin_.height, sections=24)
            self.pins[pin_.name] = sc.add_mesh_simple(
                f"{root}/pins/{pin_.name}",
                mesh.vertices.astype(np.float32),
                mesh.faces.astype(np.uint32),
                color=GOAL_PIN if pin_.name == self.goal_pin else PIN,
                position=tuple(np.array(pin_.base) + (0.0, 0.0, 0.5 * pin_.height)),
            )
        if scene.path is not None:
            drawn = scene.path.point(np.linspace(0.0, 1.0, 200))
            drawn[:, 2] = scene.pad.top_z + 2e-4
            segments = np.stack((drawn[:-1], drawn[1:]), axis=1).astype(np.float32)
            sc.add_line_segments(f"{root}/path_drawn", segments, colors=GREEN, thickness=0.0012)
        self.rings: dict[str, Any] = {}  # name -> mesh handle
        self.ring_last: dict[str, np.ndarray] = {}
        for ring in scene.rings:
            torus = trimesh.creation.torus(
                major_radius=ring.major_radius, minor_radius=ring.tube_radius, major_sections=48, minor_sections=12
            )
            self.rings[ring.name] = sc.add_mesh_simple(
                f"{root}/rings/{ring.name}",
                torus.vertices.astype(np.float32),
                torus.faces.astype(np.uint32),
                color=RING,
                position=ring.center,
            )
            self.ring_last[ring.name] = np.zeros(12)
        trocar = scene.trocar
        sc.add_icosphere(f"{root}/trocar", radius=0.004, color=(255, 160, 0), position=trocar.position)
        port_ring = trimesh.creation.torus(major_radius=0.006, minor_radius=0.0012, major_sections=32, minor_sections=8)
        R_world_port = _frame_along(np.array(trocar.axis))  # the ring lies in the body wall, across the shaft
        sc.add_mesh_simple(
            f"{root}/trocar_port",
            port_ring.vertices.astype(np.float32),
            port_ring.faces.astype(np.uint32),
            color=(255, 160, 0),
            position=trocar.position,
            wxyz=_wxyz(R_world_port),
        )
        sc.add_label(f"{root}/trocar/label", "trocar", position=(0.0, 0.0, 0.01))
        limit = workspace_limit(scene)
        margin = 0.04
        plane = trimesh.creation.box(extents=(scene.pad.size[0] + margin, scene.pad.size[1] + margin, 4e-4))
        center = np.array(scene.pad.center)
        n = np.array(limit.normal)
        center = center - n * (center.dot(n) - limit.offset)  # onto the plane
        sc.add_mesh_simple(
            f"{root}/workspace_limit",
            plane.vertices.astype(np.float32),
            plane.faces.astype(np.uint32),
            color=RED,
            opacity=0.45,
            position=tuple(center - n * 3e-4),
            side="double",
        )
        robot = RobotTwin(scene)  # its model and rest posture
        self.robot = _Robot(sc, robot, scene.robot.urdf_path, root)
        self.robot.update(robot.q)

    def highlight(self, goal_pin: str) -> None:
        """The goal pin red, the others grey."""
        if goal_pin == self.goal_pin:
            return
        self.pins[self.goal_pin].color = PIN
        self.pins[goal_pin].color = GOAL_PIN
        self.goal_pin = goal_pin

    def remove(self) -> None:
        self.root.remove()


@dataclass(frozen=True)
class _RecordedPoses:
    """What the fixture factory reads of SCOPE's context at a state change, taken from a stored series."""

    T_world_ref: np.ndarray
    T_world_tar: np.ndarray


@dataclass(frozen=True)
class _ReplayStep:
    """A step of the task in a stored trial: when it began, its ring and goal pin, its rows of the series."""

    t: float  # [s]
    ring: str
    goal_pin: str
    rows: range


@dataclass(frozen=True)
class _FixtureSet:
    """The fixtures active from time t on in a replayed trial."""

    t: float  # [s]
    sct: str
    state: str
    names: tuple[str, ...]
    fixtures: tuple[FixtureParams, ...]


class _Replay:
    """A stored trial (the station's, ``twinscope trial``'s or a replayed human log), posed for drawing.

    The arm follows the stored TCP by the robot twin's IK. The fixtures of each state are rebuilt as
    the trial loop built them: the stored state events name them, the SCT files give their specs,
    and :class:`~twinscope.scope.parametrize.FixtureFactory` poses them from the series row of the
    change (SCOPE and the recorder both run on every fourth tick, so the row is the context's tick).
    """

    COLUMNS = (
        "t",
        "tcp_pose",
        "gripper_angle",
        "ring_pose",
        "sct_state",
        "computed_wrench",
        "rendered_wrench",
        "contact_wrench",
        "device_pose",
    )

    def __init__(self, store_dir: Path, trial_id: int) -> None:
        with TrialStore.open(store_dir) as store:
            self.record = store.trial(trial_id)
            self.series = store.series(trial_id, self.COLUMNS)
            events = store.events(trial_id)
        self.trial_id = trial_id
        self.t = np.asarray(self.series["t"], dtype=float)
        if len(self.t) == 0:
            raise StationError(f"trial {trial_id} has an empty series")
        summary = self.record.summary or {}
        self.scene = load_scene(self.record.scene)
        self.sct_set = summary.get("sct") or self.scene.info.sct  # the SCT set it ran (stored since issue 20; before, the scene's)
        self._steps = self._task_steps(events)
        self.fixture_sets = self._fixture_sets(events)
        self._set_times = np.array([item.t for item in self.fixture_sets])
        self.duration = float(self.t[-1])
        self.robot = RobotTwin(self.scene)
        self._index = -1
        station = summary.get("station") or {}
        scaling = station.get("motion_scaling", 1.0)
        self.mapping = GizmoMapping.of_names(self.record.scene, station.get("teleop", "dlr"), station.get("device", "sigma7"), scaling)
        self.s_teleop = self.mapping.scale * scaling
        self.person = summary.get("operator") == "person"

    @staticmethod
    def _pose(row: np.ndarray) -> np.ndarray:
        T = np.eye(4)
        T[:3, 3] = row[:3]
        T[:3, :3] = rotation_from_quat_wxyz(tuple(row[3:7]))
        return T

    def _task_steps(self, events: Sequence[TrialEvent]) -> list[_ReplayStep]:
        """The task's steps the trial began: the first, then one per stored ``task_step`` event, with their series rows."""
        first = self.scene.roles.steps[0]
        begun = [(0.0, first.ring, first.goal_pin)]
        begun += [(e.t_s, e.data["ring"], e.data["goal_pin"]) for e in events if e.kind == "task_step"]
        starts = [int(np.searchsorted(self.t, t - 1e-9)) for t, _, _ in begun]  # a step's rows: from the tick it began on
        ends = [*starts[1:], len(self.t)]
        return [
            _ReplayStep(t=t, ring=ring, goal_pin=pin, rows=range(start, end))
            for (t, ring, pin), start, end in zip(begun, starts, ends, strict=True)
        ]

    def _step_at(self, t: float) -> int:
        """The index of the step under way at time t [s]."""
        return max(0, int(np.searchsorted([step.t for step in self._steps], t + 1e-9)) - 1)

    def _fixture_sets(self, events: Sequence[TrialEvent]) -> list[_FixtureSet]:
        """The fixtures of the start state, then of every stored state change, in time order."""
        benchmark = load_benchmark(self.record.benchmark, self.sct_set)
        scene = self.scene
        factory = FixtureFactory(scene)
        first = benchmark.sequence[0]
        changes: list[tuple[float, Sct, str, tuple[str, ...], tuple[str, ...]]] = [(0.0, first, first.start, first.states[first.start], ())]
        for event in events:
            if event.kind == "state":
                data = event.data
                kept = tuple(data.get("kept", ()))  # fixtures a hand-over kept on from the SCT before, as built there
                changes.append((event.t_s, benchmark.sct(data["sct"]), data["state"], tuple(data["fixtures"]), kept))
        sets = []
        previous: dict[str, FixtureSpec] = {}  # the last change's fixture specs by name
        for t, sct, state, names, kept in changes:
            unknown = [name for name in names if name not in sct.fixtures and not (name in kept and name in previous)]
            if unknown:
                raise StationError(
                    f"trial {self.trial_id} names fixtures {', '.join(unknown)} in {sct.name}.toml, which has "
                    f"{', '.join(sct.fixtures)}; it was recorded with other SCT files"
                )
            row = min(len(self.t) - 1, int(np.searchsorted(self.t, t - 1e-9)))
            step = self._steps[self._step_at(t)]
            factory.ring = step.ring
            poses = _RecordedPoses(self._object_pose(sct.reference, row, step), self._object_pose(sct.target, row, step))
            specs = tuple(previous[name] if name in kept else sct.fixtures[name] for name in names)
            built = factory.build(sct, specs, poses, self._pose(self.series["tcp_pose"][row]), kept)  # type: ignore[arg-type]
            previous = {spec.name: spec for spec in specs}
            enabled = tuple(params for params in built if params.enabled)  # as the fixture pipeline takes them
            sets.append(_FixtureSet(t=t, sct=sct.name, state=state, names=names, fixtures=enabled))
        return sets

    def _object_pose(self, role: str, row: int, step: _ReplayStep) -> np.ndarray:
        """The pose of an SCT role (tcp, ring, goal_pin) at a series row of a step: recorded, or the step's pin."""
        if role == "tcp":
            return self._pose(self.series["tcp_pose"][row])
        if role == "ring":
            return self._pose(self.series["ring_pose"][row])
        return homogeneous(np.eye(3), self.scene.pin(step.goal_pin).base)

    def _ring_poses(self, row: int, current: int) -> dict[str, np.ndarray]:
        """Every ring's pose at a series row during step `current` (see the module docstring)."""
        poses = {ring.name: homogeneous(np.eye(3), ring.center) for ring in self.scene.rings}
        recorded = self.series["ring_pose"]
        for step in reversed(self._steps[current + 1 :]):  # a later step's ring: where it was when its step began
            if len(step.rows):
                poses[step.ring] = self._pose(recorded[step.rows.start])
        for step in self._steps[:current]:  # an earlier step's ring: where its step left it
            if len(step.rows):
                poses[step.ring] = self._pose(recorded[step.rows.stop - 1])
        poses[self._steps[current].ring] = self._pose(recorded[row])
        return poses

    def fixtures_at(self, t: float) -> _FixtureSet:
        """The fixture set active at time t [s]."""
        return self.fixture_sets[max(0, int(np.searchsorted(self._set_times, t + 1e-9)) - 1)]

    def frame(self, t: float) -> _Frame:
        i = min(len(self.t) - 1, max(0, int(np.searchsorted(self.t, t))))
        s = self.series
        T_tcp = self._pose(s["tcp_pose"][i])
        gripper = float(s["gripper_angle"][i])
        if self._index < 0 or abs(i - self._index) > 50:
            self.robot.reset(T_tcp, gripper)
        else:
            for _ in range(10):
                state = self.robot.step(T_tcp, gripper)
                if state.tcp_position_error < 1e-4:
                    break
        self._index = i
        R_wd = self.mapping.R_world_device
        rendered_device = np.asarray(s["rendered_wrench"][i][:3], dtype=float)
        computed = np.asarray(s["computed_wrench"][i][:3], dtype=float)
        handle = None
        felt = None
        if self.person:
            handle = self.mapping.to_world(self._pose(s["device_pose"][i]))
            felt = R_wd.dot(rendered_device)
        step = self._step_at(float(self.t[i]))
        return _Frame(
            t=float(self.t[i]),
            q=self.robot.q.copy(),
            T_world_tcp=T_tcp,
            T_world_rings=self._ring_poses(i, step),
            goal_pin=self._steps[step].goal_pin,
            computed_force=computed,
            rendered_force=R_wd.dot(rendered_device) / self.s_teleop,
            contact_force=np.asarray(s["contact_wrench"][i][:3], dtype=float),
            handle=handle,
            felt_force=felt,
            state=str(s["sct_state"][i]),
            distance_m=math.nan,
            fixture_force_N=float(np.linalg.norm(computed)),
        )


def _frame_of(snapshot: Snapshot) -> _Frame:
    mapping = snapshot.mapping
    R_wd = mapping.R_world_device
    s_teleop = mapping.scale * snapshot.settings.motion_scaling
    rendered_device = snapshot.rendered_wrench_device[:3]
    person = snapshot.settings.operator == "person"
    return _Frame(
        t=snapshot.t,
        q=snapshot.q,
        T_world_tcp=snapshot.T_world_tcp,
        T_world_rings=snapshot.T_world_rings,
        goal_pin=snapshot.goal_pin,
        computed_force=snapshot.computed_wrench_tcp[:3],
        rendered_force=R_wd.dot(rendered_device) / s_teleop,
        contact_force=snapshot.contact_wrench_tcp[:3],
        handle=mapping.to_world(snapshot.T_device_handle) if person else None,
        felt_force=R_wd.dot(rendered_device) if person else None,
        state=snapshot.state,
        distance_m=snapshot.distance_to_target_m,
        fixture_force_N=snapshot.fixture_force_N,
    )


@dataclass(frozen=True)
class _HandInput:
    """The hand a tab sent: the gizmo's pose (world), grip 0 (open) .. 1 (closed), clutch pressed."""

    p_world: tuple[float, float, float]  # [m]
    wxyz_world: tuple[float, float, float, float]
    grip: float  # [-]
    clutch: bool


class StationUi:
    """The page: scene, panels, callbacks. ``run()`` is the UI thread."""

    def __init__(self, server: viser.ViserServer, station: Station, store_dir: Path, scene: str = "dlr", sct: str | None = None) -> None:
        """`scene` (a name or path) and `sct` (an SCT set's name or folder; None: the scene's): what the panel offers first."""
        self.server, self.station, self.store_dir = server, station, Path(store_dir)
        self.choices = scene_choices(scene, sct)
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._seq = 0
        self._snapshot: Snapshot | None = None
        self._fixtures_drawn: tuple[Any, ...] | None = None  # which fixture set the scene shows (live or replayed)
        self._fixture_nodes: list[Any] = []
        self._trace: deque[tuple[float, np.ndarray]] = deque()
        self._plot: deque[tuple[float, float, float]] = deque()
        self._plot_trial: int | None = None
        self._last_panel = self._last_trace = 0.0
        self._last_replay_list = time.perf_counter()
        self._replay: _Replay | None = None
        self._replay_t = 0.0
        self._replay_playing = False
        self._last_result: dict[str, Any] | None = None
        self._driver: int | None = None  # the tab that started the running person's trial (only it drives it)
        self._told_watching: set[int] = set()  # tabs told, this trial, that their input is ignored
        self._hand_sent: _HandInput | None = None  # the driver's last hand (or the prepared trial's start)
        self._report_html: Path | None = None
        self._tasks: dict[SceneChoice, dict[int, str]] = {}
        self._view_wanted = scene  # the scene (name or path) the view was last asked for
        self._known: tuple[str, ...] = ()  # trainees of the store
        self._progress: Progress | None = None  # the Progress tab's trainee
        self._ghost: tuple[ExpertGhost, _Replay] | None = None  # the expert shown during the running person's trial
        self._ghost_drawn: tuple[int, Any, _Robot] | None = None  # its trial id, root node and instrument
        self.view = _SceneView(server.scene, scene)
        server.scene.set_up_direction("+z")
        server.gui.configure_theme(control_width="large", show_share_button=False, dark_mode=False)
        first_view = camera_pose("endoscope", self.view.scene, DEFAULT_VIEWPORT)  # until a browser says its size
        server.initial_camera.position = first_view.position
        server.initial_camera.look_at = first_view.look_at
        server.initial_camera.up = first_view.up
        server.initial_camera.fov = first_view.fov
        self._views: dict[int, View] = {}  # each tab's view, by client id (a tab whose canvas size is known)
        self._framed: dict[int, tuple[View, tuple[int, int], np.ndarray]] = {}  # by client id: view, canvas size, camera position [m]
        self._build_overlays()
        self.workload = WorkloadForm(server.gui, self.store_dir, lambda: station.session_id, self._tell, self._refresh_session)
        self._build_gui()
        station.listen(self._on_event)
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)
        self._refresh_session()
        self._refresh_replay_choices()

    # ------------------------------------------------------------------ the scene
    def _build_overlays(self) -> None:
        """What every scene shares: the force arrows, the TCP trace, the gizmo, the handle's ghost, the device's workspace."""
        sc, scene = self.server.scene, self.view.scene
        self.arrows = {
            name: sc.add_arrows(
                f"/forces/{name}",
                np.zeros((1, 2, 3), dtype=np.float32),
                colors=color,
                shaft_radius=0.0008,
                head_radius=0.002,
                head_length=0.004,
                visible=False,
            )
            for name, color in (("computed", ORANGE), ("rendered", MAGENTA), ("contact", CYAN), ("felt", FELT))
        }
        self.trace = sc.add_line_segments(
            "/tcp_trace", np.zeros((1, 2, 3), dtype=np.float32), colors=TRACE_COLOR.astype(np.uint8), thickness=0.0008, visible=False
        )
        T0 = scene.start.T_world_tcp
        self.gizmo = sc.add_transform_controls(
            "/hand", scale=0.035, position=tuple(T0[:3, 3]), wxyz=_wxyz(T0[:3, :3]), depth_test=False, visible=False
        )
        self.gizmo.on_update(self._on_gizmo)
        handle = trimesh.creation.box(extents=(0.004, 0.004, 0.012))
        self.ghost = sc.add_mesh_simple(
            "/ghost", handle.vertices.astype(np.float32), handle.faces.astype(np.uint32), color=(120, 120, 255), opacity=0.45, visible=False
        )
        sphere = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        self.workspace = sc.add_mesh_simple(
            "/device_workspace",
            sphere.vertices.astype(np.float32),
            sphere.faces.astype(np.uint32),
            color=(120, 120, 255),
            wireframe=True,
            opacity=0.15,
            visible=False,
        )

    def _draw_fixtures(self, fixtures: Sequence[Any]) -> None:
        for node in self._fixture_nodes:
            node.remove()
        self._fixture_nodes = []
        sc = self.server.scene
        for i, params in enumerate(fixtures):
            name = f"/fixtures/{i}"
            if isinstance(params, AttractiveParams):
                T = params.T_world_af
                radius = max(params.td_af, 5e-4)
                mesh = trimesh.creation.cylinder(radius=radius, height=0.03, sections=32)
                self._fixture_nodes.append(
                    sc.add_mesh_simple(
                        name,
                        mesh.vertices.astype(np.float32),
                        mesh.faces.astype(np.uint32),
                        color=BLUE,
                        opacity=0.3,
                        position=tuple(T[:3, 3]),
                        wxyz=_wxyz(T[:3, :3]),
                        side="double",
                        cast_shadow=False,
                        receive_shadow=False,
                    )
                )
            elif isinstance(params, RepulsiveParams):
                T = params.T_world_rf
                mesh = trimesh.creation.box(extents=params.dim_rf)
                self._fixture_nodes.append(
                    sc.add_mesh_simple(
                        name,
                        mesh.vertices.astype(np.float32),
                        mesh.faces.astype(np.uint32),
                        color=YELLOW,
                        opacity=0.3,
                        position=tuple(T[:3, 3]),
                        wxyz=_wxyz(T[:3, :3]),
                        side="double",
                        cast_shadow=False,
                        receive_shadow=False,
                    )
                )
            elif isinstance(params, PathParams):
                points = params.curve.points(np.linspace(0.0, 1.0, 200))
                self._fixture_nodes.append(
                    sc.add_line_segments(
                        name,
                        np.stack((points[:-1], points[1:]), axis=1).astype(np.float32),
                        colors=GREEN,
                        thickness=max(2.0 * params.td_af, 0.0015),
                    )
                )
            elif isinstance(params, GripperWallParams):
                continue  # a detent of the grip, not a place: named in the state panel

    def _pose_node(self, node: Any, T: np.ndarray, last: np.ndarray) -> np.ndarray:
        pose = np.concatenate((T[:3, 3], T[:3, :3].ravel()[:9]))
        if np.abs(pose - last).max() >= MOVED:
            node.position = tuple(T[:3, 3])
            node.wxyz = _wxyz(T[:3, :3])
            return pose
        return last

    def _arrow(self, name: str, start: np.ndarray, force: np.ndarray | None) -> None:
        handle = self.arrows[name]
        if force is None or float(np.linalg.norm(force)) < MIN_ARROW_N:
            if handle.visible:
                handle.visible = False
            return
        vector = FORCE_SCALE * np.asarray(force, dtype=float)
        length = float(np.linalg.norm(vector))
        if length > MAX_ARROW:
            vector *= MAX_ARROW / length
        handle.points = np.array([[start, start + vector]], dtype=np.float32)
        if not handle.visible:
            handle.visible = True

    def _show_scene(self, scene: str) -> None:
        """The view of this scene (UI thread, in ``server.atomic()``): rebuilt when it is another scene than the one shown."""
        if scene == self._view_wanted:
            return
        self._view_wanted = scene
        if assets.shown("scene", scene) == self.view.key:
            return
        self.view.remove()
        self.view = _SceneView(self.server.scene, scene)
        self._trace.clear()
        for client in self.server.get_clients().values():  # each tab's view, framed on the new scene
            view = self._views.get(client.client_id)
            if view is not None:
                self._show_view(client, view)

    def _draw(self, frame: _Frame, *, person: bool, mapping: GizmoMapping | None) -> None:
        view = self.view
        view.robot.update(frame.q)
        for name, T in frame.T_world_rings.items():
            view.ring_last[name] = self._pose_node(view.rings[name], T, view.ring_last[name])
        view.highlight(frame.goal_pin)
        p_tcp = frame.T_world_tcp[:3, 3]
        self._arrow("computed", p_tcp, frame.computed_force)
        self._arrow("rendered", p_tcp + RENDERED_ABOVE, frame.rendered_force)
        self._arrow("contact", p_tcp, frame.contact_force)
        if frame.handle is not None:
            p, R = frame.handle
            self.ghost.position = tuple(p)
            self.ghost.wxyz = _wxyz(R)
            self._arrow("felt", p, frame.felt_force)
        else:
            self._arrow("felt", p_tcp, None)
        for node in (self.ghost, self.workspace):
            if node.visible != (frame.handle is not None):
                node.visible = frame.handle is not None
        if mapping is not None and frame.handle is not None:
            self.workspace.position = tuple(mapping.p_world_tcp0)
            self.workspace.scale = mapping.scale * mapping.workspace_radius
        if self.gizmo.visible != person:
            self.gizmo.visible = person
        self._trace.append((frame.t, p_tcp.copy()))
        while self._trace and (self._trace[0][0] < frame.t - TRACE_SECONDS or self._trace[0][0] > frame.t):
            self._trace.popleft()

    def _draw_trace(self) -> None:
        if len(self._trace) < 2:
            if self.trace.visible:
                self.trace.visible = False
            return
        t = np.array([item[0] for item in self._trace])
        p = np.array([item[1] for item in self._trace], dtype=np.float32)
        age = (t[-1] - t) / TRACE_SECONDS
        colors = (TRACE_COLOR[None, :] * (1.0 - age[:, None]) + BACKGROUND[None, :] * age[:, None]).astype(np.uint8)
        self.trace.points = np.stack((p[:-1], p[1:]), axis=1)
        self.trace.colors = np.stack((colors[:-1], colors[1:]), axis=1)
        if not self.trace.visible:
            self.trace.visible = True

    # ------------------------------------------------------------------ the panels
    def _build_gui(self) -> None:
        gui = self.server.gui
        self.status = gui.add_markdown("**twinscope training station**")
        self.guidance = gui.add_markdown(GUIDANCE)
        self.estop_button = gui.add_button(
            "E-STOP",
            color="red",
            icon=viser.Icon.HAND_STOP,
            hint="emergency stop (any tab; also the Escape key): the trial ends now, stored as aborted",
            visible=False,
        )
        self.estop_key = gui.add_command(
            "E-STOP", description="emergency stop of the running trial", hotkey="escape", icon=viser.Icon.HAND_STOP
        )
        tabs = gui.add_tab_group()
        trial = tabs.add_tab("Trial")
        with trial:
            first = self.choices[0]
            initial = StationSettings().on_scene(first.scene, first.sct)
            self.scene_choice = gui.add_dropdown(
                "Scene",
                tuple(c.label for c in self.choices),
                initial_value=first.label,
                hint="the pad, pins and rings, and the task's steps (which ring onto which pin); a trial runs on it",
            )
            self.benchmark = gui.add_dropdown(
                "Benchmark",
                tuple(str(n) for n in self._benchmarks(first)),
                initial_value=str(initial.benchmark),
                hint="a task of the scene's SCT set",
            )
            self.tasks_md = gui.add_markdown("")
            self.assist = gui.add_dropdown(
                "Assistance",
                ("on", "off"),
                initial_value="on",
                hint="on: the fixtures are rendered to the device; off: computed and recorded only",
            )
            self.operator = gui.add_dropdown(
                "Operator", (*trainee_presets(), ME), initial_value="intermediate", hint="a scripted trainee preset, or you with the gizmo"
            )
            self.trainee_choice = gui.add_dropdown(
                "Trainee", (NEW_TRAINEE,), initial_value=NEW_TRAINEE, hint="an earlier trainee's name, or new: type it below", visible=False
            )
            self.name = gui.add_text("Your name", "trainee", hint="the subject name the trial is stored under", visible=False)
            self.name_md = gui.add_markdown("", visible=False)
            self.network_md = gui.add_markdown(f"**Warning**: {NOT_AUTHENTICATED}.", visible=needs_token(self.server.get_host()))
            self.ghost_box = gui.add_checkbox(
                "Show expert ghost", False, hint="during your trial: a stored expert trial of this task as a translucent instrument"
            )
            self.group = gui.add_dropdown(
                "Group", ("test", "control"), initial_value="test", hint="the subject's group in this session's study report"
            )
            self.seed = gui.add_number("Seed", 0, min=0, step=1, hint="the ring's start offset and the trainee's randomness")
            self.workload.add_scale_choice()
            self.time_limit = gui.add_number("Time limit [s]", initial.limit_s, min=1.0, max=3600.0, step=1.0)
            self.start_button = gui.add_button("Start", color="green", icon=viser.Icon.PLAYER_PLAY)
            self.reset_button = gui.add_button("Reset", icon=viser.Icon.REFRESH, hint="a fresh trial with these settings, not started")
            self.pause_button = gui.add_button(
                "Pause / resume",
                icon=viser.Icon.PLAYER_PAUSE,
                hint="hold the running trial (the simulation clock stops), press again to go on",
            )
            self.abort_button = gui.add_button("Abort", color="red", icon=viser.Icon.PLAYER_STOP, hint="stop; stored as aborted")
            with gui.add_folder("Hand", visible=False) as self.hand_folder:
                gui.add_markdown(
                    "Drag the gizmo: it is your hand on the handle. The blue ghost is where the handle is; "
                    "the red arrow the force you feel. Clutch: move the hand without the instrument."
                )
                self.grip = gui.add_slider("Grip (0 open, 1 closed)", 0.0, 1.0, 0.01, 0.0)
                self.clutch = gui.add_checkbox("Clutch pressed", False)
                self.scaling = gui.add_slider(
                    "Motion scaling", 0.25, 2.0, 0.05, 1.0, hint="instrument motion per gizmo motion (applies at the next reset or start)"
                )
            with gui.add_folder("State"):
                self.state_md = gui.add_markdown("")
                self.timeline_md = gui.add_markdown("")
            with gui.add_folder("Live"):
                empty = np.zeros(1)
                self.plot = gui.add_uplot(
                    data=(empty, empty, empty),
                    series=(
                        {"label": "t [s]"},
                        {"label": "fixture force [N]", "stroke": "darkorange", "scale": "N"},
                        {"label": "distance to target [mm]", "stroke": "royalblue", "scale": "mm"},
                    ),
                    scales={"x": {"time": False}, "N": {"auto": True}, "mm": {"auto": True}},
                    axes=({}, {"scale": "N", "label": "N"}, {"scale": "mm", "side": 1, "label": "mm", "grid": {"show": False}}),
                    aspect=1.6,
                )
                self.rate_md = gui.add_markdown("")
            with gui.add_folder("Results"):
                self.results_md = gui.add_markdown("No trial yet.")
                self.workload.add_form()
        session = tabs.add_tab("Session")
        with session:
            self.session_md = gui.add_markdown("")
            self.report_button = gui.add_button("Write session report", icon=viser.Icon.REPORT)
            self.report_md = gui.add_markdown("")
            self.download_button = gui.add_button("Download report.html", visible=False, icon=viser.Icon.DOWNLOAD)
        progress = tabs.add_tab("Progress")
        with progress:
            self.progress_choice = gui.add_dropdown(
                "Trainee", (NO_TRAINEES,), initial_value=NO_TRAINEES, hint="a person's trials, every session"
            )
            self.progress_md = gui.add_markdown("Choose a trainee.")
            self.progress_image = gui.add_image(np.full((2, 2, 3), 255, dtype=np.uint8), label="learning curves", visible=False)
            self.expert_button = gui.add_button(
                "Record an expert trial",
                icon=viser.Icon.ROBOT,
                hint="runs the scripted expert on the last trial's task headless and stores it (synthetic)",
                disabled=True,
            )
        replay = tabs.add_tab("Replay")
        with replay:
            self.replay_choice = gui.add_dropdown("Stored trial", ("(none)",), initial_value="(none)")
            self.replay_load = gui.add_button("Load", icon=viser.Icon.FOLDER_OPEN)
            self.replay_play = gui.add_button("Play / pause", icon=viser.Icon.PLAYER_PLAY, disabled=True)
            self.replay_time = gui.add_slider("Time [s]", 0.0, 1.0, 0.01, 0.0, disabled=True)
            self.replay_speed = gui.add_dropdown("Speed", ("0.5x", "1x", "2x", "4x"), initial_value="1x")
            self.replay_live = gui.add_button("Back to live", disabled=True, icon=viser.Icon.BROADCAST)
            self.replay_md = gui.add_markdown("")
        self.start_button.on_click(self._on_start)
        self.reset_button.on_click(self._on_reset)
        self.abort_button.on_click(self._on_abort)
        self.estop_button.on_click(self._on_estop_button)
        self.estop_key.on_trigger(self._on_estop_key)
        self.pause_button.on_click(self._on_pause)
        self.operator.on_update(self._on_operator)
        self.scene_choice.on_update(self._on_scene)
        self.benchmark.on_update(lambda _: self._show_tasks())
        self._show_tasks()
        for control in (self.benchmark, self.assist, self.operator, self.seed, self.scaling):
            control.on_update(self._on_setting)
        for hand_control in (self.grip, self.clutch):
            hand_control.on_update(self._on_hand_control)
        self.report_button.on_click(self._on_report)
        self.download_button.on_click(self._on_download)
        self.replay_load.on_click(self._on_replay_load)
        self.replay_play.on_click(self._on_replay_play)
        self.replay_time.on_update(self._on_replay_time)
        self.replay_live.on_click(self._on_replay_live)
        self.trainee_choice.on_update(self._on_trainee_choice)
        self.name.on_update(self._on_name)
        self.progress_choice.on_update(lambda _: self._show_progress())
        self.expert_button.on_click(self._on_record_expert)

    def _chosen(self) -> SceneChoice:
        return next(c for c in self.choices if c.label == self.scene_choice.value)

    def _benchmarks(self, choice: SceneChoice) -> dict[int, str]:
        """Benchmark number -> description, of the choice's SCT set (read once)."""
        if choice not in self._tasks:
            sct = choice.sct if choice.sct is not None else load_scene(choice.scene).info.sct
            self._tasks[choice] = {number: b.description for number, b in sorted(load_benchmarks(sct).items())}
        return self._tasks[choice]

    def _show_tasks(self) -> None:
        """The benchmarks of the chosen scene's SCT set below the dropdown, the chosen one bold."""
        chosen = self.benchmark.value
        lines = [f"{n}: {html.escape(d)}" for n, d in self._benchmarks(self._chosen()).items()]
        self.tasks_md.content = "\n\n".join(f"**{line}**" if line.startswith(f"{chosen}:") else line for line in lines)

    def _settings(self) -> StationSettings:
        person = self.operator.value == ME
        choice = self._chosen()
        return StationSettings(
            scene=choice.scene,
            sct=choice.sct,
            benchmark=int(self.benchmark.value),
            assist=self.assist.value == "on",
            operator="person" if person else "scripted",
            trainee=self._trainee() if person else self.operator.value,
            group=self.group.value,  # type: ignore[arg-type]
            seed=int(self.seed.value),
            time_limit_s=float(self.time_limit.value),
            motion_scaling=float(self.scaling.value),
        )

    def _tell(self, client: viser.ClientHandle | int | None, title: str, body: str, *, color: NoteColor = "red") -> None:
        if isinstance(client, int):
            client = self.server.get_clients().get(client)
        if client is None:
            return
        with contextlib.suppress(Exception):  # the tab may be gone meanwhile
            client.add_notification(title, body, auto_close_seconds=8.0, color=color)

    def _tell_all(self, title: str, body: str, *, color: NoteColor = "blue") -> None:
        for client in self.server.get_clients().values():
            self._tell(client, title, body, color=color)

    # ------------------------------------------------------------------ callbacks (viser's threads)
    def _on_start(self, event: viser.GuiEvent) -> None:
        try:
            if self.operator.value == ME:
                self._check_name()
            settings = self._settings()
            self._end_replay()
            self.station.start(settings, client=event.client_id)
        except TwinscopeError as exc:
            self._tell(event.client, "Cannot start", str(exc))

    def _on_reset(self, event: viser.GuiEvent) -> None:
        try:
            settings = self._settings()
            self._end_replay()
            self.station.prepare(settings, client=event.client_id)
        except TwinscopeError as exc:
            self._tell(event.client, "Cannot reset", str(exc))

    def _on_estop_button(self, event: viser.GuiEvent) -> None:
        self._estop(event.client, event.client_id, "E-STOP button", quiet=False)

    def _on_estop_key(self, event: viser.CommandEvent) -> None:
        self._estop(event.client, event.client_id, "Escape key", quiet=True)

    def _estop(self, client: viser.ClientHandle | None, client_id: int | None, what: str, *, quiet: bool) -> None:
        """From any tab (safety before ownership); with no trial running only the button says so."""
        if self.station.phase == "idle":
            if not quiet:
                self._tell(client, "Nothing to stop", "no trial is running", color="yellow")
            return
        try:
            self.station.estop(f"{what}, client {client_id}", client=client_id)
        except TwinscopeError as exc:
            self._tell(client, "E-STOP not sent", str(exc))

    def _on_abort(self, event: viser.GuiEvent) -> None:
        if self.station.phase == "idle":
            self._tell(event.client, "Nothing to abort", "no trial is running", color="yellow")
            return
        if not self._may_drive(event.client_id):
            self._watching(event.client, "Abort")
            return
        try:
            self.station.abort(f"aborted from the browser (client {event.client_id})")
        except TwinscopeError as exc:
            self._tell(event.client, "Cannot abort", str(exc))

    def _on_pause(self, event: viser.GuiEvent) -> None:
        snapshot = self._snapshot
        if self.station.phase != "running" or snapshot is None:
            self._tell(event.client, "Nothing to pause", "no trial is running", color="yellow")
            return
        if not self._may_drive(event.client_id):
            self._watching(event.client, "Pause")
            return
        self.station.pause(not snapshot.paused, client=event.client_id)

    def _on_scene(self, event: Any) -> None:
        """The chosen scene's benchmarks in the dropdown and below it, its default time limit; then as any setting."""
        choice = self._chosen()
        try:
            benchmarks = self._benchmarks(choice)
        except TwinscopeError as exc:
            self._tell(event.client, "Cannot use this scene", str(exc))
            return
        options = tuple(str(n) for n in benchmarks)
        if tuple(self.benchmark.options) != options:
            self.benchmark.options = options  # keeps the chosen number if the set has it, else the first
        self._show_tasks()
        chosen = int(self.benchmark.value)
        if event.client is not None:  # the person chose it: the scene's default time limit (180 s per ring moved)
            with contextlib.suppress(TwinscopeError):
                self.time_limit.value = StationSettings(scene=choice.scene, sct=choice.sct, benchmark=chosen).limit_s
        self._on_setting(event)

    def _on_operator(self, event: viser.GuiEvent) -> None:
        person = self.operator.value == ME
        self.trainee_choice.visible = person
        self.name.visible = self.name_md.visible = person and self.trainee_choice.value == NEW_TRAINEE
        self.hand_folder.visible = person

    def _trainee(self) -> str:
        """The person's name: the chosen earlier trainee, or the typed one (spelt as an earlier trainee's if it is one)."""
        chosen = self.trainee_choice.value
        return chosen if chosen != NEW_TRAINEE else trainee_name(self.name.value, self._known)

    def _check_name(self) -> None:
        """The typed name against the name rule: its message under the field (and TraineeNameError) if it breaks it."""
        if self.trainee_choice.value == NEW_TRAINEE:
            try:
                trainee_name(self.name.value)
            except TraineeNameError as exc:
                self.name_md.content = f"**Name refused**: {html.escape(str(exc))}"
                raise
        self.name_md.content = ""

    def _on_trainee_choice(self, event: viser.GuiEvent) -> None:
        self._on_operator(event)
        self._on_setting(event)

    def _on_name(self, event: viser.GuiEvent) -> None:
        if event.client is not None:
            with contextlib.suppress(TraineeNameError):
                self._check_name()

    def _on_setting(self, event: viser.GuiEvent) -> None:
        """A changed setting shows a fresh trial with it, unless one is running (then it applies to the next)."""
        if event.client is None or self.station.phase != "idle" or self._replay is not None:
            return
        try:
            self.station.prepare(self._settings(), client=event.client_id)
        except TwinscopeError as exc:
            self._tell(event.client, "Not applied", str(exc), color="yellow")

    def _may_drive(self, client_id: int | None) -> bool:
        """Whether this tab's hand, pause and abort reach the trial: any tab's, unless a person's trial runs (then its starter's)."""
        driver = self._driver
        return driver is None or driver == client_id

    def _watching(self, client: viser.ClientHandle | None, what: str) -> None:
        """Tell a tab, once per trial, that its input to the running person's trial is ignored."""
        if client is None or client.client_id in self._told_watching:
            return
        self._told_watching.add(client.client_id)
        self._tell(
            client,
            "Watching",
            f"{what} ignored: another tab runs this person's trial and only it drives, pauses or aborts it (E-STOP works from every tab)",
            color="yellow",
        )

    def _send_hand(self) -> None:
        p, (w, x, y, z) = self.gizmo.position, self.gizmo.wxyz
        hand = _HandInput(
            p_world=(float(p[0]), float(p[1]), float(p[2])),
            wxyz_world=(float(w), float(x), float(y), float(z)),
            grip=float(self.grip.value),
            clutch=bool(self.clutch.value),
        )
        self._hand_sent = hand
        with contextlib.suppress(StationError):  # the simulation is gone; the status line says so
            self.station.hand(np.asarray(hand.p_world), hand.wxyz_world, hand.grip, hand.clutch)

    def _restore_hand(self) -> None:
        """The shared gizmo and hand controls back where the driver left them (another tab moved them)."""
        hand = self._hand_sent
        if hand is None:
            return
        self.gizmo.position, self.gizmo.wxyz = hand.p_world, hand.wxyz_world
        self.grip.value, self.clutch.value = hand.grip, hand.clutch  # their callbacks see no client and send nothing

    def _on_gizmo(self, event: viser.TransformControlsEvent) -> None:
        self._on_hand(event.client, "Moving the gizmo")

    def _on_hand_control(self, event: viser.GuiEvent) -> None:
        self._on_hand(event.client, "The grip and clutch")

    def _on_hand(self, client: viser.ClientHandle | None, what: str) -> None:
        if client is None:
            return  # set by the server (a reset, _restore_hand)
        if self._may_drive(client.client_id):
            self._send_hand()
        else:
            self._restore_hand()
            self._watching(client, what)

    def _on_connect(self, client: viser.ClientHandle) -> None:
        self._tell(client, "twinscope", f"session {self.station.session_id}: you see the station live", color="blue")
        choice = client.gui.add_button_group(
            "View", VIEWS, hint="endoscope: through the endoscope's port (chosen again, back to it); free: orbit as you like", order=-1.0
        )
        choice.on_click(lambda event: self._show_view(client, next(v for v in VIEWS if v == event.target.value)))
        self._show_view(client, "endoscope")  # viser connects a tab on its first camera message: its canvas's size is known
        initial = np.array(self.server.initial_camera.position)

        def settle(camera: viser.CameraHandle) -> None:
            """Framed again when the page puts its camera back to the initial one (late, on a new page) or the canvas
            changes size while the camera is still where it was framed (not orbited away)."""
            framed = self._framed.get(client.client_id)
            if framed is None:
                return
            view, size, position = framed
            reset = np.allclose(camera.position, initial, atol=1e-6)
            resized = (camera.image_width, camera.image_height) != size and np.allclose(camera.position, position, atol=1e-4)
            if reset or resized:
                self._show_view(client, view)

        client.camera.on_update(settle)

    def _pose_for(self, client: viser.ClientHandle, view: View) -> CameraPose:
        camera = client.camera
        wide = camera.image_width > PANEL_PX  # a canvas narrower than the panel: framed as the usual one
        viewport = Viewport(width=camera.image_width, height=camera.image_height) if wide else DEFAULT_VIEWPORT
        return camera_pose(view, self.view.scene, viewport)

    def client_views(self) -> dict[int, View]:
        """The view each connected tab shows, by client id."""
        return dict(self._views)

    def _show_view(self, client: viser.ClientHandle, view: View) -> None:
        """Put `client`'s camera at `view`, framed for its canvas."""
        self._views[client.client_id] = view
        camera = client.camera
        pose = self._pose_for(client, view)
        self._framed[client.client_id] = (view, (camera.image_width, camera.image_height), np.array(pose.position))
        with client.atomic():
            camera.up_direction = pose.up
            camera.fov = pose.fov
            camera.position = pose.position
            camera.look_at = pose.look_at

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        self._views.pop(client.client_id, None)
        self._framed.pop(client.client_id, None)
        snapshot = self._snapshot
        if self.station.running_client == client.client_id and snapshot is not None and snapshot.settings.operator == "person":
            with contextlib.suppress(StationError):
                self.station.abort("the operator's browser disconnected")

    def _on_report(self, event: viser.GuiEvent) -> None:
        self.report_button.disabled = True
        self.report_md.content = "Writing the report ..."

        def write() -> None:
            out = self.store_dir / "reports" / f"session-{self.station.session_id}"
            try:
                files = build_report(self.store_dir, out, session_id=self.station.session_id)
            except TwinscopeError as exc:
                self.report_md.content = f"No report: {html.escape(str(exc))}"
                self._tell(event.client, "No report", str(exc))
                return
            finally:
                self.report_button.disabled = False
            self._report_html = files.html
            problems = "".join(f"\n- {html.escape(p)}" for p in files.problems[:8])
            more = f"\n- ... {len(files.problems) - 8} more" if len(files.problems) > 8 else ""
            self.report_md.content = (
                f"Report written to `{files.html}` ({files.trial_rows} trial x skill rows, {len(files.figures)} figures)."
                + (f"\n\nProblems named in it:{problems}{more}" if files.problems else "")
            )
            self.download_button.visible = True
            self._send_report(event.client)

        threading.Thread(target=write, name="twinscope-report", daemon=True).start()

    def _send_report(self, client: viser.ClientHandle | None) -> None:
        if client is None or self._report_html is None:
            return
        client.send_file_download("report.html", self._report_html.read_bytes())

    def _on_download(self, event: viser.GuiEvent) -> None:
        self._send_report(event.client)

    # ------------------------------------------------------------------ replay
    def _refresh_replay_choices(self) -> None:
        """The newest complete trials of each source (station, simulated, human logs), newest first."""
        try:
            with TrialStore.open(self.store_dir) as store:
                records = store.trials()
        except TwinscopeError:
            return
        newest: list[TrialRecord] = []
        for source in ("browser", "simulated", "human_log"):
            newest += [r for r in records if r.source == source][-REPLAY_CHOICES_PER_SOURCE:]
        newest.sort(key=lambda r: r.trial_id, reverse=True)
        options = tuple(f"#{r.trial_id} {_trial_label(r)}" for r in newest) or ("(none)",)
        if tuple(self.replay_choice.options) != options:
            self.replay_choice.options = options

    def _on_replay_load(self, event: viser.GuiEvent) -> None:
        choice = self.replay_choice.value
        if not choice.startswith("#"):
            self._tell(event.client, "Nothing to replay", "no complete trial is stored yet", color="yellow")
            return
        if self.station.phase != "idle":
            self._tell(event.client, "A trial is running", "replay when it has ended (or abort it)", color="yellow")
            return
        try:
            replay = _Replay(self.store_dir, int(choice[1:].split()[0]))
        except TwinscopeError as exc:
            self._tell(event.client, "Cannot replay", str(exc))
            return
        with self._lock:
            self._replay, self._replay_t, self._replay_playing = replay, 0.0, True
        self.replay_time.max = max(replay.duration, 0.01)
        self.replay_time.value = 0.0
        for control in (self.replay_play, self.replay_time, self.replay_live):
            control.disabled = False
        self.replay_md.content = f"Replaying trial {replay.trial_id}: {_trial_label(replay.record)}, {replay.duration:.1f} s"
        self._fixtures_drawn = None

    def _on_replay_play(self, event: viser.GuiEvent) -> None:
        with self._lock:
            self._replay_playing = not self._replay_playing

    def _on_replay_time(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return  # the UI thread moved it while playing
        with self._lock:
            self._replay_t = float(self.replay_time.value)
            self._replay_playing = False

    def _on_replay_live(self, event: viser.GuiEvent) -> None:
        self._end_replay()

    def _end_replay(self) -> None:
        with self._lock:
            was = self._replay is not None
            self._replay = None
        if was:
            for control in (self.replay_play, self.replay_time, self.replay_live):
                control.disabled = True
            self.replay_md.content = ""
            self._seq = 0  # redraw the live scene
            self._fixtures_drawn = None
            self._trace.clear()

    # ------------------------------------------------------------------ events (the station's thread)
    def _on_event(self, kind: str, payload: Mapping[str, Any]) -> None:
        if kind in ("finished", "aborted", "fatal", "gone"):
            self._driver = None
            self.estop_button.visible = False
        if kind == "started":
            settings = payload["settings"]
            self._driver = payload.get("client") if settings.operator == "person" else None
            self._told_watching.clear()
            self._start_ghost(settings, payload.get("client"))
            self.estop_button.visible = True
            self._trace.clear()
            self._show_settings(settings)
            self.workload.close()
            self._tell_all(
                "Trial started",
                f"trial {payload['trial_id']}: benchmark {settings.benchmark}, "
                f"assistance {'on' if settings.assist else 'off'}, {settings.trainee}",
                color="blue",
            )
        elif kind == "prepared":
            settings = payload["settings"]
            self._trace.clear()
            mapping = GizmoMapping.of_spec(settings.spec(), settings.motion_scaling)
            self.gizmo.position = tuple(mapping.p_world_tcp0)
            self.gizmo.wxyz = _wxyz(mapping.R_world_tcp0)
            p0 = mapping.p_world_tcp0
            self._hand_sent = _HandInput(
                p_world=(float(p0[0]), float(p0[1]), float(p0[2])),
                wxyz_world=_wxyz(mapping.R_world_tcp0),
                grip=float(self.grip.value),
                clutch=bool(self.clutch.value),
            )
        elif kind == "finished":
            summary = payload["summary"]
            self._last_result = summary
            self.results_md.content = _results_markdown(payload["trial_id"], summary)
            person = summary.get("operator") == "person"
            if person:
                self.workload.open(payload["trial_id"])
            self._tell_all(
                "Trial ended", f"trial {payload['trial_id']}: {summary['outcome']} after {summary['duration_s']:.1f} s", color="green"
            )
            self._refresh_session()
            self._refresh_replay_choices()
        elif kind == "aborted":
            if payload["status"] == "complete":  # outcome aborted (TrialLoop.abort): the summary and series up to the abort
                stored = "It is stored as aborted, with this reason and its series up to then."
            elif payload["status"] == "incomplete":
                stored = "It is stored as incomplete, with this reason."
            else:
                stored = (
                    "The trial store could not record that: the trial stays marked running until twinscope serve "
                    "stops; the next command that opens the store marks it incomplete."
                )
            self.results_md.content = (
                f"Trial {payload['trial_id']} aborted at {payload['t']:.1f} s: {html.escape(payload['reason'])}. {stored}"
            )
            self._tell_all("Trial aborted", f"trial {payload['trial_id']}: {payload['reason']}", color="yellow")
            self._refresh_session()
        elif kind == "refused":
            self._tell(payload.get("client"), "Refused", payload["message"])
        elif kind in ("fatal", "gone"):
            self._tell_all("Simulation stopped", payload.get("message", kind) + "; restart twinscope serve", color="red")
            self.status.content = f"**Simulation stopped**: {html.escape(payload.get('message', kind))}"

    def _show_settings(self, settings: StationSettings) -> None:
        """The controls show the running trial's settings (every tab sees what runs)."""
        choice = _choice(settings.scene, settings.sct)
        if choice not in self.choices:  # started with settings the panel does not offer (a script's)
            self.choices = (*self.choices, choice)
            self.scene_choice.options = tuple(c.label for c in self.choices)
        self.scene_choice.value = choice.label
        self.benchmark.value = str(settings.benchmark)
        self.assist.value = "on" if settings.assist else "off"
        self.operator.value = ME if settings.operator == "person" else settings.trainee
        if settings.operator == "person":
            self.name.value = settings.trainee
        self.group.value = settings.group
        self.seed.value = settings.seed
        self.time_limit.value = settings.limit_s

    def _refresh_session(self) -> None:
        try:
            with TrialStore.open(self.store_dir) as store:
                records = store.trials(session_id=self.station.session_id, status=None)
        except TwinscopeError as exc:
            self.session_md.content = f"The trial store cannot be read: {html.escape(str(exc))}"
            return
        self.session_md.content = _session_markdown(self.station.session_id, records)
        self._refresh_trainees()

    # ------------------------------------------------------------------ trainees, progress, expert ghost
    def _refresh_trainees(self) -> None:
        """The store's trainees in the trial tab's and the progress tab's dropdowns; the progress shown again."""
        try:
            with TrialStore.open(self.store_dir) as store:
                self._known = known_trainees(store)
        except TwinscopeError:
            return
        options = (*self._known, NEW_TRAINEE)
        if tuple(self.trainee_choice.options) != options:
            self.trainee_choice.options = options
        shown = self._known or (NO_TRAINEES,)
        if tuple(self.progress_choice.options) != shown:
            self.progress_choice.options = shown
        self._show_progress()

    def _show_progress(self) -> None:
        name = self.progress_choice.value
        if name == NO_TRAINEES:
            return
        try:
            progress = trainee_progress(self.store_dir, name)
        except TwinscopeError as exc:
            self.progress_md.content = f"The trial store cannot be read: {html.escape(str(exc))}"
            return
        self._progress = progress
        self.progress_md.content = progress_markdown(progress)
        self.progress_image.image = learning_curves_image(progress)
        self.progress_image.visible = bool(progress.trials)
        self.expert_button.disabled = progress.last is None

    def _on_record_expert(self, event: viser.GuiEvent) -> None:
        last = self._progress.last if self._progress is not None else None
        if last is None:
            return
        if self.station.phase != "idle":
            self._tell(event.client, "A trial is running", "record the expert trial when it has ended", color="yellow")
            return
        self.expert_button.disabled = True
        self._tell(event.client, "Expert trial", "running the scripted expert headless; it is stored in a session of its own", color="blue")

        def record() -> None:
            try:
                trial_id = record_expert_trial(self.store_dir, last.scene, last.benchmark, last.assist, last.sct)
            except TwinscopeError as exc:
                self._tell(event.client, "No expert trial", str(exc))
            else:
                self._tell(event.client, "Expert trial stored", f"trial {trial_id} (scripted, synthetic)", color="green")
            self._show_progress()

        threading.Thread(target=record, name="twinscope-expert", daemon=True).start()

    def _start_ghost(self, settings: StationSettings, client: int | None) -> None:
        """The expert ghost of a person's trial starting now, if asked for and one is stored (station's thread)."""
        with self._lock:
            self._ghost = None
        if not self.ghost_box.value or settings.operator != "person":
            return
        try:
            trial_id = ghost_trial(self.store_dir, settings.scene, settings.benchmark, settings.assist)
            if trial_id is None:
                self._tell(client, "No expert ghost", "no stored expert trial of this task: record one in the Progress tab", color="yellow")
                return
            replay = _Replay(self.store_dir, trial_id)
        except TwinscopeError as exc:
            self._tell(client, "No expert ghost", str(exc), color="yellow")
            return
        with self._lock:
            self._ghost = (ExpertGhost(replay), replay)

    def _draw_ghost(self, snapshot: Snapshot) -> None:
        """The expert's instrument at the running trial's time (UI thread, in ``server.atomic()``); removed when no ghost."""
        ghost = self._ghost if snapshot.phase == "running" else None
        drawn = self._ghost_drawn
        if drawn is not None and (ghost is None or drawn[0] != ghost[0].trial_id):
            drawn[1].remove()
            self._ghost_drawn = drawn = None
        if ghost is None:
            return
        expert, replay = ghost
        if drawn is None:
            root = self.server.scene.add_frame("/expert_ghost", show_axes=False)
            robot = _Robot(
                self.server.scene,
                replay.robot,
                replay.scene.robot.urdf_path,
                "/expert_ghost",
                opacity=GHOST_OPACITY,
                from_frame=replay.scene.robot.shaft_frame,
            )
            self._ghost_drawn = drawn = (expert.trial_id, root, robot)
        drawn[2].update(expert.pose_at(snapshot.t).q)

    # ------------------------------------------------------------------ the UI thread
    def run(self) -> None:
        """Until :meth:`stop`: draw the newest snapshot (or the replay) at UI_RATE_HZ."""
        period = 1.0 / UI_RATE_HZ
        next_time = time.perf_counter()
        last = time.perf_counter()
        while not self._stop.is_set():
            now = time.perf_counter()
            try:
                self._ui_step(now, now - last)
            except Exception as exc:
                print(f"twinscope serve: UI update failed: {type(exc).__name__}: {exc}", file=sys.stderr)
            last = now
            next_time += period
            delay = next_time - time.perf_counter()
            if delay < 0:
                next_time = time.perf_counter()
            else:
                self._stop.wait(delay)

    def stop(self) -> None:
        self._stop.set()

    def _ui_step(self, now: float, elapsed: float) -> None:
        if now - self._last_replay_list >= REPLAY_LIST_EVERY_S:
            self._last_replay_list = now
            self._refresh_replay_choices()
        with self._lock:
            replay = self._replay
            if replay is not None and self._replay_playing:
                speed = float(self.replay_speed.value.rstrip("x"))
                self._replay_t = min(replay.duration, self._replay_t + elapsed * speed)
                if self._replay_t >= replay.duration:
                    self._replay_playing = False
            replay_t = self._replay_t
        if replay is not None:
            frame = replay.frame(replay_t)
            active = replay.fixtures_at(frame.t)
            with self.server.atomic():
                self._show_scene(replay.record.scene)
                key: tuple[Any, ...] = ("replay", replay.trial_id, active.t)
                if key != self._fixtures_drawn:
                    self._fixtures_drawn = key
                    self._draw_fixtures(active.fixtures)
                self._draw(frame, person=False, mapping=replay.mapping)
            if now - self._last_trace >= 1.0 / TRACE_RATE_HZ:
                self._last_trace = now
                self._draw_trace()
                self.replay_time.value = round(replay_t, 2)
                self.state_md.content = (
                    f"Replay of trial {replay.trial_id} · t **{frame.t:.2f} s** · SCT **{active.sct}** · "
                    f"state **{frame.state}**\n\nActive fixtures: {', '.join(active.names) or 'none'}"
                )
            return
        snapshot = self.station.snapshot(self._seq)
        if snapshot is not None:
            self._seq = snapshot.seq
            self._snapshot = snapshot
            person = snapshot.settings.operator == "person" and snapshot.phase in ("prepared", "running")
            frame = _frame_of(snapshot)
            with self.server.atomic():
                self._show_scene(snapshot.settings.scene)
                key = ("live", snapshot.fixtures_key)
                if key != self._fixtures_drawn:
                    self._fixtures_drawn = key
                    self._draw_fixtures(snapshot.fixtures)
                self._draw(frame, person=person, mapping=snapshot.mapping)
                self._draw_ghost(snapshot)
            if snapshot.trial_id != self._plot_trial:
                self._plot_trial = snapshot.trial_id
                self._plot.clear()
            if snapshot.phase == "running":
                self._plot.append((snapshot.t, snapshot.fixture_force_N, 1e3 * snapshot.distance_to_target_m))
                while self._plot and self._plot[0][0] < snapshot.t - PLOT_SECONDS:
                    self._plot.popleft()
        if now - self._last_trace >= 1.0 / TRACE_RATE_HZ:
            self._last_trace = now
            self._draw_trace()
        if now - self._last_panel >= 1.0 / PANEL_RATE_HZ and self._snapshot is not None:
            self._last_panel = now
            self._draw_panels(self._snapshot)

    def _draw_panels(self, s: Snapshot) -> None:
        phase = {"prepared": "ready", "running": "running", "finished": "finished", "aborted": "aborted"}[s.phase]
        if s.paused and s.phase == "running":
            phase = "paused"
        who = s.settings.trainee + (" (you)" if s.settings.operator == "person" else " (scripted)")
        clients = len(self.server.get_clients())
        step = f"ring {s.step_index + 1} of {s.steps_total} ({html.escape(s.ring)} onto {html.escape(s.goal_pin)})"
        status = (
            f"**{phase}** · trial {s.trial_id if s.trial_id is not None else '-'} · "
            f"{html.escape(assets.shown('scene', s.settings.scene))} benchmark {s.settings.benchmark} · {step} · "
            f"assistance {'on' if s.settings.assist else 'off'} · {html.escape(who)} · session {self.station.session_id} · "
            f"{clients} browser{'s' if clients != 1 else ''}"
        )
        _set(self.status, status)
        outcome = f" · outcome **{s.outcome}**" if s.outcome else ""
        fixtures = ", ".join(s.active_fixtures) or "none"
        _set(
            self.state_md,
            f"SCT **{s.sct}** · state **{s.state}** · t {s.t:.1f} s{outcome}\n\nActive fixtures: {fixtures}"
            + (" · clutch pressed" if s.clutched else ""),
        )
        rows = "\n".join(f"| {name} | {t:.2f} |" for name, t in s.visited)
        _set(self.timeline_md, f"| state visited | entered [s] |\n|---|---|\n{rows}")
        r = s.rate
        if s.phase == "running" or r.hz > 0:
            _set(
                self.rate_md,
                f"Loop {r.hz:.0f} Hz · period p50 {r.period_us_p50 / 1e3:.3f} ms, p99 {r.period_us_p99 / 1e3:.3f} ms · "
                f"tick p99 {r.tick_us_p99 / 1e3:.3f} ms · overruns {r.overruns} · slips {r.slips} · {r.scheduling}",
            )
        else:
            _set(self.rate_md, f"Loop idle · {self.station.scheduling}")
        if self._plot:
            data = np.array(self._plot)
            self.plot.data = (data[:, 0], data[:, 1], data[:, 2])


def _set(handle: Any, content: str) -> None:
    if handle.content != content:
        handle.content = content


def _results_markdown(trial_id: int, summary: Mapping[str, Any]) -> str:
    skills = summary["skills"]
    rows = "\n".join(
        f"| {skill} | {v['duration_s']:.1f} | {v['force_sum']:.1f} | {v['torque_sum']:.2f} |"
        for skill, v in skills.items()
        if v["duration_s"] > 0
    )
    failures = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in summary["failures"].items())
    workload = summary.get("workload")
    if summary.get("operator") == "person":
        rated = "rate it below (Workload rating)"
    else:
        rated = f"{workload:.1f} of 20 (modelled, synthetic)" if workload is not None else "-"
    return (
        f"**Trial {trial_id}: {summary['outcome']}** after {summary['duration_s']:.1f} s, "
        f"{summary['steps_placed']} of {summary['steps_total']} rings placed\n\n"
        f"| skill | duration [s] | deviation force sum [N] | torque sum [N m] |\n|---|---|---|---|\n{rows}\n\n"
        f"Failures: {failures} · clutches {summary['clutch_count']} · largest rendered force {summary['max_rendered_force_N']:.2f} N"
        f" · RCM error max {summary['rcm_error_max_mm']:.3f} mm\n\nWorkload: {rated}"
    )


def _trial_label(record: TrialRecord) -> str:
    """A stored trial in a few words: scene, benchmark, assistance, who, outcome, and where it came from."""
    origin = {"browser": "station", "simulated": "simulated", "human_log": "human log replay"}[record.source]
    scene = Path(assets.shown("scene", record.scene)).stem  # a scene file by its name only
    return f"{scene} b{record.benchmark} {'on' if record.assist else 'off'} {record.trainee} {record.outcome} ({origin})"


def _session_markdown(session_id: int | None, records: Sequence[Any]) -> str:
    if not records:
        return f"Session {session_id}: no trials yet."
    lines = [
        f"Session {session_id}: {len(records)} trials",
        "",
        "| # | subject | b | assist | result | duration [s] | force sum [N] | failures | workload |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in records:
        summary = r.summary or {}
        if r.status == "complete":
            result = r.outcome
            duration = f"{summary.get('duration_s', math.nan):.1f}"
            force = sum(v.get("force_sum", 0.0) for v in summary.get("skills", {}).values())
            failures = sum(summary.get("failures", {}).get(k, 0) for k in ("grasp_failure", "drop_en_route", "dropoff_failure"))
            workload = summary.get("workload")
            shown = "-" if workload is None else f"{workload:.0f}" + (" (model)" if summary.get("workload_synthetic") else "")
            lines.append(
                f"| {r.trial_id} | {html.escape(r.trainee)} | {r.benchmark} | {'on' if r.assist else 'off'} | {result} | "
                f"{duration} | {force:.0f} | {failures} | {shown} |"
            )
        else:
            note = html.escape((r.status_note or r.status)[:60])
            lines.append(
                f"| {r.trial_id} | {html.escape(r.trainee)} | {r.benchmark} | {'on' if r.assist else 'off'} | {r.status}: {note} | | | | |"
            )
    return "\n".join(lines)


# ---------------------------------------------------------------------------------- serve


def start_viser(host: str, port: int, token: str | None = None) -> viser.ViserServer:
    """A viser server; its banner goes to stderr (stdout stays for what the command prints, e.g. --json).

    `token`: every HTTP request and websocket handshake must carry it (``?token=`` or the cookie
    :func:`~twinscope.app.station.access.cookie_name` that the first good request sets); a request
    without it gets 403. None: no check (loopback).
    """
    with contextlib.redirect_stdout(sys.stderr):
        if token is None:
            return viser.ViserServer(host=host, port=port, verbose=False)
        return _viser_with_token(host, port, token)


_SERVE_LOCK = threading.Lock()


def _viser_with_token(host: str, port: int, token: str) -> viser.ViserServer:
    """viser.ViserServer whose websockets server checks the token before viser sees a request.

    viser (checked with viser 1.1.1 and websockets 16.1.1, both pinned in constraints.txt) has no
    hook for its HTTP requests or websocket handshakes: ``WebsockServer._background_worker`` passes
    its own ``process_request`` closure to ``websockets.asyncio.server.serve``. So while the server
    starts (``ViserServer.__init__`` returns once the socket is bound), that one function is wrapped
    to put :func:`_token_gate` in front of viser's ``process_request``, then restored. If viser did
    not call it, the server is stopped and serving refused: it never listens unchecked.
    """
    import websockets.asyncio.server as ws_server

    real_serve = ws_server.serve
    gated = []

    def serve_gated(*args: Any, process_request: Any = None, **kwargs: Any) -> Any:
        gated.append(process_request)
        return real_serve(*args, process_request=_token_gate(token, process_request), **kwargs)

    with _SERVE_LOCK:
        ws_server.serve = serve_gated  # type: ignore[assignment]
        try:
            server = viser.ViserServer(host=host, port=port, verbose=False)
        finally:
            ws_server.serve = real_serve
    if not gated:
        server.stop()
        raise ServeError(
            f"this viser ({viser.__version__}) cannot be given the access check; serve on 127.0.0.1 or install the pinned viser"
        )
    return server


def _token_gate(token: str, inner: Any) -> Any:
    """A websockets ``process_request``: 403 without the token, else `inner` (viser's), whose page response sets the cookie."""
    from websockets.http11 import Request, Response

    async def process_request(connection: Any, request: Request) -> Response | None:
        cookie = cookie_name(connection.local_address[1])
        given, in_query = request_token(request.path, request.headers.get_all("Cookie"), cookie)
        if not token_matches(given, token):
            problem = "missing" if given is None else "wrong"
            return connection.respond(
                403, f"twinscope serve: the access token is {problem}; open the address twinscope serve printed (with ?token=...)\n"
            )
        response = inner(connection, request) if inner is not None else None
        if inspect.isawaitable(response):
            response = await response
        if response is not None and in_query:
            response.headers["Set-Cookie"] = f"{cookie}={token}; Path=/; HttpOnly; SameSite=Strict"
        return response

    return process_request


def stop_viser(server: viser.ViserServer) -> None:
    """Stop the server; its "Server stopped" is dropped (a stopped command says one line of its own)."""
    with contextlib.redirect_stdout(io.StringIO()):
        server.stop()


def check_port(host: str, port: int) -> None:
    """ServeError if (host, port) cannot be bound (viser would silently take the next port)."""
    if not 0 <= port <= 65535:
        raise ServeError(f"--port {port} is no port; valid ports are 0 (any free one) to 65535")
    if port == 0:
        return
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise ServeError(f"cannot resolve the host {host!r}: {exc}") from None
    family, _, _, _, address = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the web server binds
        try:
            probe.bind(address)
        except OSError as exc:
            raise ServeError(f"port {port} on {host} is in use ({exc.strerror}); another twinscope serve? choose one with --port") from None


def serve(
    host: str = "127.0.0.1",
    port: int = 8080,
    store: Path = Path("twinscope-data"),
    *,
    realtime: bool = True,
    scene: str = "dlr",
    sct: str | None = None,
    device: DeviceChoice | None = None,
    token: str | None = None,
) -> int:
    """Run the station until SIGINT (Ctrl-C) or SIGTERM; a trial still running then is stored as aborted.

    Returns the exit code: 130 / 143 after the signal (:mod:`twinscope.app.stops`), after one line saying what was stored.

    `scene` (a shipped name or a path) and `sct` (an SCT set's name or folder; None: the scene's) are
    what the station shows first; the panel offers them and the shipped scenes. `token`: the access
    token to require (None: a new one on any host but loopback's names, none on those; see
    :mod:`twinscope.app.station.access`); the address printed carries it.
    """
    store = Path(store)
    first = StationSettings().on_scene(scene, sct)  # a bad scene or SCT set stops here, before anything starts
    check_port(host, port)
    token = station_token(host, token)  # a bad --token stops here too
    TrialStore.open(store).close()  # StoreError (not writable, not a store) before anything starts
    if device is not None and device.backend == "network" and token is not None:
        device = replace(device, token=token)  # the network device's datagrams carry the page's token too
    stops.install()
    station = Station(store, realtime=realtime, settings=first, device=device)
    server = None
    ui = None
    running = None  # the trial running when the station stopped
    try:
        server = start_viser(host, port, token)
        bound = server.get_port()
        if port != 0 and bound != port:
            raise ServeError(f"port {port} on {host} is in use; another twinscope serve? choose one with --port")
        shown = "127.0.0.1" if host in ("0.0.0.0", "::") else host
        cached = kernels_cached()
        preparing = server.gui.add_markdown(PREPARING if not cached else "**Preparing the simulation** (a few seconds)")
        notice = compile_notice("serve", cached)
        if notice is not None:
            query = f"?token={token}" if token is not None else ""
            print(f"{notice}; http://{shown}:{bound}/{query} says so until the station is ready", file=sys.stderr, flush=True)
        station.open()  # the simulation process warms up (compiles, on a fresh install) while the page shows `preparing`
        preparing.remove()
        ui = StationUi(server, station, store, first.scene, first.sct)
        held = f"a person's trials driven by {station.device}, " if station.device else ""
        query = f"?token={token}" if token is not None else ""
        print(
            f"twinscope serve: open http://{shown}:{bound}/{query} in a browser (session {station.session_id}, store {store}, "
            f"scene {assets.shown('scene', first.scene)}, {held}"
            f"simulation: {station.scheduling}); Ctrl-C to stop",
            flush=True,
        )
        if needs_token(host):
            print(f"twinscope serve: warning: {NOT_AUTHENTICATED}", flush=True)
        with stops.polled(ui.stop):  # SIGINT, SIGTERM: the UI loop ends, then the station (a running trial stored as aborted)
            ui.run()
        snapshot = station.snapshot()
        running = snapshot.trial_id if snapshot is not None and snapshot.phase == "running" else None
    finally:
        with stops.polled():  # a second signal does not cut the shutdown short
            if ui is not None:
                ui.stop()
            station.close()
            if server is not None:
                stop_viser(server)
    stop = stops.received()
    stored = "no trial was running"
    if running is not None:
        with TrialStore.open(store) as opened:
            record = opened.trial(running)
        stored = f"trial {running} stored as {record.outcome or record.status}"
    print(f"twinscope serve: stopped ({stop.name if stop is not None else 'asked to'}); {stored}", flush=True)
    return stop.exit_code if stop is not None else 0
