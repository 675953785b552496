"""A scripted trainee: a stand-in for a person holding the haptic device.

Use: ``params = TraineeParameters.from_preset("novice")`` (presets in ``assets/trainees/dlr.toml``),
``trainee = ScriptedTrainee(params, scene, along_path, rng, mapping=..., device=...)``, then
:meth:`ScriptedTrainee.reset` at the start of a trial and :meth:`ScriptedTrainee.step` every tick;
each returns the :class:`OperatorAction` on the handle. Where each preset's numbers come from:
docs/calibration.md#trainee.

What it sees
------------
Each tick the caller passes an :class:`Observation` -- what the endoscope image shows: the
instrument's TCP pose and jaw opening, and the rings' poses -- together with the device's state (the
trainee feels its own hand on the handle). The static layout (pad, pins, the path drawn on the pad,
the rings' sizes) it knows from the scene, and the task as a person is told it: which ring goes onto
which pin, one after another (the scene's ``[[roles.steps]]``), and whether to carry it along the
drawn path (``along_path``). It never sees the SCOPE state or any fixture: assistance reaches it
only as force on the handle, which moves its hand.

Vision runs at ``vision_rate`` (video frames). The trainee acts on the frame ``visual_delay`` old;
every position it reads carries a perception error, redrawn each ``fixation_interval``, of standard
deviation ``perception_noise + perception_noise_ratio * d`` (d: distance from the instrument to the
object looked at), ``depth_perception_factor`` times larger along world z (depth in the image). It
reacts to surprises (the ring did not come up, the ring fell) ``reaction_time`` after seeing them.

What it plans
-------------
The intended TCP path is a sum of minimum-jerk submovements in world; one of length L lasts
``max(min_movement_time, 1.875 L / v)``, v = ``peak_speed`` on gross moves, ``fine_speed`` near
objects. A gross move (reach, lift, to the path, transport) is a series of submovements of at most
``move_chunk``, each aimed at the target as seen when it starts, ``reaction_time`` apart; it is
planned from where the TCP is seen, so a TCP error the servo's deadband lets stand is not carried
to the next target. Its last submovement, the one that reaches the target, is watched closely
(homing in): the drift so far stays as a posture error and the servo works with ``fine_deadband``,
so the TCP arrives on the target. Phases (:class:`Phase`):

wait ``start_delay`` -> reach (above the grasp point on the ring's tube, the jaws across the tube,
``hover_height`` up) -> align (corrective submovements until the seen error is within
``grasp_tolerance``) -> descend (straight down to ``grasp_height`` above the ring's centre, the
depth judged again each time the distance to the grasp point has halved, and once more from close
by, at least ``grasp_dwell`` still) -> close (the grip closes over ``grip_close_duration``) -> lift
(checking that the ring comes up, and that it does not stand in the jaws so steeply that its hole,
seen from above, leaves the pin less than ``place_tolerance`` of room; if either: regrasp) ->
benchmark 1: transport above the goal pin at ``carry_clearance`` over the highest pin; benchmark 2:
to the start of the drawn path, along it in overlapping submovements of ``path_step`` at
``path_speed`` (lifting the ring over any pin it comes near; the next one waits while the seen TCP
lags more than ``path_step`` behind the plan along the path, beyond the servo's deadband), then above the pin -> over_pin (the
ring's centre over the pin within ``place_tolerance``) -> lower (ring centre to ``release_height``
above the pad, corrected until within ``place_tolerance`` times ``depth_perception_factor``) ->
release (``release_dwell``, then the grip opens over ``grip_open_duration``) -> retreat
(``retreat_height``; a last look: if the ring is not on the pin, regrasp) -> the next step's ring:
wait (finding it in the image, ``reaction_time`` after the last look's frame has passed) -> reach
...; after the last step: done.

With probability ``misjudged_grasp_probability`` a descent aims ``misjudged_grasp_error`` beside
the tube (toward or away from the ring's centre). A ring seen ``drop_detect_distance`` from where it
should hang in the jaws has dropped. Both lead to regrasp: open, back off, wait until the ring lies
still, reach again, and carry on (on benchmark two from where the ring was lost on the path). The
task is on the pad: a ring seen off it (beside the pad or below its top) is not reached for; the
trainee waits, as a person would for the instructor to put it back, until the trial's time limit.

How it moves the handle
-----------------------
The hand's intended handle position is the trainee's internal model of the mapping (``mapping``:
motion scaling s, hand-eye rotation R_world_device) applied to the planned TCP position:

    p_intent = offset + R_device_world p_plan / s + drift + tremor

Each frame the offset integrates the seen TCP error e (plan minus seen TCP, both of the delayed
frame) beyond a deadband (``correction_deadband`` on gross moves, ``fine_deadband`` near objects):
d offset / dt = ``correction_gain`` R_device_world e / s -- a visual servo on where the TCP actually
is. When a planned movement would take the hand past ``clutch_threshold`` of the device's workspace
radius, the trainee presses the clutch, brings its hand back to the workspace centre over
``clutch_duration`` (the plan waits) and releases it.

The hand is an impedance holding the handle (:class:`~twinscope.app.operator.hand.HandImpedance`, the same
law as a person's hand in the browser station; device frame, at the handle origin):

    f = K (p_intent - p_handle) + D (v_intent - v_handle)
    m = K_r log(R_intent R_handle^T) - D_r w_handle
    f_grip = K_g (g_intent - g_handle) + D_g (dg_intent/dt - dg_handle/dt)

(K = ``hand_stiffness`` ... ``grip_damping``), so a rendered force F moves the handle by about F / K
and the TCP by s F / K before the visual servo reacts. The set point lets a steady push lead instead
of holding against it: the offset also follows the handle, d offset / dt = ``guidance_yield``
(p_handle - p_intent), so at frequencies below the yield rate the hand gives way to a fixture
instead of fighting it; without a rendered force the term does almost nothing. It gives way
sideways and ahead, never back against the planned motion: a person guided along a path keeps
pressing on along it (the logged follow_path forces of 11-25 N did not stop the participants at
their path speed), where a set point yielding in every direction stalls the tool behind the plan. Tremor is
band-limited noise (a resonator at ``tremor_frequency``, ``tremor_bandwidth`` wide, RMS
``tremor_amplitude`` per axis of the intent). Drift is a smoothed Ornstein-Uhlenbeck offset (time
constant ``drift_time_constant``, stationary std per axis ``drift_amplitude`` on gross moves and
``fine_drift_amplitude`` near objects); on settling into careful work the drift so far stays as a
posture error for the servo to find.

The handle's orientation is a posture plus a wander, both world rotations of the TCP taken to the
handle through the internal model of the mapping:

    R_intent = exp(R_device_world (s(t) phi_posture + phi_wander)) R_rest

The posture phi_posture is drawn once a trial: the jaws tilted from the vertical (heading kept) by
a rotation of ``posture_tilt`` about the horizontal axis at ``posture_tilt_azimuth`` from world x,
plus ``posture_spread`` per horizontal axis; it is the turn from the TCP orientation seen at the
start, so the same attitude whatever the start. The wrist turns to it on the first reach: s(t) goes
from 0 to 1 as a minimum-jerk profile over ``posture_turn_duration``. The wander phi_wander is a
smoothed Ornstein-Uhlenbeck rotation (time constant ``rotation_drift_time_constant``, stationary
std ``rotation_drift_amplitude`` about each horizontal world axis -- the tilt -- and
``heading_drift_amplitude`` about world z), the same near objects and on gross moves. While the
clutch is pressed the hand holds the orientation (a turn would not reach the TCP) and the turn
waits, on the plan's clock.

Every random choice comes from the ``numpy.random.Generator`` passed in, in a fixed order: a seed
fixes the trajectory. The per-tick arithmetic (plan, tremor, drift, offset, intent) is compiled, in
:mod:`twinscope.app.operator.trainee_kernel`; the decisions, once a video frame, stay here.

Legend: p_* positions [m], R_* rotations, v_* [m/s], world frame unless named; ``device`` is the
haptic device's base frame, ``handle`` its handle.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from enum import Enum
from pathlib import Path
from typing import NamedTuple, assert_never

import numpy as np
from scipy.linalg import solve_discrete_lyapunov

import twinscope.app.operator.trainee_kernel as kernel
from twinscope.app.operator.device import DeviceParameters, DeviceState
from twinscope.app.operator.hand import HandImpedance
from twinscope.app.operator.teleop import TeleopParameters
from twinscope.twin.config import check_ranges, field_names, parameter, read_asset
from twinscope.twin.errors import InvalidCommandError, ParameterError, UnknownNameError
from twinscope.twin.scene import Scene
from twinscope.twin.spatial import log3, rotation_from_vector


@dataclass(frozen=True, kw_only=True)
class TraineeParameters:
    """Everything that makes one synthetic trainee; presets in ``assets/trainees/dlr.toml``."""

    # Timing of perception and action.
    start_delay: float = parameter("s", 0.0, 60.0)  # from the trial's start to the first movement
    reaction_time: float = parameter("s", 0.0, 5.0)  # from seeing a surprise to acting on it
    visual_delay: float = parameter("s", 0.0, 1.0)  # age of the frame the trainee acts on
    vision_rate: float = parameter("Hz", 1.0, 1000.0)  # frames the trainee looks at per second
    fixation_interval: float = parameter("s", 0.01, 5.0, low_open=True)  # a perception error holds this long
    # Movement.
    peak_speed: float = parameter("m/s", 0.0, 1.0, low_open=True)  # TCP, gross moves
    fine_speed: float = parameter("m/s", 0.0, 1.0, low_open=True)  # TCP, moves near objects
    path_speed: float = parameter("m/s", 0.0, 1.0, low_open=True)  # mean TCP speed along the drawn path
    path_step: float = parameter("m", 0.0, 0.1, low_open=True)  # arc length per path submovement
    move_chunk: float = parameter("m", 0.0, 0.2, low_open=True)  # longest gross submovement
    min_movement_time: float = parameter("s", 0.0, 5.0, low_open=True)  # shortest submovement
    # Visual servo.
    correction_gain: float = parameter("1/s", 0.0, 20.0)  # integral gain on the seen TCP error
    correction_deadband: float = parameter("m", 0.0, 0.05)  # unnoticed TCP error on gross moves
    fine_deadband: float = parameter("m", 0.0, 0.01)  # unnoticed TCP error near objects
    perception_noise: float = parameter("m", 0.0, 0.02)  # std of a perceived position, close up
    perception_noise_ratio: float = parameter("-", 0.0, 1.0)  # extra std per metre of distance
    depth_perception_factor: float = parameter("-", 1.0, 10.0)  # along world z (image depth)
    grasp_tolerance: float = parameter("m", 0.0, 0.01, low_open=True)  # accepted seen error above the ring
    place_tolerance: float = parameter("m", 0.0, 0.01, low_open=True)  # accepted seen ring-pin error
    # Task geometry as the trainee does it.
    grasp_height: float = parameter("m", -0.01, 0.01)  # TCP above the ring's centre when grasping
    hover_height: float = parameter("m", 0.0, 0.05, low_open=True)  # above the grasp point before descending
    carry_clearance: float = parameter("m", 0.0, 0.05)  # ring bottom above the highest pin on free moves
    release_height: float = parameter("m", 0.0, 0.05)  # ring centre above the pad when the jaws open
    retreat_height: float = parameter("m", 0.0, 0.05)  # TCP lift after releasing
    # Grip.
    grasp_dwell: float = parameter("s", 0.0, 5.0)  # still above/at the ring before closing
    grip_close_duration: float = parameter("s", 0.01, 5.0)
    grip_open_duration: float = parameter("s", 0.01, 5.0)
    release_dwell: float = parameter("s", 0.0, 5.0)  # still at the release height before opening
    # Mistakes.
    misjudged_grasp_probability: float = parameter("-", 0.0, 1.0)  # per grasp attempt
    misjudged_grasp_error: float = parameter("m", 0.0, 0.02)  # aim error of a misjudged grasp
    drop_detect_distance: float = parameter("m", 0.0, 0.05, low_open=True)  # ring this far off the jaws = dropped
    # Hand.
    tremor_amplitude: float = parameter("m", 0.0, 0.01)  # RMS per axis of the intent
    tremor_frequency: float = parameter("Hz", 1.0, 30.0)
    tremor_bandwidth: float = parameter("Hz", 0.1, 10.0)
    drift_amplitude: float = parameter("m", 0.0, 0.05)  # stationary std per axis of the intent, gross moves
    fine_drift_amplitude: float = parameter("m", 0.0, 0.05)  # the same near objects and at rest
    drift_time_constant: float = parameter("s", 0.01, 100.0)
    rotation_drift_amplitude: float = parameter("rad", 0.0, 1.0)  # stationary std about each horizontal world axis (tilt)
    heading_drift_amplitude: float = parameter("rad", 0.0, 1.0)  # stationary std about world z (heading)
    rotation_drift_time_constant: float = parameter("s", 0.01, 100.0)
    posture_tilt: float = parameter("rad", 0.0, 1.0)  # mean tilt of the jaws from the vertical the wrist settles into
    posture_tilt_azimuth: float = parameter("rad", -math.pi, math.pi)  # the tilt's rotation axis, from world x about z
    posture_spread: float = parameter("rad", 0.0, 0.5)  # std per horizontal axis of a trial's posture
    posture_turn_duration: float = parameter("s", 0.01, 30.0, low_open=True)  # the turn to the posture on the first reach
    hand_stiffness: float = parameter("N/m", 0.0, 5000.0, low_open=True)
    hand_damping: float = parameter("N s/m", 0.0, 100.0)
    hand_rotational_stiffness: float = parameter("N m/rad", 0.0, 20.0, low_open=True)
    hand_rotational_damping: float = parameter("N m s/rad", 0.0, 1.0)
    grip_stiffness: float = parameter("N/rad", 0.0, 500.0, low_open=True)
    grip_damping: float = parameter("N s/rad", 0.0, 10.0)
    guidance_yield: float = parameter("1/s", 0.0, 20.0)  # the hand's set point gives way to a push at this rate
    # Clutch.
    clutch_threshold: float = parameter("-", 0.1, 1.0)  # fraction of the workspace radius
    clutch_duration: float = parameter("s", 0.05, 5.0)  # clutch pressed while re-centring

    def __post_init__(self) -> None:
        check_ranges(self)

    @classmethod
    def from_preset(cls, name: str, overrides: Mapping[str, float] | None = None, *, presets: str | Path = "dlr") -> TraineeParameters:
        """A preset of a trainee preset file (shipped by name, ``dlr``, or by path) with some parameters replaced.

        Unknown preset or parameter names raise :class:`UnknownNameError` listing the valid ones.
        """
        table = _read_presets(presets)
        if name not in table:
            raise UnknownNameError("trainee preset", name, sorted(table), hint=f" in the trainee preset file {str(presets)!r}")
        params = table[name]
        if overrides:
            valid = field_names(cls)
            for key in overrides:
                if key not in valid:
                    raise UnknownNameError("trainee parameter", key, valid)
            params = replace(params, **dict(overrides))
        return params


def trainee_presets(presets: str | Path = "dlr") -> list[str]:
    """Names of the presets in a trainee preset file (the shipped ``dlr``, assets/trainees/dlr.toml, by default)."""
    return sorted(_read_presets(presets))


def _read_presets(presets: str | Path) -> dict[str, TraineeParameters]:
    return read_asset(dict[str, TraineeParameters], "trainees", presets)


class Observation(NamedTuple):
    """What the trainee sees this tick (the endoscope image), world frame."""

    t: float  # simulation time [s]
    T_world_tcp: np.ndarray  # 4x4 pose of the instrument's TCP (x: the jaws close along it; z: along the jaws)
    gripper_angle: float  # jaw opening [rad]
    T_world_rings: Mapping[str, np.ndarray]  # ring name -> 4x4 pose (origin at the ring's centre, z along its axis)


class OperatorAction(NamedTuple):
    """What the trainee does to the device this tick."""

    hand_wrench: np.ndarray  # (6,) [f; m] on the handle, device axes, moment about the handle origin [N, N m]
    hand_grip_force: float  # on the grip's finger pads [N], positive opening
    clutch_pressed: bool


class Phase(Enum):
    WAIT = "wait"
    REACH = "reach"
    ALIGN = "align"
    DESCEND = "descend"
    CLOSE = "close"
    LIFT = "lift"
    REGRASP = "regrasp"
    TO_PATH = "to_path"
    FOLLOW_PATH = "follow_path"
    TRANSPORT = "transport"
    OVER_PIN = "over_pin"
    LOWER = "lower"
    RELEASE = "release"
    RETREAT = "retreat"
    DONE = "done"


# Phases near objects use the fine deadband (the trainee watches closely).
_FINE_PHASES = frozenset(
    {Phase.WAIT, Phase.ALIGN, Phase.DESCEND, Phase.CLOSE, Phase.OVER_PIN, Phase.LOWER, Phase.RELEASE, Phase.RETREAT, Phase.DONE}
)
# Phases in which the trainee believes it holds the ring and watches for a drop.
_CARRYING_PHASES = frozenset({Phase.TO_PATH, Phase.FOLLOW_PATH, Phase.TRANSPORT, Phase.OVER_PIN, Phase.LOWER})


class _Submovements:
    """A position as a base plus overlapping minimum-jerk displacements, on the plan's own clock.

    Works on a :data:`~twinscope.app.operator.trainee_kernel.PLAN` array of shape (1,), the record the
    compiled tick evaluates (the trainee's ``plan``); it starts at `start` with no submovements.
    """

    def __init__(self, plan: np.ndarray, start: Sequence[float]) -> None:
        self.plan = plan
        self._header = plan[0]
        self._header["base"] = start
        self._header["first"] = self._header["end"] = 0

    @property
    def base(self) -> list[float]:
        return self._header["base"].tolist()

    @base.setter
    def base(self, p: Sequence[float]) -> None:
        self._header["base"] = p

    def add(self, t0: float, duration: float, delta: list[float]) -> None:
        header = self._header
        moves = header["moves"]
        first, end = int(header["first"]), int(header["end"])
        if end == kernel.MAX_MOVES:  # full: the active moves go up front
            if first == 0:
                raise InvalidCommandError(f"a plan holds at most {kernel.MAX_MOVES} overlapping submovements")
            moves[: end - first] = moves[first:end].copy()
            first, end = 0, end - first
            header["first"] = first
        moves[end] = (t0, duration, delta)
        header["end"] = end + 1

    def end(self) -> list[float]:
        """Where the plan ends when every submovement is done."""
        return list(kernel.plan_end(self.plan))

    def idle(self) -> bool:
        return bool(self._header["first"] == self._header["end"])

    def evaluate(self, t: float) -> tuple[list[float], list[float]]:
        """Position [m] and velocity [m/s] at plan time t; finished submovements fold into the base."""
        x, y, z, vx, vy, vz = kernel.evaluate_plan(self.plan, t)
        return [x, y, z], [vx, vy, vz]

    def freeze(self, t: float) -> None:
        """Stop where the plan is at time t."""
        self.base = self.evaluate(t)[0]
        self._header["first"] = self._header["end"] = 0


class _Frame(NamedTuple):
    """One video frame as stored by the trainee (world positions and axes)."""

    p_plan: list[float]  # where the trainee meant the TCP to be when the frame was shown
    p_tcp: tuple[float, float, float]
    x_tcp: tuple[float, float, float]  # the jaws' closing direction
    p_ring: tuple[float, float, float]
    z_ring: tuple[float, float, float]  # the ring's axis
    gripper_angle: float


def _smoothed_drift(dt: float, time_constant: float) -> tuple[float, float]:
    """Decay a and noise gain b of the drift filter u' = a u + b w, d' = a d + (1 - a) u.

    b makes d's stationary standard deviation 1 for unit white noise w (discrete Lyapunov equation).
    """
    a = math.exp(-dt / time_constant)
    A = np.array([[a, 0.0], [1.0 - a, a]])
    B = np.array([[1.0], [0.0]])
    covariance = solve_discrete_lyapunov(A, B @ B.T)
    return a, 1.0 / math.sqrt(covariance[1, 1])


def _norm(v: Sequence[float]) -> float:
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def _sub(a: Sequence[float], b: Sequence[float]) -> list[float]:
    return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]


def _jaws_down(R_world_tcp: np.ndarray) -> np.ndarray:
    """The TCP's orientation with the jaws (z) pointing straight down and the heading (x, levelled) kept."""
    x = np.array([R_world_tcp[0, 0], R_world_tcp[1, 0], 0.0])
    length = float(np.linalg.norm(x))
    x = x / length if length > 1e-6 else np.array([1.0, 0.0, 0.0])
    z = np.array([0.0, 0.0, -1.0])
    return np.column_stack([x, np.cross(z, x), z])


class ScriptedTrainee:
    """A synthetic person at the device; :meth:`reset` at the start of a trial, then :meth:`step` each tick."""

    def __init__(
        self,
        params: TraineeParameters,
        scene: Scene,
        along_path: bool,
        rng: np.random.Generator,
        *,
        mapping: TeleopParameters,
        device: DeviceParameters,
        dt: float = 0.001,
    ) -> None:
        if not (math.isfinite(dt) and dt > 0.0):
            raise ParameterError(f"trainee dt [s] must be a positive finite number, got {dt!r}")
        self.params = params
        self.along_path = along_path
        self.dt = dt
        self._rng = rng
        # What the trainee knows of the layout and the task.
        self._scene = scene
        self._pad_top = scene.pad.top_z
        self._pad_center, self._pad_size = scene.pad.center, scene.pad.size
        self._pins = [(p.base[0], p.base[1], p.radius, p.base[2] + p.height) for p in scene.pins]
        self._release_ring_z = self._pad_top + params.release_height
        drawn = scene.drawn_path("a task along the drawn path") if along_path else None
        points = drawn.point(np.linspace(0.0, 1.0, 2001)) if drawn is not None else np.zeros((1, 3))
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
        self._path_points, self._path_arc = points, arc
        # Internal model of the mapping and of the device.
        self._scale = mapping.motion_scaling
        self._R_dw = mapping.R_world_device.T.tolist()
        # The per-tick record the compiled tick works on (trainee_kernel.TRAINEE); the constants first.
        self._record = np.zeros(1, kernel.TRAINEE)
        record = self._record[0]
        record["R_device_world_scaled"] = mapping.R_world_device.T / mapping.motion_scaling
        record["dt"] = dt
        record["yield_per_tick"] = params.guidance_yield * dt
        record["clutch"]["duration"] = params.clutch_duration
        # Views of the record's parts that the decisions below set.
        self._tremor, self._drift, self._grip_move, self._clutch = record["tremor"], record["drift"], record["grip"], record["clutch"]
        self._offset, self._offset_rate, self._noise = record["offset"], record["offset_rate"], record["noise"]
        self._p_plan, self._p_intent, self._v_intent = record["p_plan"], record["p_intent"], record["v_intent"]
        self._hand = HandImpedance.of(params)
        self._workspace_radius = device.translation.workspace_radius
        self._grip_open = device.grip.angle_max
        self._grip_closed = device.grip.angle_min
        # Vision, in frames.
        self._frame_ticks = max(1, round(1.0 / (params.vision_rate * dt)))
        self._frame_dt = self._frame_ticks * dt
        self._delay_frames = round(params.visual_delay / self._frame_dt)
        # Tremor: an AR(2) resonator per axis, x_n = a1 x_{n-1} + a2 x_{n-2} + g w_n, scaled to its RMS.
        radius = math.exp(-math.pi * params.tremor_bandwidth * dt)
        a1 = 2.0 * radius * math.cos(2.0 * math.pi * params.tremor_frequency * dt)
        a2 = -radius * radius
        unit_variance = (1.0 - a2) / ((1.0 + a2) * ((1.0 - a2) ** 2 - a1**2))
        self._tremor["a1"], self._tremor["a2"] = a1, a2
        self._tremor["gain"] = params.tremor_amplitude / math.sqrt(unit_variance)
        # Drift: an Ornstein-Uhlenbeck state u smoothed by a first-order lag with the same time
        # constant, so the drift has no velocity jumps.
        self._drift["decay"], self._drift_gain = _smoothed_drift(dt, params.drift_time_constant)
        # The orientation wanders the same way (world axes: tilt about x and y, heading about z), updated every frame.
        self._rot_drift_decay, gain = _smoothed_drift(self._frame_dt, params.rotation_drift_time_constant)
        tilt, heading = params.rotation_drift_amplitude, params.heading_drift_amplitude
        self._rot_drift_gains = (gain * tilt, gain * tilt, gain * heading)

    def _take_step(self, index: int) -> None:
        """Turn to step `index` of the task: its ring and the pin it goes on (the scene's [[roles.steps]])."""
        step = self._scene.roles.steps[index]
        self._step = index
        self._ring_name = step.ring
        self._ring = self._scene.ring(step.ring)
        pin_ = self._scene.pin(step.goal_pin)
        self._pin_xy = (pin_.base[0], pin_.base[1])
        self._pin_radius = pin_.radius
        self._pin_top = pin_.base[2] + pin_.height
        highest_pin = max(top for _, _, _, top in self._pins)
        self._carry_tcp_z = highest_pin + self._ring.tube_radius + self.params.carry_clearance + self.params.grasp_height
        self._path_index = 0

    # ------------------------------------------------------------------ public state
    @property
    def phase(self) -> Phase:
        return self._phase

    @property
    def done(self) -> bool:
        return self._phase is Phase.DONE

    @property
    def regrasps(self) -> int:
        """Regrasps so far (failed or misjudged grasps and drops)."""
        return self._regrasps

    @property
    def p_device_intent(self) -> np.ndarray:
        """The hand's intended handle position, device frame [m] (tremor and drift included)."""
        return self._p_intent.copy()

    @property
    def p_world_plan(self) -> np.ndarray:
        """Where the trainee means the TCP to be now, world [m]."""
        return self._p_plan.copy()

    # ------------------------------------------------------------------ trial
    def reset(self, observation: Observation, device_state: DeviceState) -> OperatorAction:
        """Start a trial: the hand rests on the handle where it is; the plan starts at the seen TCP."""
        self._take_step(0)
        self._wait_until = self.params.start_delay
        frame = self._frame_of(observation, self._p_of(observation.T_world_tcp))
        p_tcp = frame.p_tcp
        self._t = observation.t
        self._plan_t = 0.0
        self._tick = 0
        self._plan = _Submovements(self._record["plan"], p_tcp)
        record = self._record
        record["offset_rate"] = record["v_plan"] = record["v_intent"] = 0.0
        self._tremor["previous"] = self._tremor["older"] = 0.0
        self._drift["value"] = self._drift["source"] = self._drift["gain"] = 0.0
        self._clutch["pressed"], self._clutch["delta"] = False, 0.0
        self._p_plan[:] = p_tcp
        p_handle = device_state.T_device_handle[:3, 3].tolist()
        ideal = self._to_device(p_tcp, offset=False)
        self._offset[:] = [p_handle[i] - ideal[i] for i in range(3)]
        self._p_intent[:] = p_handle
        self._R_rest = device_state.T_device_handle[:3, :3].copy()
        self._R_intent = self._R_rest.copy()
        self._rot_drift = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))  # drift, its source
        self._posture_turn = self._draw_posture_turn(observation.T_world_tcp[:3, :3])
        self._posture_t0: float | None = None  # plan time [s] the turn to the posture began (the first reach)
        self._frames: deque[_Frame] = deque([frame] * (self._delay_frames + 1), maxlen=self._delay_frames + 1)
        self._draw_noise()
        self._fixation_until = -math.inf
        self._depth_judged_at = math.inf  # [m] the TCP's distance from the grasp point when the depth was last judged
        self._descent_end: list[float] = list(p_tcp)  # where the descent goes
        self._fix_target = [0.0, 0.0, 0.0]
        self._fix_tcp = [0.0, 0.0, 0.0]
        self._grip_move["start_angle"] = self._grip_move["end_angle"] = device_state.grip_angle
        self._grip_move["t0"], self._grip_move["duration"] = self._t, 1.0
        self._grip_done = self._t + 1.0
        self._clutch_until: float | None = None
        self._clutch["t0"] = self._t
        self._reaction: tuple[float, Phase] | None = None
        self._regrasps = 0
        self._ring_offset = [0.0, 0.0, -self.params.grasp_height]
        self._grasp_target: list[float] = list(p_tcp)
        self._ring_rest_z = frame.p_ring[2]
        self._jaws_open = frame.gripper_angle  # the jaw opening seen at the start: "open"
        self._goal, self._goal_reached = list(p_tcp), True
        self._phase = Phase.WAIT
        self._fine = True  # the phase is one near objects (_FINE_PHASES)
        self._enter(Phase.WAIT)
        return self._act(device_state)

    def step(self, observation: Observation, device_state: DeviceState) -> OperatorAction:
        """One tick: look (every video frame), plan, and push on the handle."""
        self._t = observation.t
        self._tick += 1
        if self._clutch_until is None:
            self._plan_t += self.dt
        if self._tick % self._frame_ticks == 0:
            self._look(observation)
        return self._act(device_state)

    # ------------------------------------------------------------------ perception
    @staticmethod
    def _p_of(T: np.ndarray) -> list[float]:
        return [T.item(0, 3), T.item(1, 3), T.item(2, 3)]

    def _frame_of(self, obs: Observation, p_plan: list[float]) -> _Frame:
        """The frame shown now, stored with p_plan (a list the frame keeps)."""
        T_tcp, T_ring = obs.T_world_tcp, obs.T_world_rings[self._ring_name]
        finite = T_tcp.shape == (4, 4) and T_ring.shape == (4, 4) and math.isfinite(obs.gripper_angle)
        if finite:
            finite, p_tcp, x_tcp, p_ring, z_ring = kernel.seen_poses(T_tcp, T_ring)
        if not finite:
            raise InvalidCommandError("the trainee's observation must hold finite 4x4 poses and a finite gripper angle")
        return _Frame(p_plan, p_tcp, x_tcp, p_ring, z_ring, obs.gripper_angle)

    def _perceived(self, p: Sequence[float], distance: float, unit_error: list[float]) -> list[float]:
        """A position as perceived at a distance [m] from the instrument, with this fixation's error."""
        prm = self.params
        sigma = prm.perception_noise + prm.perception_noise_ratio * distance
        return [
            p[0] + sigma * unit_error[0],
            p[1] + sigma * unit_error[1],
            p[2] + sigma * prm.depth_perception_factor * unit_error[2],
        ]

    def _seen_target(self, p: list[float], frame: _Frame) -> list[float]:
        return self._perceived(p, _norm(_sub(p, frame.p_tcp)), self._fix_target)

    def _grasp_point(self, frame: _Frame) -> list[float]:
        """TCP position for grasping the ring's tube with the jaws across it: on the tube's side where the
        ring's centre lies along the jaws' +x, as the people of the logs grasped it (the scene's
        ``[logs] tcp_yaw``), ``grasp_height`` above the tube's centre."""
        n, x = frame.z_ring, frame.x_tcp
        along = x[0] * n[0] + x[1] * n[1] + x[2] * n[2]
        u = [x[0] - along * n[0], x[1] - along * n[1], x[2] - along * n[2]]
        length = _norm(u)
        if length < 1e-6:  # the jaws close along the ring's axis: any radial direction will do
            u, length = [1.0, 0.0, 0.0], 1.0
        r = self._ring.major_radius / length
        c = frame.p_ring
        return [c[0] - r * u[0], c[1] - r * u[1], c[2] - r * u[2] + self.params.grasp_height]

    # ------------------------------------------------------------------ vision frame: decide
    def _look(self, obs: Observation) -> None:
        prm = self.params
        self._frames.append(self._frame_of(obs, self._p_plan.tolist()))
        frame = self._frames[0]  # the delayed frame the trainee acts on
        if self._t >= self._fixation_until:
            self._fixation_until = self._t + prm.fixation_interval
            draw = self._rng.standard_normal(6).tolist()
            self._fix_target, self._fix_tcp = draw[:3], draw[3:]
        self._drift_rotation()
        if self._clutch_until is not None:
            if self._t >= self._clutch_until:
                self._offset += self._clutch["delta"]
                self._clutch_until = None
                self._clutch["pressed"] = False
            return
        self._correct(frame)
        self._check_clutch()
        if self._reaction is not None:
            when, phase = self._reaction
            if self._t >= when:
                self._reaction = None
                self._enter(phase)
            return
        self._decide(frame)

    def _servo_error(self, frame: _Frame) -> list[float]:
        """The seen TCP error (plan minus seen TCP, world) beyond the deadband: what the servo will remove."""
        prm = self.params
        x, y, z = frame.p_plan
        c0, c1, c2 = self._perceived(frame.p_tcp, 0.0, self._fix_tcp)
        e0, e1, e2 = x - c0, y - c1, z - c2
        size = math.sqrt(e0 * e0 + e1 * e1 + (e2 / prm.depth_perception_factor) ** 2)
        band = prm.fine_deadband if self._fine else prm.correction_deadband
        if size <= band:
            return [0.0, 0.0, 0.0]
        k = 1.0 - band / size
        return [e0 * k, e1 * k, e2 * k]

    def _correct(self, frame: _Frame) -> None:
        """Integrate the seen TCP error beyond the deadband into the offset (the visual servo)."""
        k = self.params.correction_gain
        d = self._to_device(self._servo_error(frame), offset=False)
        self._offset_rate[:] = [k * d[0], k * d[1], k * d[2]]

    def _correction(self, wanted: list[float], frame: _Frame) -> list[float]:
        """A corrective submovement: the seen TCP displacement wanted, less what the servo will do anyway."""
        pending = self._servo_error(frame)
        return [wanted[0] - pending[0], wanted[1] - pending[1], wanted[2] - pending[2]]

    def _check_clutch(self) -> None:
        """Clutch and re-centre when the planned movement would take the hand past the threshold."""
        prm = self.params
        reach = prm.clutch_threshold * self._workspace_radius
        end = self._to_device(self._plan.end())
        if self._phase is Phase.DONE or _norm(end) <= reach:
            return
        nominal = self._to_device(self._p_plan.tolist())
        if _norm(_sub(end, nominal)) > reach:  # re-centring would not make room: carry on to the wall
            return
        self._clutch_until = self._t + prm.clutch_duration
        self._offset_rate[:] = 0.0
        self._clutch["delta"] = [-nominal[0], -nominal[1], -nominal[2]]
        self._clutch["t0"] = self._t
        self._clutch["pressed"] = True

    def _decide(self, frame: _Frame) -> None:
        prm = self.params
        phase = self._phase
        idle_for = self._plan_t - self._idle_since if self._plan.idle() else -1.0
        if self._carrying:
            expected = [frame.p_tcp[i] + self._ring_offset[i] for i in range(3)]
            if _norm(_sub(frame.p_ring, expected)) > prm.drop_detect_distance:
                self._react(Phase.REGRASP)
                return
        match phase:
            case Phase.WAIT:
                if self._t >= self._wait_until:
                    self._enter(Phase.REACH)
            case Phase.REACH:
                self._gross_move(frame, idle_for, Phase.ALIGN)
            case Phase.ALIGN:
                if idle_for >= prm.visual_delay:
                    self._grasp_target = self._grasp_point(frame)
                    target = self._seen_target(self._hover(self._grasp_target), frame)
                    error = _sub(target, self._perceived(frame.p_tcp, 0.0, self._fix_tcp))
                    if math.hypot(error[0], error[1]) <= prm.grasp_tolerance:
                        self._enter(Phase.DESCEND)
                    else:
                        self._move(self._correction(error, frame), prm.fine_speed)
            case Phase.DESCEND:
                distance = _norm(_sub(self._grasp_target, frame.p_tcp))
                if idle_for >= max(prm.visual_delay, prm.grasp_dwell):
                    # Depth is judged again from close by; the lateral aim is not questioned.
                    seen_z = self._seen_target(self._grasp_target, frame)[2]
                    error_z = seen_z - self._perceived(frame.p_tcp, 0.0, self._fix_tcp)[2]
                    if abs(error_z) <= prm.grasp_tolerance * prm.depth_perception_factor:
                        self._enter(Phase.CLOSE)
                    else:
                        self._move([0.0, 0.0, self._correction([0.0, 0.0, error_z], frame)[2]], prm.fine_speed)
                elif not self._plan.idle() and distance <= 0.5 * self._depth_judged_at:
                    # Watching the jaws come down: at half the distance of the last judgement, the depth is judged again.
                    self._depth_judged_at = distance
                    seen_z = self._seen_target(self._grasp_target, frame)[2]
                    if abs(seen_z - self._descent_end[2]) > prm.grasp_tolerance * prm.depth_perception_factor:
                        self._descent_end[2] = seen_z  # a new submovement from where the plan is, to the new depth
                        self._plan.freeze(self._plan_t)
                        self._move(_sub(self._descent_end, self._plan.end()), prm.fine_speed)
            case Phase.CLOSE:
                if self._t >= self._grip_done:
                    self._enter(Phase.LIFT)
            case Phase.LIFT:
                rise = frame.p_tcp[2] - self._grasp_target[2]
                if rise >= 0.5 * prm.hover_height:  # by now the ring should be coming up with the jaws
                    if frame.p_ring[2] - self._ring_rest_z < 0.5 * rise:
                        self._react(Phase.REGRASP)
                        return
                    if idle_for >= 0.0 and self._goal_reached:
                        if not self._ring_fits_over_pin(frame):  # held standing up in the jaws: put it down, grasp again
                            self._react(Phase.REGRASP)
                            return
                        self._ring_offset = _sub(frame.p_ring, frame.p_tcp)
                        path_left = self.along_path and self._path_index * prm.path_step < self._path_arc[-1]
                        self._enter(Phase.TO_PATH if path_left else Phase.TRANSPORT)
                        return
                if not self._goal_reached and idle_for >= prm.reaction_time:
                    self._gross_chunk(frame)
            case Phase.REGRASP:
                # A ring that fell off the pad is out of the task: the trainee waits for it to be put back.
                ready = self._jaws_seen_open(frame) and idle_for >= prm.reaction_time and self._ring_is_still()
                if ready and self._on_pad(frame.p_ring):
                    self._enter(Phase.REACH)
            case Phase.TO_PATH:
                self._gross_move(frame, idle_for, Phase.FOLLOW_PATH)
            case Phase.FOLLOW_PATH:
                self._follow_path(frame)
            case Phase.TRANSPORT:
                self._gross_move(frame, idle_for, Phase.OVER_PIN)
            case Phase.OVER_PIN:
                if idle_for >= prm.visual_delay:
                    error = self._ring_to_pin(frame)
                    if math.hypot(error[0], error[1]) <= prm.place_tolerance:
                        self._enter(Phase.LOWER)
                    else:
                        delta = self._correction(error, frame)
                        self._move([delta[0], delta[1], 0.0], prm.fine_speed)
            case Phase.LOWER:
                if idle_for >= prm.visual_delay:
                    error_z = self._release_ring_z - self._perceived(frame.p_ring, 0.0, self._fix_tcp)[2]
                    if abs(error_z) <= prm.place_tolerance * prm.depth_perception_factor:
                        self._enter(Phase.RELEASE)
                    else:
                        self._move([0.0, 0.0, self._correction([0.0, 0.0, error_z], frame)[2]], prm.fine_speed)
            case Phase.RELEASE:
                if self._jaws_seen_open(frame):
                    self._enter(Phase.RETREAT)
            case Phase.RETREAT:
                if idle_for >= prm.visual_delay:  # a last look: is the ring on the pin?
                    if not self._ring_seen_on_pin(frame):
                        self._enter(Phase.REGRASP)
                    elif self._step + 1 < len(self._scene.roles.steps):
                        # On to the next ring: it is found in the image once the frames since the turn have been seen.
                        self._take_step(self._step + 1)
                        self._wait_until = self._t + (self._delay_frames + 1) * self._frame_dt + prm.reaction_time
                        self._enter(Phase.WAIT)
                    else:
                        self._enter(Phase.DONE)
            case Phase.DONE:
                pass
            case _:
                assert_never(phase)

    def _enter(self, phase: Phase) -> None:
        """Start a phase: plan its movement from the latest (delayed) frame."""
        prm = self.params
        frame = self._frames[0]
        fine = phase in _FINE_PHASES
        if fine and not self._fine:
            self._settle()
        self._phase, self._fine, self._carrying = phase, fine, phase in _CARRYING_PHASES
        self._drift["gain"] = self._drift_gain * (prm.fine_drift_amplitude if fine else prm.drift_amplitude)
        self._idle_since = self._plan_t
        match phase:
            case Phase.WAIT | Phase.ALIGN | Phase.OVER_PIN | Phase.DONE:
                pass
            case Phase.REACH:
                if self._posture_t0 is None:  # the wrist turns to its posture on the way to the ring
                    self._posture_t0 = self._plan_t
                self._grasp_target = self._grasp_point(frame)
                self._ring_rest_z = frame.p_ring[2]
                self._start_gross_move(self._hover(self._grasp_target), frame)
            case Phase.DESCEND:
                # Straight down from the aligned hover point to the seen grasp height.
                self._depth_judged_at = _norm(_sub(self._grasp_target, frame.p_tcp))
                delta = [0.0, 0.0, self._seen_target(self._grasp_target, frame)[2] - self._plan.end()[2]]
                if self._rng.random() < prm.misjudged_grasp_probability:  # beside the tube, inside or outside
                    radial = _sub(self._grasp_target, frame.p_ring)
                    length = math.hypot(radial[0], radial[1])
                    side = prm.misjudged_grasp_error / length * (1.0 if self._rng.random() < 0.5 else -1.0)
                    delta[0] += side * radial[0]
                    delta[1] += side * radial[1]
                self._move(delta, prm.fine_speed)
                self._descent_end = self._plan.end()
            case Phase.CLOSE:
                self._grip(self._grip_closed, prm.grip_close_duration)
            case Phase.LIFT:
                end = self._plan.end()
                height = self._path_points[0][2] if self.along_path else self._carry_tcp_z
                self._start_gross_move([end[0], end[1], max(height, self._grasp_target[2] + prm.hover_height)], frame)
            case Phase.REGRASP:
                self._regrasps += 1
                self._plan.freeze(self._plan_t)
                self._grip(self._grip_open, prm.grip_open_duration)
                self._move([0.0, 0.0, prm.hover_height], prm.fine_speed)
            case Phase.TO_PATH:  # where the path starts, or where the ring was lost on it
                self._start_gross_move(self._path_point(self._path_index * prm.path_step), frame)
            case Phase.FOLLOW_PATH:
                self._next_path_at = self._plan_t
            case Phase.TRANSPORT:
                offset = self._ring_offset
                self._start_gross_move([self._pin_xy[0] - offset[0], self._pin_xy[1] - offset[1], self._carry_tcp_z], frame)
            case Phase.LOWER:
                error_z = self._release_ring_z - self._perceived(frame.p_ring, 0.0, self._fix_tcp)[2]
                self._move([0.0, 0.0, self._correction([0.0, 0.0, error_z], frame)[2]], prm.fine_speed)
            case Phase.RELEASE:
                self._grip(self._grip_open, prm.grip_open_duration, start=self._t + prm.release_dwell)
            case Phase.RETREAT:
                self._move([0.0, 0.0, prm.retreat_height], prm.fine_speed)
            case _:
                assert_never(phase)

    def _settle(self) -> None:
        """Settle into careful work: the hand's drift so far stays as a posture error (kept in the offset,
        for the servo to find), stops wandering and the servo watches with the fine deadband."""
        drift = self._drift
        self._offset += drift["value"]
        drift["value"] = drift["source"] = 0.0
        drift["gain"] = self._drift_gain * self.params.fine_drift_amplitude
        self._fine = True

    def _start_gross_move(self, goal: list[float], frame: _Frame) -> None:
        self._plan_from_seen_tcp(frame)
        self._goal = goal
        self._goal_reached = False
        self._gross_chunk(frame)

    def _plan_from_seen_tcp(self, frame: _Frame) -> None:
        """A new movement starts where the TCP is seen: the seen error the servo's deadband lets stand (a
        drifting hand, or one that gave way to a fixture) moves the plan, and the offset with it, so the
        hand stays where it is and the error is not carried to the next target."""
        error = _sub(frame.p_plan, self._perceived(frame.p_tcp, 0.0, self._fix_tcp))
        pending = self._servo_error(frame)
        unnoticed = [error[i] - pending[i] for i in range(3)]
        self._plan.base = _sub(self._plan.base, unnoticed)
        shift = self._to_device(unnoticed, offset=False)
        self._offset += shift

    def _gross_chunk(self, frame: _Frame) -> None:
        """One submovement toward the goal as now seen, at most move_chunk long."""
        prm = self.params
        delta = _sub(self._seen_target(self._goal, frame), self._plan.end())
        distance = _norm(delta)
        # A submovement also fits in the device's workspace after a re-centring clutch.
        longest = min(prm.move_chunk, prm.clutch_threshold * self._workspace_radius * self._scale)
        self._goal_reached = distance <= longest
        if self._goal_reached:
            self._settle()  # homing in on the target: the last submovement is watched closely
        else:
            delta = [c * longest / distance for c in delta]
        self._move(delta, prm.peak_speed)

    def _gross_move(self, frame: _Frame, idle_for: float, then: Phase) -> None:
        """Continue a gross move: next phase once the last submovement is done, else another submovement."""
        if self._goal_reached:
            if idle_for >= 0.0:
                self._enter(then)
        elif idle_for >= self.params.reaction_time:
            self._gross_chunk(frame)

    def _react(self, phase: Phase) -> None:
        if self._reaction is None:
            self._reaction = (self._t + self.params.reaction_time, phase)

    def _hover(self, grasp: list[float]) -> list[float]:
        return [grasp[0], grasp[1], grasp[2] + self.params.hover_height]

    def _ring_to_pin(self, frame: _Frame) -> list[float]:
        """Seen displacement that brings the ring's centre over the goal pin."""
        ring = self._perceived(frame.p_ring, 0.0, self._fix_tcp)
        pin_at_ring_height = [self._pin_xy[0], self._pin_xy[1], frame.p_ring[2]]
        pin_xy = self._perceived(pin_at_ring_height, _norm(_sub(frame.p_ring, pin_at_ring_height)), self._fix_target)
        return [pin_xy[0] - ring[0], pin_xy[1] - ring[1], 0.0]

    def _ring_fits_over_pin(self, frame: _Frame) -> bool:
        """The held ring's hole, seen from above, leaves the pin ``place_tolerance`` of room on each side."""
        ring = self._ring
        half_width = (ring.major_radius - ring.tube_radius) * abs(frame.z_ring[2])  # the hole's short half-axis
        return half_width - self._pin_radius >= self.params.place_tolerance

    def _jaws_seen_open(self, frame: _Frame) -> bool:
        """The grip has been opened and the jaws are seen (nearly) as open as at the start."""
        return self._t >= self._grip_done and frame.gripper_angle >= 0.9 * self._jaws_open

    def _ring_is_still(self) -> bool:
        oldest, newest = self._frames[0].p_ring, self._frames[-1].p_ring
        return _norm(_sub(newest, oldest)) <= self.params.fine_deadband + 1e-4

    def _follow_path(self, frame: _Frame) -> None:
        """Issue the next path submovement every path_step / path_speed, unless the tool lags behind; overlapping, each lasts two periods."""
        prm = self.params
        period = prm.path_step / prm.path_speed
        arc = self._path_arc
        if self._path_index * prm.path_step >= arc[-1]:
            if self._plan.idle():
                self._enter(Phase.TRANSPORT)
            return
        if self._plan_t < self._next_path_at:
            return
        here = self._path_index * prm.path_step
        tangent = _sub(self._path_point(here + prm.path_step), self._path_point(here))
        lag = sum(e * d for e, d in zip(self._servo_error(frame), tangent, strict=True)) / max(_norm(tangent), 1e-9)
        if lag > prm.path_step:
            return  # the tool lags behind along the path: the eye waits for it before drawing on
        self._path_index += 1
        target = self._over_pins(self._seen_target(self._path_point(self._path_index * prm.path_step), frame))
        self._plan.add(self._plan_t, 2.0 * period, _sub(target, self._plan.end()))
        self._next_path_at = self._plan_t + period

    def _over_pins(self, p_tcp: list[float]) -> list[float]:
        """The TCP target raised, if need be, so that the carried ring passes over any pin near it."""
        ring = self._ring
        c = [p_tcp[i] + self._ring_offset[i] for i in range(3)]
        z = p_tcp[2]
        for x, y, radius, top in self._pins:
            if math.hypot(c[0] - x, c[1] - y) < ring.major_radius + ring.tube_radius + radius + self.params.carry_clearance:
                z = max(z, top + ring.tube_radius + self.params.carry_clearance - self._ring_offset[2])
        return [p_tcp[0], p_tcp[1], z]

    def _path_point(self, length: float) -> list[float]:
        """The drawn path's point at arc length [m] from its start (clamped to its end)."""
        arc = self._path_arc
        return self._path_points[min(int(np.searchsorted(arc, min(length, float(arc[-1])))), len(arc) - 1)].tolist()

    def _on_pad(self, p: Sequence[float]) -> bool:
        """A position above the pad's top face (not beside the pad, not below its top)."""
        (x0, y0, _), (sx, sy, _) = self._pad_center, self._pad_size
        return abs(p[0] - x0) <= 0.5 * sx and abs(p[1] - y0) <= 0.5 * sy and p[2] >= self._pad_top

    def _ring_seen_on_pin(self, frame: _Frame) -> bool:
        """The ring's centre is around the goal pin's axis, below its top."""
        ring = self._ring
        clearance = ring.major_radius - ring.tube_radius - self._pin_radius
        off_axis = math.hypot(frame.p_ring[0] - self._pin_xy[0], frame.p_ring[1] - self._pin_xy[1])
        return off_axis < clearance and frame.p_ring[2] < self._pin_top

    def _move(self, delta: list[float], speed: float) -> None:
        distance = _norm(delta)
        duration = max(self.params.min_movement_time, 1.875 * distance / speed)
        self._plan.add(self._plan_t, duration, delta)
        self._idle_since = self._plan_t + duration

    def _grip(self, angle: float, duration: float, start: float | None = None) -> None:
        now = self._t if start is None else start
        move = self._grip_move
        move["start_angle"] = kernel.grip_intent(self._record, now)[0]
        move["end_angle"], move["t0"], move["duration"] = angle, now, duration
        self._grip_done = now + duration  # when the grip's move ends [s]

    def _draw_posture_turn(self, R_world_tcp: np.ndarray) -> list[float]:
        """This trial's posture, as the world rotation vector [rad] that turns the seen TCP into it."""
        prm = self.params
        # A stream spawned from the trainee's generator: every other draw stays as it was without a posture.
        spread = prm.posture_spread * self._rng.spawn(1)[0].standard_normal(2)
        azimuth = prm.posture_tilt_azimuth
        tilt = np.array([prm.posture_tilt * math.cos(azimuth) + spread[0], prm.posture_tilt * math.sin(azimuth) + spread[1], 0.0])
        R_world_posture = rotation_from_vector(tilt).dot(_jaws_down(R_world_tcp))
        return list(log3(R_world_posture.dot(R_world_tcp.T)))

    def _drift_rotation(self) -> None:
        """The handle's intended orientation: the turn to the posture plus the wander, world rotations mapped to the device."""
        a, gains = self._rot_drift_decay, self._rot_drift_gains
        n = self._rng.standard_normal(3).tolist()
        if self._clutch_until is not None:  # clutched: a turn of the handle would not reach the TCP, so the hand holds it
            return
        (d0, d1, d2), (u0, u1, u2) = self._rot_drift
        c = 1.0 - a
        d0, d1, d2 = a * d0 + c * u0, a * d1 + c * u1, a * d2 + c * u2
        self._rot_drift = ((d0, d1, d2), (a * u0 + gains[0] * n[0], a * u1 + gains[1] * n[1], a * u2 + gains[2] * n[2]))
        turned = 0.0
        if self._posture_t0 is not None:
            turned = kernel.min_jerk(min(1.0, (self._plan_t - self._posture_t0) / self.params.posture_turn_duration))[0]
        p0, p1, p2 = self._posture_turn
        w0, w1, w2 = turned * p0 + d0, turned * p1 + d1, turned * p2 + d2
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = self._R_dw
        w_device = (r00 * w0 + r01 * w1 + r02 * w2, r10 * w0 + r11 * w1 + r12 * w2, r20 * w0 + r21 * w1 + r22 * w2)
        self._R_intent = rotation_from_vector(w_device).dot(self._R_rest)

    # ------------------------------------------------------------------ every tick: the hand
    def _to_device(self, p_world: Sequence[float], offset: bool = True) -> list[float]:
        """Internal model: device position for a world TCP position (offset=False: a displacement)."""
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = self._R_dw
        k = 1.0 / self._scale
        x, y, z = p_world
        d0, d1, d2 = k * (r00 * x + r01 * y + r02 * z), k * (r10 * x + r11 * y + r12 * z), k * (r20 * x + r21 * y + r22 * z)
        if offset:
            o0, o1, o2 = self._offset.tolist()
            return [d0 + o0, d1 + o1, d2 + o2]
        return [d0, d1, d2]

    def _draw_noise(self) -> None:
        """The next block of tremor and drift noise: six unit normal draws a tick (tremor x y z, drift x y z)."""
        draws = self._rng.standard_normal((kernel.NOISE_ROWS, 6))
        self._noise["tremor"], self._noise["drift"] = draws[:, :3], draws[:, 3:]
        self._noise_row = 0

    def _act(self, device_state: DeviceState) -> OperatorAction:
        """The hand's wrench on the handle this tick: the intent, then the hand's push toward it."""
        row = self._noise_row
        if row == kernel.NOISE_ROWS:
            self._draw_noise()
            row = 0
        self._noise_row = row + 1
        g_intent, g_rate = kernel.hand_intent(self._record, device_state.T_device_handle, row, self._t, self._plan_t)
        wrench, grip_force = self._hand.push(self._p_intent, self._v_intent, self._R_intent, g_intent, g_rate, device_state)
        return OperatorAction(wrench, grip_force, self._clutch_until is not None)


__all__ = [
    "Observation",
    "OperatorAction",
    "Phase",
    "ScriptedTrainee",
    "TraineeParameters",
    "trainee_presets",
]
