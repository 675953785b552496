"""One training trial, headless: the one 1 kHz loop that the CLI, the study and the browser share.

One tick (DESIGN.md):

1. the operator device (:mod:`twinscope.app.devices`) is read: the handle's pose, grip and buttons.
   On the simulated backends this is one tick of the virtual device under the hand's wrench (the
   scripted trainee's, or the browser gizmo's) plus the last rendered wrench;
2. teleoperation: handle -> TCP command (scaling, hand-eye rotation, clutch);
3. digital twin: RDT (trocar-constrained IK), ODT (jaws, physics);
4. SCOPE: context -> state; on a change the state's fixtures are parameterised;
5. fixtures: wrenches at the POIs -> TCP -> fade -> passivity -> limits -> device frame;
6. the safety guard (:mod:`twinscope.app.devices.guard`: cut-out, limits, rate limit, watchdog)
   and the render to the device (assistance off: the fixtures are computed and recorded, the device
   feels nothing of them);
7. metrics and the time-series row; the operator looks at the scene (a scripted trainee decides).

A trial ends placed, at its time limit, invalid (the twin failed) or aborted (:meth:`TrialLoop.abort`:
an e-stop, a loop stall, a stop signal), the last stored with its series up to the abort.

Metrics follow paper 001 and paper 004: per skill (the SCT state's skill) the duration, the
accumulated deviation ``force_sum`` / ``torque_sum`` (sum of per-sample norms of the computed
fixture wrench, sampled at the human logs' rate so the numbers compare with the study) and the
rate-independent integrals; failures after paper 004's taxonomy: grasp failure (the jaws closed at
the ring without grasping it), drop en route (the ring lost from closed jaws), dropoff failure
(released away from the goal pin); plus instrument-pad collisions (touches of the pad).
"""

from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Literal, Protocol, get_args

import numpy as np
from scipy.spatial import cKDTree

from twinscope.app import stops
from twinscope.app.analysis.paper_metrics import SKILLS
from twinscope.app.devices.guard import OutputGuard
from twinscope.app.devices.interface import DeviceInput, OperatorDevice
from twinscope.app.devices.simulated import SimulatedDevice
from twinscope.app.operator.device import DeviceState, VirtualDevice, load_device
from twinscope.app.operator.teleop import Teleoperation, load_teleop
from twinscope.app.operator.trainee import Observation, ScriptedTrainee, TraineeParameters, trainee_presets
from twinscope.app.trials import TIME_LIMIT_MAX_S
from twinscope.app.trials.store import SeriesColumn, TrialHandle, TrialRecording, TrialRow, TrialStore
from twinscope.app.trials.workload import WorkloadDrivers, workload_model
from twinscope.fixtures import DeviceSample, FixtureOutput, FixturePipeline, PipelineConfig
from twinscope.scope.engine import ContextView, ScopeEngine
from twinscope.scope.parametrize import FixtureFactory, fixture_curve, workspace_limit
from twinscope.scope.sct import FixtureSpec, Sct, SctError, check_fixture_overrides, load_benchmarks, with_fixture_overrides
from twinscope.twin import assets
from twinscope.twin.digital_twin import DigitalTwin
from twinscope.twin.errors import TwinscopeError, UnknownNameError
from twinscope.twin.odt import INSTRUMENT
from twinscope.twin.scene import load_scene
from twinscope.twin.spatial import quat_wxyz_from_matrix

Outcome = Literal["placed", "timeout", "invalid", "aborted"]
OperatorKind = Literal["scripted", "person", "replay"]  # who moves the instrument
LOG_RATE_HZ = 122.0  # the human logs' sampling rate: force_sum / torque_sum are sampled at it
RECORD_EVERY = 4  # ticks per time-series row (250 Hz)
PATH_SAMPLES = 4001  # points of the path fixture's curve the path deviation measures against (about 20 um apart on dlr's)
SCOPE_EVERY = 4  # ticks per SCOPE pass (250 Hz, twice the logged SCOPE's rate; the fixtures render every tick)
SEMANTIC_EVERY = 10  # ticks between semantic-state checks (100 Hz)
PLACED_HOLD_S = 0.5  # the ring must rest on the goal pin, released, this long
GRIPPER_CLOSING = 0.1  # [rad] below: the jaws are closing on something
TIME_LIMIT_PER_STEP_S = 180.0  # a trial's default time limit per ring moved (the study's 180 s for one)
GRASP_WINDOW_S = 1.0  # a close at the ring not followed by a grasp within this is a grasp failure
NEAR_RING = 0.02  # [m] TCP to the ring's tube: a close there is a grasp attempt

StopCheck = Callable[[], str | None]  # asked between ticks: None, go on; a reason, abort the trial with it (stops.reason)

SERIES_COLUMNS = (
    SeriesColumn(name="t", kind="float64"),
    SeriesColumn(name="device_pose", width=7),  # position [m], quaternion wxyz
    SeriesColumn(name="device_grip"),
    SeriesColumn(name="clutch"),  # 1 while the clutch is pressed
    SeriesColumn(name="tcp_pose", width=7),
    SeriesColumn(name="gripper_angle"),
    SeriesColumn(name="sct_state", kind="label"),
    SeriesColumn(name="rendered_wrench", width=6),  # sent to the device this tick (after the guard), device axes [N, N m]
    SeriesColumn(name="computed_wrench", width=6),  # at the TCP, world axes [N, N m]
    SeriesColumn(name="contact_wrench", width=6),  # ring on the instrument, about the TCP, world [N, N m]
    SeriesColumn(name="ring_pose", width=7),
)


class TrialSpecError(TwinscopeError):
    """A trial was asked for with a name or value that does not exist."""


@dataclass(frozen=True, kw_only=True)
class TrialSpec:
    """What to run; names and paths are checked against what exists when the spec is made.

    ``scene`` is a shipped scene's name or a scene file's path, ``sct`` an SCT set's name or folder
    (None: the one the scene names in ``[scene] sct``); a path is kept absolute, so the spec means the
    same in any working folder and worker process. ``benchmark`` is a benchmark of that SCT set.
    ``fixture_overrides`` set fixture numbers other than the SCT files do, by key
    ``"<sct>.<fixture>.<parameter>"`` (:func:`twinscope.scope.sct.fixture_parameters` lists them), each
    in its declared range; they are kept as a plain dict of float sorted by key.
    """

    benchmark: int
    assist: bool
    trainee: str  # a preset for the scripted trainee; else the person's or the log's name
    seed: int
    operator: OperatorKind = "scripted"
    scene: str = "dlr"
    sct: str | None = None
    time_limit_s: float | None = None  # None: TIME_LIMIT_PER_STEP_S per step of the scene's task
    trainee_overrides: Mapping[str, float] = field(default_factory=dict)
    fixture_overrides: Mapping[str, float] = field(default_factory=dict)
    device: str = "sigma7"
    teleop: str = "dlr"

    def __post_init__(self) -> None:
        for key in ("scene", "sct"):
            value = getattr(self, key)
            if value is not None and not assets.is_name(str(value)):
                object.__setattr__(self, key, str(Path(value).resolve()))
        if self.operator not in get_args(OperatorKind):
            raise UnknownNameError("operator", str(self.operator), list(get_args(OperatorKind)))
        if self.operator == "scripted" and self.trainee not in trainee_presets():
            raise UnknownNameError("trainee", self.trainee, trainee_presets())
        benchmarks = load_benchmarks(self.sct_set)  # the scene is loaded and checked whole on the way
        if isinstance(self.benchmark, bool) or self.benchmark not in benchmarks:
            raise UnknownNameError(
                "benchmark",
                str(self.benchmark),
                [str(n) for n in benchmarks],
                hint=f" (of SCT set {assets.shown('sct_set', self.sct_set)})",
            )
        overrides = check_fixture_overrides(benchmarks[self.benchmark], self.fixture_overrides)
        object.__setattr__(self, "fixture_overrides", overrides)
        # what the scene makes invalid (a penetration depth deeper than half the pad, a path learned in another scene) fails now
        try:
            FixtureFactory(load_scene(self.scene), with_fixture_overrides(benchmarks[self.benchmark], overrides))
        except SctError as exc:
            if not overrides:
                raise
            raise TrialSpecError(f"with fixture overrides {overrides}: {exc}") from None
        if self.time_limit_s is None:
            object.__setattr__(self, "time_limit_s", TIME_LIMIT_PER_STEP_S * len(load_scene(self.scene).roles.steps))
        elif not (math.isfinite(self.time_limit_s) and 0.0 < self.time_limit_s <= TIME_LIMIT_MAX_S):
            raise TrialSpecError(f"time limit must be in (0, {TIME_LIMIT_MAX_S:g}] s, got {self.time_limit_s!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise TrialSpecError(f"seed must be a non-negative integer, got {self.seed!r}")

    @property
    def limit_s(self) -> float:
        """The time limit [s]: the given one, else the default for the scene's task."""
        assert self.time_limit_s is not None  # set by __post_init__
        return self.time_limit_s

    @property
    def sct_set(self) -> str | Path:
        """The SCT set the trial runs: the spec's, else the scene's."""
        return self.sct if self.sct is not None else load_scene(self.scene).info.sct


_NO_WRENCH = np.zeros(6)
_NO_WRENCH.flags.writeable = False


class TcpSource(Protocol):
    """Drives the instrument directly, without device or operator (a replayed log)."""

    def command(self, t: float) -> tuple[np.ndarray, float]:
        """TCP pose (4x4, world) and gripper opening [rad] commanded at time t [s]."""
        ...


@dataclass
class _SkillAccumulator:
    duration_s: float = 0.0
    force_sum: float = 0.0
    torque_sum: float = 0.0
    force_integral_Ns: float = 0.0
    torque_integral_Nms: float = 0.0


@dataclass
class _Failures:
    grasp_failure: int = 0
    drop_en_route: int = 0
    dropoff_failure: int = 0
    pad_collisions: int = 0

    @property
    def total(self) -> int:
        return self.grasp_failure + self.drop_en_route + self.dropoff_failure


@dataclass
class _StepRecord:
    """One step of the task as it went: its ring and pin, when it began and ended, its skills and failures."""

    ring: str
    goal_pin: str
    start_s: float
    skills: dict[str, _SkillAccumulator] = field(default_factory=lambda: {skill: _SkillAccumulator() for skill in SKILLS})
    failures: _Failures = field(default_factory=_Failures)
    placed_s: float | None = None  # when its ring had rested on its pin for PLACED_HOLD_S


class TrialLoop:
    """The loop of one trial. ``tick()`` advances 1 ms; ``run()`` to the end; ``summary()`` the result."""

    def __init__(self, spec: TrialSpec, device: OperatorDevice | None = None, *, tcp_source: TcpSource | None = None) -> None:
        """The device defaults to the spec's scripted trainee on the virtual device; a tcp_source replaces device and operator."""
        self.spec = spec
        scene = self.scene = load_scene(spec.scene)
        benchmark = load_benchmarks(spec.sct if spec.sct is not None else scene.info.sct)[spec.benchmark]
        self.benchmark = with_fixture_overrides(benchmark, spec.fixture_overrides)
        self.step_index = 0  # the task's step under way (scene.roles.steps)
        self.ring, self.goal_pin = scene.roles.steps[0].ring, scene.roles.steps[0].goal_pin  # the objects it moves and aims at
        self.twin = DigitalTwin(scene)
        self.dt = self.twin.robot.settings.dt
        self.device_params = load_device(spec.device)
        self.guard = OutputGuard(self.device_params, self.dt)
        self._device_lost_after = self.device_params.safety.device_lost_after
        self.teleop = Teleoperation(load_teleop(spec.teleop), scene.trocar)
        rng = np.random.default_rng(spec.seed)
        self.ring_starts = {ring.name: self._ring_start(ring.name, rng) for ring in scene.rings}
        self.tcp_source = tcp_source
        if tcp_source is None:
            self.twin.reset(T_world_rings=self.ring_starts)
        else:
            self.twin.reset(*tcp_source.command(0.0), T_world_rings=self.ring_starts)
        if device is None:
            virtual = VirtualDevice(self.device_params, self.dt)
            if tcp_source is None:
                params = TraineeParameters.from_preset(spec.trainee, dict(spec.trainee_overrides))
                trainee = ScriptedTrainee(
                    params, scene, self.benchmark.along_path, rng, mapping=self.teleop.params, device=self.device_params, dt=self.dt
                )
                device = SimulatedDevice("scripted", trainee, virtual, synthetic=True)
        self.device = device  # None: a tcp_source drives the instrument, nobody holds the handle
        self.abort_reason = ""
        R_world_device = self.teleop.params.R_world_device
        self.pipeline = FixturePipeline(
            self.twin.robot,
            workspace_limit(scene),
            PipelineConfig(dt=self.dt, R_device_world=R_world_device.T, force_scale=self.teleop.params.motion_scaling),
        )
        self.pipeline.assistance = spec.assist
        self.factory = FixtureFactory(scene, self.benchmark)
        self._recorder: TrialRecording | TrialHandle | None = None
        self.engine = ScopeEngine(self.benchmark, self.twin, objects=scene.roles.objects(0), parametrize=self._parametrize)

        self.t = 0.0
        self.ticks = 0
        self._limit_ticks = round(spec.limit_s / self.dt)
        self.outcome: Outcome | None = None
        self.invalid_reason = ""
        self._state_skills = self.benchmark.state_skills()
        self.steps: list[_StepRecord] = []  # one per step begun
        self._begin_step()
        self._next_log_sample = 0.0
        self._tick_ns: list[int] = []
        self._rcm_max = self._tcp_error_max = self._rendered_max = 0.0
        self._path_length = 0.0
        self._path_states = {  # where a fixture pulls toward the scene's path (rendered or not): the path deviation's states
            state
            for sct in self.benchmark.sequence
            for state, names in sct.states.items()
            if any(sct.fixtures[name].kind == "path" and sct.fixtures[name].anchor != "reference_to_target" for name in names)
        }
        self._path_tcp: list[tuple[float, float, float]] = []  # the TCP in those states at the log rate, world [m]
        self._tcp_low = self.twin.state.T_world_tcp[:3, 3].tolist()  # the TCP's bounding box [m], world
        self._tcp_high = list(self._tcp_low)
        self._hand_force_sum = 0.0
        self._p_tcp_prev = tuple(self._tcp_low)
        self._grasped = False
        self._touching_pad = False
        self._close_started: float | None = None
        self._release_check: float | None = None
        self._placed_since: float | None = None
        self._gripper_prev = self.twin.state.gripper_angle

        if self.device is None:
            self._input = DeviceInput(VirtualDevice(self.device_params, self.dt).state, False, False, 0.0, _NO_WRENCH)
        else:
            self._input = self.device.start(self._observation())
        device_state = self._input.state
        self.teleop.reset(device_state.T_device_handle, self.twin.state.T_world_tcp, device_state.grip_angle)
        self._output: FixtureOutput | None = None
        self._input_age_max = 0.0

    # ------------------------------------------------------------------ set-up helpers
    def _ring_start(self, name: str, rng: np.random.Generator) -> np.ndarray:
        """A ring's start pose: the scene's, offset by up to 1 mm and 3 deg (seeded), as a person sets it down."""
        ring = self.scene.ring(name)
        offset = rng.uniform(-1e-3, 1e-3, 2)
        yaw = rng.uniform(-math.radians(3.0), math.radians(3.0))
        T = np.eye(4)
        c, s = math.cos(yaw), math.sin(yaw)
        T[:2, :2] = [[c, -s], [s, c]]
        T[:3, 3] = (ring.center[0] + offset[0], ring.center[1] + offset[1], ring.center[2])
        return T

    def _begin_step(self) -> None:
        """Start recording the task's current step (self.step_index)."""
        record = _StepRecord(ring=self.ring, goal_pin=self.goal_pin, start_s=self.t)
        self.steps.append(record)
        self.failures = record.failures
        self._skill_accumulators = {state: record.skills[skill] for state, skill in self._state_skills.items()}

    def _step_placed(self) -> None:
        """The current step's ring rests on its pin: on to the next step, or the trial is done."""
        self.steps[-1].placed_s = self.t
        if self.step_index + 1 == len(self.scene.roles.steps):
            self._release("placed")
            return
        self.step_index += 1
        step = self.scene.roles.steps[self.step_index]
        self.ring, self.goal_pin = step.ring, step.goal_pin
        self._grasped, self._close_started, self._release_check, self._placed_since = False, None, None, None
        self._begin_step()
        self.factory.ring = step.ring
        if self._recorder is not None:
            self._recorder.event(self.t, "task_step", {"step": self.step_index, "ring": step.ring, "goal_pin": step.goal_pin})
        self.engine.begin_step(self.scene.roles.objects(self.step_index), self.t)

    def _parametrize(self, sct: Sct, state: str, specs: tuple[FixtureSpec, ...], context: ContextView, kept: tuple[str, ...]) -> None:
        self.pipeline.set_fixtures(self.factory.build(sct, specs, context, self.twin.state.T_world_tcp, kept))
        if self._recorder is not None:
            data = {"sct": sct.name, "state": state, "fixtures": [s.name for s in specs], "kept": list(kept)}
            self._recorder.event(self.t, "state", data)

    def _observation(self) -> Observation:
        state = self.twin.state
        objects = self.twin.objects
        rings = {name: objects.pose(name) for name in self.ring_starts}
        return Observation(t=self.t, T_world_tcp=state.T_world_tcp, gripper_angle=state.gripper_angle, T_world_rings=rings)

    # ------------------------------------------------------------------ the tick
    def tick(self) -> None:
        """Advance the whole system by one tick (1 ms)."""
        start = time.perf_counter_ns()
        self.ticks += 1
        self.t = self.ticks * self.dt
        device = self.device
        if self.tcp_source is None:
            assert device is not None
            reading = self._input = device.read()
            device_state = reading.state
            if reading.input_age_s > self._input_age_max:
                self._input_age_max = reading.input_age_s
            if reading.estop:
                self.estop("device button")
                return
            if reading.input_age_s > self._device_lost_after:
                self.abort(f"the device went silent: no input for {reading.input_age_s:.1f} s")
                return
            command = self.teleop.step(device_state.T_device_handle, device_state.grip_angle, reading.clutch)
            T_command, gripper_command = command.T_world_tcp, command.gripper_angle
        else:
            reading = self._input  # the device rests: nobody holds it
            device_state = reading.state
            T_command, gripper_command = self.tcp_source.command(self.t)
        try:
            state = self.twin.step(T_command, gripper_command)
        except TwinscopeError as exc:
            self._invalid(f"digital twin: {exc}")
            return
        if not self.twin.valid:
            self._invalid("physics blow-up: " + "; ".join(e.detail for e in self.twin.events if e.kind.value == "blowup"))
            return
        if self.ticks % SCOPE_EVERY == 0:
            self.engine.tick(self.t)
        T_handle = device_state.T_device_handle
        # the fixtures read their frames' poses from the robot twin, at the posture of this tick
        output = self.pipeline.tick(None, state.gripper_angle, DeviceSample(T_handle[:3, 3], T_handle[:3, :3], device_state.grip_angle))
        self._output = output
        wrench, grip_force = (output.wrench_device, output.gripper_force_device) if self.spec.assist else (_NO_WRENCH, 0.0)
        rendered, rendered_grip = self.guard.apply(wrench, grip_force, reading.input_age_s)
        if device is not None:
            device.render(rendered, rendered_grip, self.guard.state)
        self._measure(state, rendered, output, reading.hand_wrench)
        if device is not None:
            device.observe(self._observation())
        if self._recorder is not None and self.ticks % RECORD_EVERY == 0:
            self._record(state, device_state, rendered, output)
        self._tick_ns.append(time.perf_counter_ns() - start)

    @property
    def device_state(self) -> DeviceState:
        """The handle as last read (device frame)."""
        return self._input.state

    def _end(self, outcome: Outcome, kind: str, reason: str) -> None:
        """The trial ends now: the force off, the event noted."""
        self.outcome = outcome
        self.guard.cut(reason)
        if self.device is not None:
            self.device.render(self.guard.wrench, 0.0, self.guard.state)
        if self._recorder is not None:
            self._recorder.event(self.t, kind, {"reason": reason})

    def _release(self, outcome: Outcome) -> None:
        """The trial ends as it should (placed, time limit): the force off, the device told the station is idle."""
        self.outcome = outcome
        if self.device is not None:
            self.device.render(_NO_WRENCH, 0.0, "idle")

    def _invalid(self, reason: str) -> None:
        self.invalid_reason = reason
        self._end("invalid", "invalid", reason)

    def abort(self, reason: str) -> None:
        """End the trial now as ``aborted`` (the force zero from this tick on); a trial already ended stays as it ended."""
        if self.outcome is None:
            self.abort_reason = reason
            self._end("aborted", "aborted", reason)

    def estop(self, source: str) -> None:
        """The emergency stop (a page button, a key, a device button): :meth:`abort` with reason ``e-stop (source)``."""
        self.abort(f"e-stop ({source})")

    def _measure(self, state: Any, rendered_wrench: np.ndarray, output: FixtureOutput, hand_wrench: np.ndarray) -> None:
        dt = self.dt
        fx, fy, fz, mx, my, mz = output.wrench_tcp.tolist()
        force, torque = math.sqrt(fx * fx + fy * fy + fz * fz), math.sqrt(mx * mx + my * my + mz * mz)
        log_sample = self.t >= self._next_log_sample
        acc = self._skill_accumulators.get(self.engine.state)
        if acc is not None:
            acc.duration_s += dt
            acc.force_integral_Ns += force * dt
            acc.torque_integral_Nms += torque * dt
            if log_sample:
                acc.force_sum += force
                acc.torque_sum += torque
        if log_sample:
            self._next_log_sample += 1.0 / LOG_RATE_HZ
        if state.rcm_error > self._rcm_max:
            self._rcm_max = state.rcm_error
        if state.tcp_position_error > self._tcp_error_max:
            self._tcp_error_max = state.tcp_position_error
        rx, ry, rz = rendered_wrench[:3].tolist()
        rendered = math.sqrt(rx * rx + ry * ry + rz * rz)
        if rendered > self._rendered_max:
            self._rendered_max = rendered
        T_tcp = state.T_world_tcp
        px, py, pz = T_tcp.item(0, 3), T_tcp.item(1, 3), T_tcp.item(2, 3)
        qx, qy, qz = self._p_tcp_prev
        self._path_length += math.sqrt((px - qx) * (px - qx) + (py - qy) * (py - qy) + (pz - qz) * (pz - qz))
        self._p_tcp_prev = (px, py, pz)
        if log_sample and self.engine.state in self._path_states:
            self._path_tcp.append((px, py, pz))
        if self.ticks % RECORD_EVERY == 0:
            low, high = self._tcp_low, self._tcp_high
            for axis, value in enumerate((px, py, pz)):
                if value < low[axis]:
                    low[axis] = value
                elif value > high[axis]:
                    high[axis] = value
        hx, hy, hz = hand_wrench[:3].tolist()
        self._hand_force_sum += math.sqrt(hx * hx + hy * hy + hz * hz) * dt
        self._watch_gripper(state)
        if self.ticks % SEMANTIC_EVERY == 0:
            self._watch_semantics(state)

    def _watch_gripper(self, state: Any) -> None:
        """Grasp attempts: the jaws closing near the ring (checked against a grasp soon after)."""
        angle = state.gripper_angle
        if self._gripper_prev >= GRIPPER_CLOSING > angle and not self._grasped:
            ring = self.twin.objects.pose(self.ring)[:3, 3]
            tcp = state.T_world_tcp[:3, 3]
            tube = self.scene.ring(self.ring).major_radius
            radial = math.hypot(tcp[0] - ring[0], tcp[1] - ring[1])
            if math.hypot(radial - tube, tcp[2] - ring[2]) < NEAR_RING:
                self._close_started = self.t
        self._gripper_prev = angle

    def _watch_semantics(self, state: Any) -> None:
        twin = self.twin
        grasped = bool(twin.semantic("ring_grasped", self.ring))
        if grasped:
            self._close_started = None
        elif self._close_started is not None and self.t - self._close_started > GRASP_WINDOW_S:
            self.failures.grasp_failure += 1
            self._event("grasp_failure")
            self._close_started = None
        if self._grasped and not grasped:
            if state.gripper_angle >= GRIPPER_CLOSING:
                self._release_check = self.t + PLACED_HOLD_S  # released: see where it lands
            else:
                self.failures.drop_en_route += 1
                self._event("drop_en_route")
        self._grasped = grasped
        on_pin = twin.semantic("ring_on_pin", self.ring)
        if self._release_check is not None and self.t >= self._release_check:
            if on_pin != self.goal_pin:
                self.failures.dropoff_failure += 1
                self._event("dropoff_failure")
            self._release_check = None
        touching = bool(twin.semantic("instrument_touching_pad", "instrument"))
        if touching and not self._touching_pad:
            self.failures.pad_collisions += 1
            self._event("pad_collision")
        self._touching_pad = touching
        if on_pin == self.goal_pin and not grasped:
            if self._placed_since is None:
                self._placed_since = self.t
            elif self.t - self._placed_since >= PLACED_HOLD_S:
                self._step_placed()
        else:
            self._placed_since = None

    def _event(self, kind: str) -> None:
        if self._recorder is not None:
            self._recorder.event(self.t, kind, {"sct": self.engine.sct.name, "state": self.engine.state})

    def _record(self, state: Any, device_state: DeviceState, rendered_wrench: np.ndarray, output: FixtureOutput) -> None:
        T_handle = device_state.T_device_handle
        T_tcp = state.T_world_tcp
        T_ring = self.twin.objects.pose(self.ring)
        contact = self.twin.objects.wrench(INSTRUMENT, self.ring)
        assert self._recorder is not None
        self._recorder.series.record(
            t=self.t,
            device_pose=(*T_handle[:3, 3].tolist(), *quat_wxyz_from_matrix(T_handle)),
            device_grip=device_state.grip_angle,
            clutch=float(self._input.clutch),
            tcp_pose=(*T_tcp[:3, 3].tolist(), *quat_wxyz_from_matrix(T_tcp)),
            gripper_angle=state.gripper_angle,
            sct_state=self.engine.state,
            rendered_wrench=rendered_wrench,
            computed_wrench=output.wrench_tcp,
            contact_wrench=contact,
            ring_pose=(*T_ring[:3, 3].tolist(), *quat_wxyz_from_matrix(T_ring)),
        )

    # ------------------------------------------------------------------ running
    @property
    def output(self) -> FixtureOutput | None:
        """The fixture pipeline's output of the last tick (None before the first)."""
        return self._output

    def attach(self, recorder: TrialRecording | TrialHandle | None) -> None:
        """Record the ticks from now on into a stored trial or an in-memory :class:`TrialRecording` (None: record nothing)."""
        self._recorder = recorder

    def advance(self) -> bool:
        """One tick unless the trial has ended; at the time limit the outcome becomes ``timeout``.

        Returns whether the trial goes on. ``run`` and the paced browser station both step with it.
        """
        if self.outcome is None and self.ticks >= self._limit_ticks:
            self._release("timeout")
        if self.outcome is not None:
            return False
        self.tick()
        return self.outcome is None

    def run(self, recorder: TrialRecording | TrialHandle | None = None, *, stop: StopCheck | None = None) -> dict[str, Any]:
        """Run to the end (placed, time limit, invalid, or aborted when `stop` gives a reason); returns the summary."""
        self.attach(recorder)
        wall_start = time.perf_counter()
        while self.advance():
            if stop is not None and (why := stop()) is not None:
                self.abort(why)
        self.wall_time_s = time.perf_counter() - wall_start
        return self.summary()

    def summary(self) -> dict[str, Any]:
        """The trial's result; the field names are a contract (README).

        ``skills`` and ``failures`` are the whole trial's; ``steps`` has them per step of the task
        (per ring moved), with each step's ring, goal pin, start and the time its ring was placed.
        """
        spec = self.spec
        duration = self.t
        direct = self._direct_length()
        ticks = np.asarray(self._tick_ns, dtype=float) / 1e3 if self._tick_ns else np.zeros(1)
        steps = [
            {
                "ring": step.ring,
                "goal_pin": step.goal_pin,
                "start_s": step.start_s,
                "placed_s": step.placed_s,
                "skills": {skill: _skill_figures([acc]) for skill, acc in step.skills.items()},
                "failures": _failure_counts([step.failures]),
            }
            for step in self.steps
        ]
        failures = _failure_counts([step.failures for step in self.steps])
        drivers = WorkloadDrivers(
            duration_s=duration,
            failures=sum(step.failures.total for step in self.steps),
            clutches=self.teleop.clutch_count,
            mean_hand_force_N=self._hand_force_sum / max(duration, self.dt),
            path_ratio=self._path_length / direct if direct > 0 else 1.0,
        )
        return {
            "benchmark": spec.benchmark,
            "assist": spec.assist,
            "trainee": spec.trainee,
            "seed": spec.seed,
            "scene": spec.scene,
            "sct": assets.shown("sct_set", spec.sct_set),
            "fixture_overrides": dict(spec.fixture_overrides),
            "outcome": self.outcome,
            "success": self.outcome == "placed",
            "invalid_reason": self.invalid_reason,
            "duration_s": duration,
            "states": [[state, t] for state, t in self.engine.visited()],
            "skills": {skill: _skill_figures([step.skills[skill] for step in self.steps]) for skill in SKILLS},
            "failures": failures,
            "steps": steps,
            "steps_placed": sum(step.placed_s is not None for step in self.steps),
            "steps_total": len(self.scene.roles.steps),
            "clutch_count": self.teleop.clutch_count,
            "rcm_error_max_mm": self._rcm_max * 1e3,
            "tcp_error_max_mm": self._tcp_error_max * 1e3,
            "max_rendered_force_N": self._rendered_max,
            "tcp_path_length_m": self._path_length,
            "path_deviation_rms_mm": self._path_deviation_rms_mm(),
            "tcp_box_m": [list(self._tcp_low), list(self._tcp_high)],  # lowest and highest x, y, z
            "workload": workload_model().rating(drivers),
            "workload_synthetic": True,
            "workload_drivers": drivers.as_table(),
            "synthetic": self.device is not None and self.device.synthetic,  # a person's or a log's motion: False
            "device_backend": self.device.backend if self.device is not None else "replay",
            "device_counters": self.device.counters() if self.device is not None else {},
            "abort_reason": self.abort_reason,
            "safety": {
                **asdict(self.guard.counts),
                "input_age_max_ms": self._input_age_max * 1e3,
                "cut_reason": self.guard.cut_reason if self.outcome == "aborted" else None,
            },
            "sim_time_s": duration,
            "wall_time_s": getattr(self, "wall_time_s", 0.0),
            "ticks": self.ticks,
            "tick_us_p50": float(np.percentile(ticks, 50)),
            "tick_us_p99": float(np.percentile(ticks, 99)),
        }

    def _path_deviation_rms_mm(self) -> float | None:
        """The rms distance [mm] of the TCP from the curve the scene's path fixture pulls toward, while that fixture
        acts (is rendered, or computed only in an unassisted trial). None when it never did.

        Geometric, so it compares trials whatever the fixtures rendered (the skills' force sums scale with
        their stiffness).
        """
        if not self._path_tcp:
            return None
        curve = fixture_curve(self.scene).points(np.linspace(0.0, 1.0, PATH_SAMPLES))
        distances = cKDTree(curve).query(np.asarray(self._path_tcp))[0]
        return float(np.sqrt(np.mean(distances**2)) * 1e3)

    def _direct_length(self) -> float:
        """Reach, carry and place of each step as straight lines (along the drawn path on a path task) [m]."""
        here = np.asarray(self.scene.start.T_world_tcp[:3, 3])
        length = 0.0
        for step in self.scene.roles.steps:
            ring = self.ring_starts[step.ring][:3, 3]
            pin = np.asarray(self.scene.pin(step.goal_pin).base)
            length += float(np.linalg.norm(ring - here))
            if self.benchmark.along_path:
                points = self.scene.drawn_path("a task along the drawn path").point(np.linspace(0.0, 1.0, 400))
                along = float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))
                length += float(np.linalg.norm(points[0] - ring) + along + np.linalg.norm(pin - points[-1]))
            else:
                length += float(np.linalg.norm(pin - ring))
            here = pin
        return length


def _skill_figures(accumulators: list[_SkillAccumulator]) -> dict[str, float]:
    """A skill's figures summed over the given accumulators (steps)."""
    return {f.name: sum(getattr(acc, f.name) for acc in accumulators) for f in fields(_SkillAccumulator)}


def _failure_counts(records: list[_Failures]) -> dict[str, int]:
    """Failure counts summed over the given steps' records (paper 004's taxonomy, plus pad collisions)."""
    return {f.name: sum(getattr(r, f.name) for r in records) for f in fields(_Failures)}


def skill_metrics(summary: Mapping[str, Any]) -> dict[str, float]:
    """A trial summary's per-skill figures as the store's metrics: ``"<skill>.<figure>"`` -> value."""
    return {f"{skill}.{key}": value for skill, values in summary["skills"].items() for key, value in values.items()}


def trial_row(spec: TrialSpec, *, trial_index: int | None, synthetic: bool) -> TrialRow:
    """The store's description of a trial of this spec."""
    return TrialRow(
        benchmark=spec.benchmark,
        assist=spec.assist,
        trainee=spec.trainee,
        seed=spec.seed,
        scene=spec.scene,
        trial_index=trial_index,
        synthetic=synthetic,
    )


def begin_stored_trial(
    store: TrialStore, session_id: int, subject_id: int | None, spec: TrialSpec, *, trial_index: int | None, synthetic: bool
) -> TrialHandle:
    """The store's row for a trial of this spec (:meth:`TrialStore.begin_trial`), its series the trial loop's columns."""
    row = trial_row(spec, trial_index=trial_index, synthetic=synthetic)
    return store.begin_trial(session_id, subject_id, **asdict(row), columns=SERIES_COLUMNS)


def run_and_store(
    store: TrialStore,
    session_id: int,
    subject_id: int | None,
    spec: TrialSpec,
    *,
    trial_index: int | None = None,
    extra: Mapping[str, Any] | None = None,
    stop: StopCheck | None = None,
) -> dict[str, Any]:
    """Run one trial and store it (committed in one transaction at its end); its summary with `trial_id`.

    `extra` fields are added to the stored summary. `stop` (e.g. :func:`twinscope.app.stops.reason`)
    is asked between ticks: once it gives a reason the trial ends ``aborted`` and is stored so, with its
    series up to then. From the first tick to the commit a stop signal cannot cut in (:func:`stops.polled`).
    """
    loop = TrialLoop(spec)
    with stops.polled(), begin_stored_trial(store, session_id, subject_id, spec, trial_index=trial_index, synthetic=True) as handle:
        summary = {**loop.run(handle, stop=stop), **(extra or {})}
        handle.finish(summary["outcome"], summary, skill_metrics(summary))
    return {"trial_id": handle.trial_id, **summary}


WARM_UP = TrialSpec(benchmark=2, assist=True, trainee="intermediate", seed=0, time_limit_s=60.0)


def warm_up(spec: TrialSpec = WARM_UP) -> float:
    """Run one scripted trial, recorded into a throwaway store, and return its wall time [s].

    numba compiles a kernel (or loads it from its cache) when it is first called with a given
    combination of argument types, and the tick's kernels are first called in a trial's first ticks,
    some only once the ring is grasped. A loop that must keep to the wall clock (the station) runs
    this first, so no trial of its own stalls on that.
    """
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="twinscope-warm-up-") as folder, TrialStore.open(Path(folder)) as store:
        run_and_store(store, store.create_session("warm-up", "simulated"), None, spec)
    return time.perf_counter() - start
