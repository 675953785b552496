"""The training station's session runner: trials in real time at 1 kHz, for the browser (`twinscope serve`).

:class:`Station` runs one trial at a time through the one trial loop
(:class:`~twinscope.app.trials.trial.TrialLoop`), paced to the wall clock, and stores it exactly as
``twinscope trial`` stores it. The browser side (:mod:`twinscope.app.station.page`) only reads
snapshots and sends requests.

Processes and threads
---------------------
The simulation runs in a process of its own (:func:`_sim_main`, one thread), with real-time
scheduling (``SCHED_FIFO``) where the system allows it. Three channels connect it to the server:

- requests, server -> simulation: a pipe, polled once per tick;
- snapshots, simulation -> server: a seqlock slot in shared memory (:class:`SnapshotSlot`). The
  simulation writes a :class:`Snapshot` every :data:`SNAPSHOT_EVERY` ticks and never waits for a
  reader; a reader takes the newest whole one. The numbers (poses, forces, the loop's rate) go as
  one float64 vector; the rest (phase, state, fixtures) is pickled only when it changes;
- events, simulation -> server: a pipe of rare, small messages (ready, started, finished, ...).

Pacing: :class:`~twinscope.app.trials.pacing.Pacer`. A due snapshot (:class:`SnapshotSchedule`)
waits for a tick that leaves :data:`PUBLISH_SLACK_S` before the next deadline, and the cyclic garbage
collector is off during a trial. With a haptic device (network, sigma7), a period longer than the
device's ``[safety] stall_after`` aborts the trial (the force is cut on that tick).

A person holds the handle through :class:`BrowserHand`: the browser's transform gizmo is the hand's
intent, mapped into the device frame by :class:`GizmoMapping`, and the hand's impedance turns it into
a wrench on the virtual device: the scripted trainee's law (:class:`~twinscope.app.operator.hand.HandImpedance`)
with the stiffness and damping of a trainee preset's hand. Fixture forces therefore move the handle
away from the gizmo, and so the instrument: what the person feels, they see.

Legend: p_* positions [m], R_* rotations, world frame unless named; ``device`` is the haptic device's
base frame, ``handle`` its handle, ``gizmo`` the browser's transform gizmo (drawn in world).
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
import math
import multiprocessing
import multiprocessing.connection
import os
import pickle
import select
import signal
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np

from twinscope.app import stops
from twinscope.app.devices.choice import DeviceChoice
from twinscope.app.devices.interface import OperatorDevice
from twinscope.app.devices.simulated import SimulatedDevice
from twinscope.app.operator.device import DeviceParameters, DeviceState, VirtualDevice, load_device
from twinscope.app.operator.hand import HandImpedance
from twinscope.app.operator.teleop import TeleopParameters, load_teleop
from twinscope.app.operator.trainee import Observation, OperatorAction, TraineeParameters, trainee_presets
from twinscope.app.trials.pacing import PERIOD_S, LoopRate, Pacer, raise_priority, stall_reason
from twinscope.app.trials.store import StoreError, TrialHandle, TrialStore
from twinscope.app.trials.trainees import trainee_name
from twinscope.app.trials.trial import TrialLoop, TrialSpec, begin_stored_trial, skill_metrics, warm_up
from twinscope.scope.sct import load_benchmarks
from twinscope.twin.errors import TwinscopeError, UnknownNameError
from twinscope.twin.odt import INSTRUMENT
from twinscope.twin.scene import load_scene
from twinscope.twin.spatial import clamp, log3, rotation_from_quat_wxyz, rotation_from_vector

__all__ = [
    "BrowserHand",
    "GizmoMapping",
    "NumbersLayout",
    "Snapshot",
    "SnapshotSchedule",
    "SnapshotSlot",
    "Station",
    "StationError",
    "StationSettings",
]

SNAPSHOT_EVERY = 20  # ticks per snapshot (50 Hz)
PUBLISH_SLACK_S = 4e-4  # a due snapshot is written after a tick that leaves this long before the next deadline [s]
RATE_EVERY_S = 0.5  # the shown loop rate is measured again this often [s]
SNAPSHOT_CAPACITY = 1 << 20  # bytes of the shared snapshot slot's pickled part
MAX_RINGS = 64  # rings a snapshot carries the poses of (the shared slot's numbers are sized for them)
_ZERO6 = np.zeros(6)
HAND_FILTER_TAU_S = 0.04  # the gizmo arrives at 30-60 Hz in steps; the hand's intent follows it smoothly [s]
DEVICE_CONNECT_S = 10.0  # a person's trial with the network device waits this long for it, then is refused [s]
IDLE_REPLY_S = 0.01  # between trials the network device is answered (force zero, state idle) this often [s]
READY_TIMEOUT_S = 120.0  # the simulation process loads the twins within this [s]
Phase = Literal["prepared", "running", "finished", "aborted"]
OperatorKind = Literal["scripted", "person"]
Group = Literal["test", "control"]


class StationError(TwinscopeError):
    """The station cannot do what was asked (bad settings, a trial already running, the simulation gone)."""


# --------------------------------------------------------------------------------- settings


@dataclass(frozen=True, kw_only=True)
class StationSettings:
    """What the next trial is, as chosen in the browser; validated like a trial spec.

    ``scene`` and ``sct`` as in :class:`~twinscope.app.trials.trial.TrialSpec` (a path is kept
    absolute); ``time_limit_s`` None: the spec's default for the scene's task.
    """

    benchmark: int = 2  # a benchmark (task) of the SCT set
    assist: bool = True
    operator: OperatorKind = "scripted"
    trainee: str = "intermediate"  # the scripted preset, or the person's name
    group: Group = "test"  # of the subject in this session's study (the report splits by it)
    seed: int = 0
    time_limit_s: float | None = None  # [s]
    motion_scaling: float = 1.0  # person: instrument motion per gizmo motion [-]
    hand: str = "intermediate"  # person: the trainee preset whose hand impedance the gizmo acts through
    scene: str = "dlr"  # a shipped scene's name or a scene file's path
    sct: str | None = None  # an SCT set's name or folder (None: the one the scene names)

    def __post_init__(self) -> None:
        if self.operator not in get_args(OperatorKind):
            raise UnknownNameError("operator", str(self.operator), list(get_args(OperatorKind)))
        if self.group not in get_args(Group):
            raise UnknownNameError("group", str(self.group), list(get_args(Group)))
        if self.operator == "person":
            object.__setattr__(self, "trainee", trainee_name(self.trainee))
        if not (isinstance(self.motion_scaling, (int, float)) and 0.1 <= self.motion_scaling <= 4.0):
            raise StationError(f"motion scaling must be in [0.1, 4], got {self.motion_scaling!r}")
        if self.hand not in trainee_presets():
            raise UnknownNameError("hand preset", self.hand, trainee_presets())
        spec = self.spec()  # the trial spec checks scene, SCT set, benchmark, preset, seed and time limit
        rings = len(load_scene(spec.scene).rings)
        if rings > MAX_RINGS:
            raise StationError(f"scene {spec.scene} has {rings} rings; the station shows at most {MAX_RINGS} (runner.MAX_RINGS)")
        object.__setattr__(self, "scene", spec.scene)
        object.__setattr__(self, "sct", spec.sct)
        object.__setattr__(self, "time_limit_s", spec.limit_s)

    def on_scene(self, scene: str, sct: str | None) -> StationSettings:
        """These settings on another scene and SCT set: the same benchmark if the set has it, else its first; its default time limit."""
        benchmarks = load_benchmarks(sct if sct is not None else load_scene(scene).info.sct)
        benchmark = self.benchmark if self.benchmark in benchmarks else min(benchmarks)
        return replace(self, scene=scene, sct=sct, benchmark=benchmark, time_limit_s=None)

    @property
    def limit_s(self) -> float:
        """The time limit [s] (set by __post_init__)."""
        assert self.time_limit_s is not None
        return self.time_limit_s

    def spec(self) -> TrialSpec:
        """The trial spec of these settings (a person: operator 'person', trainee = the name)."""
        return TrialSpec(
            benchmark=self.benchmark,
            assist=self.assist,
            trainee=self.trainee,
            seed=self.seed,
            operator=self.operator,
            scene=self.scene,
            sct=self.sct,
            time_limit_s=self.time_limit_s,
        )


# --------------------------------------------------------------------------------- the hand


@dataclass(frozen=True, kw_only=True, eq=False)
class GizmoMapping:
    """Where the hand on the device handle is drawn in the scene: the device frame around the start TCP.

    p_world = p_world_tcp0 + scale R_world_device p_device, R_world = R_world_device R_device R_device_world R_world_tcp0,
    with scale = teleop motion scaling / station motion scaling, so the instrument moves
    ``motion_scaling`` times as far as the gizmo (1: it follows the gizmo until the first clutch).
    At the start the gizmo is the TCP; the handle's rest pose is the device frame's origin.
    """

    p_world_tcp0: np.ndarray  # (3,) [m]
    R_world_tcp0: np.ndarray  # (3, 3)
    R_world_device: np.ndarray  # (3, 3) the teleoperation's hand-eye rotation
    scale: float  # world metres of gizmo per device metre of handle [-]
    workspace_radius: float  # of the device [m], device frame

    @classmethod
    def of_spec(cls, spec: TrialSpec, motion_scaling: float) -> GizmoMapping:
        """The mapping of a trial: its scene's start TCP (where the trial loop anchors the handle's rest pose)."""
        return cls.of_names(spec.scene, spec.teleop, spec.device, motion_scaling)

    @classmethod
    def of_names(cls, scene: str, teleop: str, device: str, motion_scaling: float) -> GizmoMapping:
        T = load_scene(scene).start.T_world_tcp
        mapping = load_teleop(teleop)
        return cls(
            p_world_tcp0=T[:3, 3].copy(),
            R_world_tcp0=T[:3, :3].copy(),
            R_world_device=mapping.R_world_device.copy(),
            scale=mapping.motion_scaling / motion_scaling,
            workspace_radius=load_device(device).translation.workspace_radius,
        )

    def to_device(self, p_world: np.ndarray, R_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A gizmo pose in world -> the hand's pose in the device frame."""
        R_dw = self.R_world_device.T
        p = R_dw.dot(np.asarray(p_world, dtype=float) - self.p_world_tcp0) / self.scale
        R = R_dw.dot(R_world).dot(self.R_world_tcp0.T).dot(self.R_world_device)
        return p, R

    def to_world(self, T_device_handle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The handle's pose (device frame) -> where it is drawn in world."""
        R_wd = self.R_world_device
        p = self.p_world_tcp0 + self.scale * R_wd.dot(T_device_handle[:3, 3])
        R = R_wd.dot(T_device_handle[:3, :3]).dot(R_wd.T).dot(self.R_world_tcp0)
        return p, R

    def vector_to_world(self, v_device: np.ndarray) -> np.ndarray:
        """A force or displacement in device axes -> world axes (no scaling)."""
        return self.R_world_device.dot(v_device)


class BrowserHand:
    """An operator (``reset``/``step``) driven by the browser: gizmo pose, grip and clutch -> the hand's wrench.

    The hand pushes through the scripted trainee's impedance law (:class:`~twinscope.app.operator.hand.HandImpedance`)
    with the stiffness and damping of a trainee preset. The intent is the newest gizmo pose through
    :class:`GizmoMapping`, low-passed with :data:`HAND_FILTER_TAU_S` (the gizmo comes in steps at
    the browser's rate). Grip: 0 open (the teleoperation's fully-open device
    angle) .. 1 closed (the device's closed end stop: a firm squeeze).
    """

    def __init__(
        self, hand: TraineeParameters, device: DeviceParameters, teleop: TeleopParameters, mapping: GizmoMapping, dt: float
    ) -> None:
        self._hand = HandImpedance.of(hand)
        self.mapping = mapping
        self.dt = dt
        self._grip_open = teleop.device_grip_open
        self._grip_closed = device.grip.angle_min
        self._alpha = 1.0 - math.exp(-dt / HAND_FILTER_TAU_S)
        self._target_p = np.zeros(3)
        self._target_R = np.eye(3)
        self._target_grip = 0.0
        self.clutch = False
        self._p = np.zeros(3)
        self._v = np.zeros(3)
        self._R = np.eye(3)
        self._g = self._grip_open
        self._g_rate = 0.0
        self.inputs = 0  # gizmo updates received

    def set_input(self, p_world_gizmo: np.ndarray, wxyz_world_gizmo: tuple[float, ...], grip: float, clutch: bool) -> None:
        """The browser's newest hand: gizmo pose (world), grip 0 (open) .. 1 (closed), clutch pressed."""
        p = np.asarray(p_world_gizmo, dtype=float)
        if p.shape != (3,) or not np.isfinite(p).all() or not all(math.isfinite(x) for x in wxyz_world_gizmo):
            return  # a malformed browser message moves nothing
        self._target_p, self._target_R = self.mapping.to_device(p, rotation_from_quat_wxyz(wxyz_world_gizmo))
        self._target_grip = clamp(float(grip), 0.0, 1.0)
        self.clutch = bool(clutch)
        self.inputs += 1

    def reset(self, observation: Observation, device_state: DeviceState) -> OperatorAction:
        """Hand on the handle where it rests; the intent starts there."""
        T = device_state.T_device_handle
        self._p = T[:3, 3].copy()
        self._target_p = self._p.copy()
        self._R = T[:3, :3].copy()
        self._target_R = self._R.copy()
        self._g = device_state.grip_angle
        self._target_grip = (self._grip_open - self._g) / (self._grip_open - self._grip_closed)
        self._v = np.zeros(3)
        self._g_rate = 0.0
        return self.step(observation, device_state)

    def step(self, observation: Observation, device_state: DeviceState) -> OperatorAction:
        a, dt = self._alpha, self.dt
        p_new = self._p + a * (self._target_p - self._p)
        self._v = (p_new - self._p) / dt
        self._p = p_new
        self._R = self._R.dot(rotation_from_vector(np.multiply(a, log3(self._R.T.dot(self._target_R)))))
        g_goal = self._grip_open + self._target_grip * (self._grip_closed - self._grip_open)
        g_new = self._g + a * (g_goal - self._g)
        self._g_rate = (g_new - self._g) / dt
        self._g = g_new
        wrench, grip_force = self._hand.push(self._p, self._v, self._R, self._g, self._g_rate, device_state)
        return OperatorAction(wrench, grip_force, self.clutch)


# --------------------------------------------------------------------------------- pacing


class SnapshotSchedule:
    """When the simulation writes a snapshot: every ``every`` ticks, after a tick that leaves time.

    A due snapshot waits for a tick that leaves ``slack_s`` before the next deadline (the heavy
    ticks, where SCOPE, the recorder and the semantic checks coincide, do not), for ``every`` - 1
    ticks at most; the schedule stays on its grid, so a snapshot still comes every ``every`` ticks
    on average. Asked after every tick.
    """

    def __init__(self, every: int = SNAPSHOT_EVERY, slack_s: float = PUBLISH_SLACK_S) -> None:
        self.every, self.slack_s = every, slack_s
        self._due = every  # the tick count at which the next snapshot is due

    def due(self, ticks: int, time_left_s: float) -> bool:
        """Whether to write a snapshot now, after tick number `ticks`, with `time_left_s` before the next deadline."""
        if ticks < self._due:
            return False
        if time_left_s < self.slack_s and ticks < self._due + self.every - 1:
            return False
        self._due += self.every
        return True


# --------------------------------------------------------------------------------- snapshots


@dataclass(frozen=True, kw_only=True, eq=False)
class Snapshot:
    """What the browser draws of one moment; immutable, made by the simulation, read by the UI thread."""

    seq: int
    phase: Phase
    paused: bool
    settings: StationSettings
    trial_id: int | None
    t: float  # simulation time [s]
    outcome: str | None
    q: np.ndarray  # the robot twin's joint positions [rad]
    T_world_tcp: np.ndarray
    gripper_angle: float  # [rad]
    T_world_rings: dict[str, np.ndarray]  # every ring of the scene, by name
    T_device_handle: np.ndarray
    device_grip: float  # [rad]
    clutched: bool
    rendered_wrench_device: np.ndarray  # (6,) what the device renders, device axes [N, N m]
    computed_wrench_tcp: np.ndarray  # (6,) the fixtures' wrench at the TCP, world axes, rendered or not [N, N m]
    contact_wrench_tcp: np.ndarray  # (6,) ring on the jaws about the TCP, world axes [N, N m]
    sct: str
    state: str
    step_index: int  # the task's step under way (0: the first of the scene's [[roles.steps]])
    steps_total: int
    ring: str  # the step's ring
    goal_pin: str  # the step's goal pin
    visited: tuple[tuple[str, float], ...]  # (state, entry time [s])
    active_fixtures: tuple[str, ...]  # names in the SCT file
    fixtures: tuple[Any, ...]  # the active fixtures' parameter objects (fixtures/params.py, fixtures/paths.py)
    fixtures_key: int  # changes whenever the active fixture set does
    mapping: GizmoMapping
    distance_to_target_m: float  # pick: TCP to the ring's centre; later: the ring's centre to the goal pin's top
    fixture_force_N: float  # |computed force at the TCP|
    hand_inputs: int  # gizmo updates the simulation has taken
    rate: LoopRate
    wall_s: float  # time.time() when taken [s]


# The numbers of a snapshot that change every tick: one float64 vector (no pickling), these fields
# first, then one pose per ring of the scene (NumbersLayout).
_NUMERIC_FIELDS: tuple[tuple[str, int], ...] = (
    ("t", 1),
    ("q", 16),  # the first nq entries
    ("T_world_tcp", 16),
    ("gripper_angle", 1),
    ("T_device_handle", 16),
    ("device_grip", 1),
    ("clutched", 1),
    ("rendered_wrench_device", 6),
    ("computed_wrench_tcp", 6),
    ("contact_wrench_tcp", 6),
    ("distance_to_target_m", 1),
    ("fixture_force_N", 1),
    ("hand_inputs", 1),
    ("wall_s", 1),
    ("rate", 7),  # LoopRate's numbers, in _RATE_NUMBERS' order
)
_OFFSETS: dict[str, slice] = {}
_at = 0
for _name, _size in _NUMERIC_FIELDS:
    _OFFSETS[_name] = slice(_at, _at + _size)
    _at += _size
_POSE_SIZE = 16  # a 4x4 pose, row by row
NUMERIC_CAPACITY = _at + MAX_RINGS * _POSE_SIZE  # float64 numbers the shared slot holds
_MATRICES = ("T_world_tcp", "T_device_handle")
_SCALARS = ("t", "gripper_angle", "device_grip", "distance_to_target_m", "fixture_force_N", "wall_s")
_RATE_NUMBERS = ("hz", "period_us_p50", "period_us_p99", "tick_us_p50", "tick_us_p99", "overruns", "slips")


@dataclass(frozen=True, eq=False)
class NumbersLayout:
    """Where a snapshot's numbers are in its float64 vector: the fixed fields by name, then each ring's pose by the ring's name."""

    fields: Mapping[str, slice]
    rings: Mapping[str, slice]  # ring name -> its pose (16 numbers)
    size: int

    @classmethod
    def of(cls, rings: Sequence[str]) -> NumbersLayout:
        """The layout for a scene with these rings (the slot holds :data:`MAX_RINGS`; StationSettings checks the scene)."""
        start = _at
        poses = {name: slice(start + i * _POSE_SIZE, start + (i + 1) * _POSE_SIZE) for i, name in enumerate(rings)}
        return cls(fields=_OFFSETS, rings=poses, size=start + len(rings) * _POSE_SIZE)


def _rate_numbers(rate: LoopRate) -> tuple[float, ...]:
    return tuple(float(getattr(rate, name)) for name in _RATE_NUMBERS)


def _rate_of(numbers: np.ndarray, scheduling: str) -> LoopRate:
    figures = dict(zip(_RATE_NUMBERS, numbers.tolist(), strict=True))
    figures["overruns"], figures["slips"] = int(figures["overruns"]), int(figures["slips"])
    return LoopRate(**figures, scheduling=scheduling)


class SnapshotSlot:
    """Shared memory for the newest snapshot; the writer never waits, a reader retries a torn read.

    Two parts: the numbers of every tick (a float64 vector) and, rewritten only when it changes, the
    pickled rest (phase, state, fixtures). Seqlock: the writer makes the sequence number odd,
    copies, makes it even; a reader copies between two reads of the same even sequence number.
    """

    def __init__(self, capacity: int = SNAPSHOT_CAPACITY) -> None:
        context = multiprocessing.get_context("spawn")
        self.capacity = capacity
        self._seq = context.RawValue(ctypes.c_uint64, 0)
        self._numbers = context.RawArray(ctypes.c_double, NUMERIC_CAPACITY)
        self._numbers_size = context.RawValue(ctypes.c_uint64, 0)
        self._static_version = context.RawValue(ctypes.c_uint64, 0)
        self._static_size = context.RawValue(ctypes.c_uint64, 0)
        self._static = context.RawArray(ctypes.c_char, capacity)

    def write(self, numbers: np.ndarray, static: bytes | None = None) -> None:
        """Publish the numbers and, when given, a new static part."""
        if static is not None and len(static) > self.capacity:
            raise StationError(f"a snapshot's static part of {len(static)} bytes exceeds the slot's {self.capacity}")
        if len(numbers) > NUMERIC_CAPACITY:
            raise StationError(f"a snapshot's {len(numbers)} numbers exceed the slot's {NUMERIC_CAPACITY}")
        self._seq.value += 1
        ctypes.memmove(self._numbers, numbers.ctypes.data, len(numbers) * 8)
        self._numbers_size.value = len(numbers)
        if static is not None:
            ctypes.memmove(self._static, static, len(static))
            self._static_size.value = len(static)
            self._static_version.value += 1
        self._seq.value += 1

    def read(self, after: int = 0, static_version: int = 0) -> tuple[int, np.ndarray, int, bytes | None] | None:
        """(sequence number, numbers, static version, static bytes if newer than `static_version`) or None.

        None when nothing is newer than the sequence number `after`.
        """
        for _ in range(100):
            seq = self._seq.value
            if seq == after or seq == 0:
                return None
            if seq & 1:
                time.sleep(0)
                continue
            numbers = np.ctypeslib.as_array(self._numbers)[: self._numbers_size.value].copy()
            version = self._static_version.value
            static = None
            if version != static_version:
                static = ctypes.string_at(ctypes.addressof(self._static), self._static_size.value)
            if self._seq.value == seq:
                return seq, numbers, version, static
        return None


def _assemble(seq: int, numbers: np.ndarray, static: Mapping[str, Any]) -> Snapshot:
    layout: NumbersLayout = static["layout"]
    values: dict[str, Any] = {name: numbers[at] for name, at in layout.fields.items()}
    values["T_world_rings"] = {name: numbers[at].reshape(4, 4) for name, at in layout.rings.items()}
    for name in _MATRICES:
        values[name] = values[name].reshape(4, 4)
    for name in _SCALARS:
        values[name] = float(values[name][0])
    values["q"] = values["q"][: static["nq"]]
    values["clutched"] = bool(values["clutched"][0])
    values["hand_inputs"] = int(values["hand_inputs"][0])
    values["rate"] = _rate_of(values["rate"], static["scheduling"])
    fields = {k: v for k, v in static.items() if k not in ("nq", "scheduling", "layout")}
    return Snapshot(seq=seq, **values, **fields)


# --------------------------------------------------------------------------------- the simulation process


class _Simulation:
    """The simulation process's state: the prepared or running trial, the store, the channels."""

    def __init__(
        self,
        store: TrialStore,
        session_id: int,
        requests: multiprocessing.connection.Connection,
        events: multiprocessing.connection.Connection,
        slot: SnapshotSlot,
        scheduling: str,
        settings: StationSettings | None = None,
        device: OperatorDevice | None = None,
    ) -> None:
        """`settings`: of the trial shown first (None: the defaults); `device`: a person's trials use it instead of the gizmo."""
        self.store, self.session_id = store, session_id
        self.requests, self.events, self.slot = requests, events, slot
        self._requests_poll = select.poll()  # one system call a tick, without Connection.poll's selector set-up
        self._requests_poll.register(requests.fileno(), select.POLLIN)
        self.scheduling = scheduling
        self.settings = settings if settings is not None else StationSettings()
        self.device = device
        self.loop: TrialLoop | None = None
        self.hand: BrowserHand | None = None
        self.mapping: GizmoMapping | None = None
        self.handle: TrialHandle | None = None
        self.phase: Phase = "prepared"
        self.pacer = Pacer()
        self.trial_id: int | None = None
        self.abort_reason: str | None = None
        self.paused = False
        self.pending_start: tuple[StationSettings, Any] | None = None
        self.shutdown = False
        self._fixture_ids: tuple[int, ...] = ()
        self._fixtures_key = 0
        self._rate = LoopRate(scheduling=scheduling)
        self._layout = NumbersLayout.of(())
        self._numbers = np.zeros(self._layout.size)
        self._static_key: tuple[Any, ...] = ()
        self._pin_tops: dict[str, np.ndarray] = {}  # pin name -> the centre of its top [m], world

    # -------------------------------------------------------------- requests
    def _send(self, kind: str, **payload: Any) -> None:
        try:
            self.events.send((kind, payload))
        except (BrokenPipeError, OSError):
            self.shutdown = True

    def handle_requests(self) -> None:
        while not self.shutdown and self._requests_poll.poll(0):
            try:
                kind, payload = self.requests.recv()
            except (EOFError, OSError):
                self.shutdown = True
                self.abort_reason = self.abort_reason or "the station's server went away"
                return
            self._request(kind, payload)

    def _request(self, kind: str, payload: dict[str, Any]) -> None:
        running = self.handle is not None
        if kind == "hand":
            if self.hand is not None:
                self.hand.set_input(payload["position"], payload["wxyz"], payload["grip"], payload["clutch"])
        elif kind == "start":
            if running or self.pending_start is not None:
                self._send("refused", client=payload.get("client"), message=self._busy_message())
            else:
                self.pending_start = (payload["settings"], payload.get("client"))
        elif kind == "prepare":
            if running:
                self._send("refused", client=payload.get("client"), message=self._busy_message())
            else:
                try:
                    self._prepare(payload["settings"])
                except TwinscopeError as exc:
                    self._send("refused", client=payload.get("client"), message=str(exc))
        elif kind == "abort":
            if running:
                self.abort_reason = str(payload.get("reason") or "aborted")
        elif kind == "estop":
            if running and self.loop is not None:
                self.loop.estop(str(payload["source"]))  # the force zero on this tick; stored as aborted with its series
                self.paused = False  # a held trial ends too
            elif self.pending_start is not None:  # pressed while the trial was starting: it does not start
                starter = self.pending_start[1]
                self.pending_start = None
                self._send("refused", client=starter, message=f"e-stop ({payload['source']}): the trial was not started")
        elif kind == "pause":
            if running:
                self.paused = bool(payload["paused"])
                self._send("paused", paused=self.paused, trial_id=self.trial_id, client=payload.get("client"))
        elif kind == "shutdown":
            self.shutdown = True
            self.abort_reason = self.abort_reason or "the station was shut down"

    def _busy_message(self) -> str:
        if self.handle is None and self.pending_start is not None:
            s = self.pending_start[0]
            return f"a trial (benchmark {s.benchmark}, {s.trainee}) is starting; wait for it to end or abort it first"
        s = self.settings
        return f"trial {self.trial_id} is running (benchmark {s.benchmark}, {s.trainee}); wait for it to end or abort it first"

    # -------------------------------------------------------------- trials
    def _prepare(self, settings: StationSettings) -> None:
        """A fresh trial loop for these settings, shown at its start, not yet running."""
        self.settings = settings
        spec = settings.spec()
        mapping = GizmoMapping.of_spec(spec, settings.motion_scaling)
        hand = None
        operator_device: OperatorDevice | None = None  # the spec's scripted trainee
        if settings.operator == "person" and self.device is not None:
            operator_device = self.device
        elif settings.operator == "person":
            device = load_device(spec.device)
            hand = BrowserHand(TraineeParameters.from_preset(settings.hand), device, load_teleop(spec.teleop), mapping, PERIOD_S)
            operator_device = SimulatedDevice("browser", hand, VirtualDevice(device, PERIOD_S), synthetic=False)
        loop = TrialLoop(spec, operator_device)
        self._pin_tops = {pin.name: np.array(pin.base) + (0.0, 0.0, pin.height) for pin in loop.scene.pins}
        self._layout = NumbersLayout.of([ring.name for ring in loop.scene.rings])
        self._numbers = np.zeros(self._layout.size)
        self.loop, self.hand, self.mapping = loop, hand, mapping
        self.phase = "prepared"
        self.trial_id = None
        self.pacer = Pacer()
        self._rate = LoopRate(scheduling=self.scheduling)
        self.publish()
        self._send("prepared", settings=settings)

    def _subject(self, settings: StationSettings) -> int:
        subjects = {s.name: s for s in self.store.subjects(self.session_id)}
        subject = subjects.get(settings.trainee)
        if subject is None:
            parameters: dict[str, str] = {"operator": settings.operator}
            if settings.operator == "scripted":
                parameters["preset"] = settings.trainee
            return self.store.add_subject(self.session_id, settings.trainee, settings.group, parameters)
        if subject.group != settings.group:
            raise StationError(
                f"{settings.trainee} is in the {subject.group} group of this session; choose {subject.group} or another name"
            )
        return subject.subject_id

    def run_trial(self, settings: StationSettings, client: Any) -> None:
        """One trial from start to end, paced to the wall clock, stored as `twinscope trial` stores it."""
        try:
            subject_id = self._subject(settings)
            if self.loop is None or self.phase != "prepared" or settings != self.settings:
                self._prepare(settings)
            loop = self.loop
            assert loop is not None
            spec = loop.spec
            done = self.store.trials(session_id=self.session_id, subject_id=subject_id, benchmark=spec.benchmark)
            index = 1 + sum(record.outcome != "aborted" for record in done)  # an aborted trial's index is run again
            handle = begin_stored_trial(  # as `twinscope trial` does, with the subject and its trial index
                self.store, self.session_id, subject_id, spec, trial_index=index, synthetic=settings.operator == "scripted"
            )
        except StoreError as exc:
            self._send("refused", client=client, message=f"the trial was not started: {exc}")
            return
        except TwinscopeError as exc:
            self._send("refused", client=client, message=str(exc))
            return
        self.handle = handle
        self.trial_id = handle.trial_id
        self.abort_reason = None
        self.paused = False
        loop.attach(handle)
        self.phase = "running"
        self._send("started", trial_id=handle.trial_id, settings=settings, client=client)
        closed = False  # finish() or abandon() called: each marks the trial itself if it fails
        try:
            self._tick_until_done(loop)
            if self.abort_reason is not None:
                loop.abort(self.abort_reason)
            closed = True
            self._finish(loop, handle, settings, client)
        except BaseException as exc:
            if not closed:
                with contextlib.suppress(StoreError):  # an unwritable store: the status sent below says so
                    handle.abandon(f"station error: {type(exc).__name__}: {exc}")
            self.phase = "aborted"
            reason = f"the trial could not be saved: {exc}" if isinstance(exc, StoreError) else f"station error: {exc}"
            self._send(
                "aborted", trial_id=handle.trial_id, reason=reason, t=loop.t, client=client, status=self._stored_status(handle.trial_id)
            )
            if not isinstance(exc, Exception):
                raise
        finally:
            self.handle = None
            self.publish()
            gc.collect()  # between trials: the collector was off during the ticks

    def _stored_status(self, trial_id: int) -> str:
        """The trial's status in the store ("running" after a failed write: it becomes incomplete once this process ends)."""
        try:
            return self.store.trial(trial_id).status
        except StoreError:
            return "unknown"

    def _tick_until_done(self, loop: TrialLoop) -> None:
        """TrialLoop.advance, one tick per period of the wall clock, with the cyclic garbage collector off."""
        pacer = self.pacer
        snapshots = SnapshotSchedule()
        clock = time.perf_counter
        gc.disable()  # a collection costs up to a few ms on a tick; run_trial collects once the trial has ended
        try:
            pacer.start()
            wall_start = clock()
            next_rate = wall_start + RATE_EVERY_S
            stall_after = loop.device_params.safety.stall_after if loop.device is not None and loop.device.haptic else math.inf
            while loop.outcome is None and self.abort_reason is None and not self.shutdown:
                if self.paused:
                    self._hold()
                    continue
                start = pacer.wait()
                if pacer.last_period_s > stall_after:
                    loop.abort(stall_reason(pacer.last_period_s))
                    break
                loop.advance()
                pacer.worked(start, clock())
                self.handle_requests()
                if snapshots.due(loop.ticks, pacer.time_left()):
                    now = clock()
                    if now >= next_rate:
                        self._rate = pacer.rate(scheduling=self.scheduling)
                        next_rate = now + RATE_EVERY_S
                    self.publish()
            loop.wall_time_s = clock() - wall_start
        finally:
            gc.enable()

    def _hold(self) -> None:
        """A paused trial: no ticks, requests still served, the schedule restarts on resume."""
        self.publish()
        while self.paused and self.abort_reason is None and not self.shutdown:
            try:
                if self.requests.poll(0.05):
                    self.handle_requests()
            except (EOFError, OSError):
                self.shutdown = True
                self.abort_reason = self.abort_reason or "the station's server went away"
        self.pacer.start()

    def _finish(self, loop: TrialLoop, handle: TrialHandle, settings: StationSettings, client: Any) -> None:
        summary = loop.summary()
        self._rate = rate = self.pacer.rate(window=len(self.pacer.periods) or 1, scheduling=self.scheduling)
        summary["operator"] = settings.operator
        summary["station"] = {
            "period_us_p50": rate.period_us_p50,
            "period_us_p99": rate.period_us_p99,
            "overruns": rate.overruns,
            "slips": rate.slips,
            "scheduling": rate.scheduling,
            "motion_scaling": settings.motion_scaling,
            "teleop": loop.spec.teleop,
            "device": loop.spec.device,
        }
        if settings.operator == "person":  # the person rates the trial afterwards (TrialStore.rate_workload)
            summary["workload_modelled"] = summary["workload"]
            summary["workload"] = None
            summary["workload_synthetic"] = False
        metrics = skill_metrics(summary)
        handle.finish(summary["outcome"], summary, metrics)
        timing = {
            "periods_us": np.frombuffer(self.pacer.periods, dtype=float).astype(np.float32) * 1e6,
            "ticks_us": np.frombuffer(self.pacer.works, dtype=float).astype(np.float32) * 1e6,
        }
        if summary["outcome"] == "aborted":  # stored whole, with its series up to the abort
            self.phase = "aborted"
            reason = summary["abort_reason"]
            self._send(
                "aborted", trial_id=handle.trial_id, reason=reason, t=loop.t, client=client, status="complete", summary=summary, **timing
            )
            return
        self.phase = "finished"
        self._send("finished", trial_id=handle.trial_id, summary=summary, client=client, **timing)

    # -------------------------------------------------------------- snapshots
    def publish(self) -> None:
        """Write the snapshot: the numbers always, the rest when it changed (the phase, a state, the fixtures)."""
        loop, mapping = self.loop, self.mapping
        if loop is None or mapping is None:
            return
        twin = loop.twin
        state = twin.state
        output = loop.output
        engine = loop.engine
        numbers = self._numbers
        layout = self._layout
        for name, at in layout.rings.items():
            numbers[at] = twin.objects.pose(name).ravel()
        p_tcp, p_ring = state.T_world_tcp[:3, 3], numbers[layout.rings[loop.ring]].reshape(4, 4)[:3, 3]
        computed = output.wrench_tcp if output is not None else _ZERO6
        device_state = loop.device_state
        offsets = layout.fields
        numbers[offsets["t"]] = loop.t
        numbers[0 + offsets["q"].start : offsets["q"].start + len(twin.robot.q)] = twin.robot.q
        numbers[offsets["T_world_tcp"]] = state.T_world_tcp.ravel()
        numbers[offsets["gripper_angle"]] = state.gripper_angle
        numbers[offsets["T_device_handle"]] = device_state.T_device_handle.ravel()
        numbers[offsets["device_grip"]] = device_state.grip_angle
        numbers[offsets["clutched"]] = loop.teleop.clutched
        numbers[offsets["rendered_wrench_device"]] = loop.guard.wrench
        numbers[offsets["computed_wrench_tcp"]] = computed
        numbers[offsets["contact_wrench_tcp"]] = twin.objects.wrench(INSTRUMENT, loop.ring)
        d = p_tcp - p_ring if engine.sct.name == "pick" else p_ring - self._pin_tops[loop.goal_pin]
        numbers[offsets["distance_to_target_m"]] = math.sqrt(float(d.dot(d)))
        f = computed[:3]
        numbers[offsets["fixture_force_N"]] = math.sqrt(float(f.dot(f)))
        numbers[offsets["hand_inputs"]] = self.hand.inputs if self.hand is not None else 0
        numbers[offsets["wall_s"]] = time.time()
        numbers[offsets["rate"]] = _rate_numbers(self._rate)
        fixtures = loop.pipeline.fixtures
        ids = tuple(id(x) for x in fixtures)
        if ids != self._fixture_ids:
            self._fixture_ids = ids
            self._fixtures_key += 1
        key = (
            self.phase,
            self.paused,
            self.trial_id,
            loop.outcome,
            engine.sct.name,
            engine.state,
            self._fixtures_key,
            self.settings,
            loop.step_index,
        )
        static = None
        if key != self._static_key:
            self._static_key = key
            static = pickle.dumps(
                {
                    "nq": len(twin.robot.q),
                    "layout": layout,
                    "phase": self.phase,
                    "paused": self.paused,
                    "settings": self.settings,
                    "trial_id": self.trial_id,
                    "outcome": loop.outcome,
                    "sct": engine.sct.name,
                    "state": engine.state,
                    "step_index": loop.step_index,
                    "steps_total": len(loop.scene.roles.steps),
                    "ring": loop.ring,
                    "goal_pin": loop.goal_pin,
                    "visited": tuple((s, float(t)) for s, t in engine.visited()),
                    "active_fixtures": tuple(spec.name for spec in engine.active_fixtures),
                    "fixtures": fixtures,
                    "fixtures_key": self._fixtures_key,
                    "mapping": mapping,
                    "scheduling": self.scheduling,
                },
                protocol=pickle.HIGHEST_PROTOCOL,
            )
        self.slot.write(numbers, static)

    # -------------------------------------------------------------- main loop
    def serve(self) -> None:
        self._prepare(self.settings)
        while not self.shutdown:
            if self.pending_start is not None:
                settings, client = self.pending_start
                self.pending_start = None
                self.run_trial(settings, client)
                continue
            try:
                if self.requests.poll(0.05 if self.device is None else IDLE_REPLY_S):
                    self.handle_requests()
            except (EOFError, OSError):
                self.shutdown = True
            if self.device is not None:
                self.device.idle()


def _sim_main(
    store_dir: str,
    label: str,
    requests: multiprocessing.connection.Connection,
    events: multiprocessing.connection.Connection,
    slot: SnapshotSlot,
    realtime: bool,
    settings: StationSettings | None,
    choice: DeviceChoice | None,
) -> None:
    """The simulation process: open the store, start a browser session, serve requests until shutdown."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the server, which shuts this down cleanly
    stops.end_with_parent()  # SIGTERM when the server dies, however it dies
    scheduling = raise_priority(realtime)
    try:
        store = TrialStore.open(Path(store_dir))
    except StoreError as exc:
        events.send(("fatal", {"message": str(exc)}))
        return
    with store:
        try:
            session_id = store.create_session(label, "browser")
            device = (
                None if choice is None else choice.open(load_device(StationSettings().spec().device), connect_timeout_s=DEVICE_CONNECT_S)
            )
            simulation = _Simulation(store, session_id, requests, events, slot, scheduling, settings, device)
            warm_up()  # no trial of the session stalls on a kernel compiled or loaded in its first ticks
            where = None if choice is None or device is None else choice.describe(device)
            events.send(("ready", {"session_id": session_id, "scheduling": scheduling, "pid": os.getpid(), "device": where}))
            try:
                simulation.serve()
            finally:
                if device is not None:
                    device.close()
        except (BrokenPipeError, EOFError):
            pass
        except Exception as exc:  # the server is told, then the process ends
            with contextlib.suppress(OSError):
                events.send(("fatal", {"message": f"{type(exc).__name__}: {exc}"}))
            raise


# --------------------------------------------------------------------------------- the server side


EventListener = Callable[[str, Mapping[str, Any]], None]


@dataclass
class _Shared:
    phase: Literal["idle", "starting", "running"] = "idle"
    trial_id: int | None = None
    settings: StationSettings | None = None
    client: Any = None
    listeners: list[EventListener] = field(default_factory=list)


class Station:
    """The server's side of the station: starts the simulation process and talks to it.

    Thread-safe: the UI thread and viser's callbacks may call any method. Only one start request
    is in flight at a time; a second is refused with a message, here and again in the simulation.
    """

    def __init__(
        self,
        store_dir: Path,
        *,
        realtime: bool = True,
        label: str = "twinscope serve",
        settings: StationSettings | None = None,
        device: DeviceChoice | None = None,
    ) -> None:
        """`settings`: of the trial the station shows first (None: the defaults, scene dlr); `device`: a device a
        hand holds (network, sigma7): a person's trials are then driven by it instead of the browser's gizmo."""
        self.store_dir = Path(store_dir)
        self.realtime = realtime
        self.label = label
        self.settings = settings
        self.device_choice = device
        self.device: str | None = None  # where the device a hand holds is, in words (once open)
        self.sim_pid: int | None = None  # the simulation process (once open)
        self.session_id: int | None = None
        self.scheduling = ""
        self._lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._shared = _Shared()
        self._process: multiprocessing.process.BaseProcess | None = None
        self._closing = False
        self._static_version = 0
        self._static_fields: dict[str, Any] | None = None

    # -------------------------------------------------------------- life cycle
    def open(self, timeout_s: float = READY_TIMEOUT_S) -> None:
        """Start the simulation process and wait until it holds the store and a session."""
        context = multiprocessing.get_context("spawn")
        self._slot = SnapshotSlot()
        requests_recv, self._requests = context.Pipe(duplex=False)
        self._events, events_send = context.Pipe(duplex=False)
        self._process = context.Process(
            target=_sim_main,
            args=(
                str(self.store_dir),
                self.label,
                requests_recv,
                events_send,
                self._slot,
                self.realtime,
                self.settings,
                self.device_choice,
            ),
            name="twinscope-simulation",
            daemon=True,
        )
        self._process.start()
        requests_recv.close()
        events_send.close()
        if not self._events.poll(timeout_s):
            self.close()
            raise StationError(f"the simulation process did not start within {timeout_s:.0f} s")
        try:
            kind, payload = self._events.recv()
        except EOFError:
            code = self._process.exitcode
            self.close()
            raise StationError(f"the simulation process ended while starting (exit code {code})") from None
        if kind != "ready":
            self.close()
            raise StationError(payload.get("message", f"the simulation process said {kind!r}"))
        self.session_id = payload["session_id"]
        self.scheduling = payload["scheduling"]
        self.device = payload["device"]
        self.sim_pid = payload["pid"]
        self._reader = threading.Thread(target=self._read_events, name="twinscope-station-events", daemon=True)
        self._reader.start()

    def close(self) -> None:
        """Abort a running trial (saved as aborted), stop the simulation process."""
        self._closing = True
        process = self._process
        if process is None:
            return
        self._post("shutdown", {})
        process.join(timeout=15.0)
        if process.is_alive():
            process.terminate()
            process.join(timeout=5.0)
        self._process = None

    def __enter__(self) -> Station:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def alive(self) -> bool:
        return self._process is not None and self._process.is_alive()

    # -------------------------------------------------------------- requests
    def _post(self, kind: str, payload: dict[str, Any]) -> None:
        with self._send_lock:
            try:
                self._requests.send((kind, payload))
            except (BrokenPipeError, OSError):
                if not self._closing:
                    raise StationError("the simulation process is gone; restart twinscope serve") from None

    def start(self, settings: StationSettings, client: Any = None) -> None:
        """Start a trial with these settings; StationError (with the reason) if one is starting or running."""
        with self._lock:
            shared = self._shared
            if shared.phase != "idle":
                who = f"trial {shared.trial_id}" if shared.trial_id is not None else "a trial"
                s = shared.settings
                what = f" (benchmark {s.benchmark}, {s.trainee})" if s is not None else ""
                raise StationError(f"{who}{what} is already {shared.phase}; wait for it to end or abort it")
            shared.phase, shared.settings, shared.client, shared.trial_id = "starting", settings, client, None
        try:
            self._post("start", {"settings": settings, "client": client})
        except StationError:
            with self._lock:
                shared.phase = "idle"
            raise

    def prepare(self, settings: StationSettings, client: Any = None) -> None:
        """Show a fresh trial with these settings at its start (the reset button)."""
        if self.phase != "idle":
            raise StationError("a trial is running; abort it before resetting")
        self._post("prepare", {"settings": settings, "client": client})

    def abort(self, reason: str) -> None:
        self._post("abort", {"reason": reason})

    def estop(self, source: str, client: Any = None) -> None:
        """Emergency stop: the running trial ends on the simulation's next tick (:meth:`TrialLoop.estop`: the
        force zero), stored with outcome ``aborted`` and ``abort_reason`` ``e-stop (source)``.

        From anyone (no ownership check); a trial still starting does not start.
        """
        self._post("estop", {"source": source, "client": client})

    def pause(self, paused: bool, client: Any = None) -> None:
        """Hold (True) or resume (False) the running trial; the simulation clock stops meanwhile."""
        self._post("pause", {"paused": paused, "client": client})

    def hand(self, position: np.ndarray, wxyz: tuple[float, ...], grip: float, clutch: bool) -> None:
        self._post("hand", {"position": tuple(map(float, position)), "wxyz": tuple(map(float, wxyz)), "grip": grip, "clutch": clutch})

    # -------------------------------------------------------------- reading
    @property
    def phase(self) -> str:
        with self._lock:
            return self._shared.phase

    @property
    def running_client(self) -> Any:
        """The client that started the current trial (None when idle)."""
        with self._lock:
            return self._shared.client if self._shared.phase != "idle" else None

    def snapshot(self, after: int = 0) -> Snapshot | None:
        """The newest snapshot if newer than sequence number `after` (None before the first)."""
        got = self._slot.read(after, self._static_version)
        if got is None:
            return None
        seq, numbers, version, static = got
        if static is not None:
            try:
                self._static_fields = pickle.loads(static)
            except Exception:
                return None
            self._static_version = version
        if self._static_fields is None:
            return None
        return _assemble(seq, numbers, self._static_fields)

    def listen(self, listener: EventListener) -> None:
        """Call listener(kind, payload) for every event (from the event thread)."""
        with self._lock:
            self._shared.listeners.append(listener)

    def unlisten(self, listener: EventListener) -> None:
        with self._lock:
            if listener in self._shared.listeners:
                self._shared.listeners.remove(listener)

    def _read_events(self) -> None:
        while True:
            try:
                kind, payload = self._events.recv()
            except (EOFError, OSError):
                kind, payload = "gone", {"message": "the simulation process ended"}
            with self._lock:
                shared = self._shared
                if kind == "started":
                    shared.phase, shared.trial_id = "running", payload["trial_id"]
                elif kind in ("finished", "aborted", "refused", "fatal", "gone") and (kind != "refused" or shared.phase == "starting"):
                    shared.phase, shared.trial_id, shared.client = "idle", None, None
                listeners = list(shared.listeners)
            for listener in listeners:
                try:
                    listener(kind, payload)
                except Exception as exc:
                    print(f"twinscope: station event listener failed: {exc!r}")
            if kind == "gone":
                return
