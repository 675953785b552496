"""ODT benchmark: ring resting drift and height, scripted pick-and-place through the twin, drop and one-jaw checks, step cost.

- Resting: the ring lies on the pad for 10 s; its drift and its height error against pad top +
  tube radius.
- Place: a scripted TCP motion through the digital twin (real trocar-constrained IK) grasps the ring
  at its start pose, lifts it 20 mm, carries it along benchmark two's path at 30 mm/s, lowers it over
  the goal pin and opens; 20 runs with the ring's start pose offset by up to 1 mm and 3 deg (seeded).
  A run succeeds when the ring ends resting at the goal pin's base, state ring_on_pin == goal.
- Drop: the same motion opening the jaws half way along the path must end in ring_dropped.
- One jaw: a jaw pressing on the tube while the gripper closes, the other jaw off it, is no grasp.
- Cost: one ODT step (jaws driven, physics, grasp logic, the jaw-ring wrench query) with the jaws
  holding the ring against a pin.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from twinscope.twin.digital_twin import DigitalTwin
from twinscope.twin.errors import TwinscopeError
from twinscope.twin.odt import INSTRUMENT, ObjectTwin
from twinscope.twin.scene import Scene, homogeneous, load_scene, rpy_to_matrix


@dataclass(frozen=True, kw_only=True)
class PickPlaceScript:
    """A scripted operator: TCP motion and gripper timing of the pick-and-place of benchmark two."""

    approach_height: float = 0.02  # [m] above the grasp point before descending
    lift_height: float = 0.02  # [m]
    move_speed: float = 0.04  # [m/s] peak speed of approach, lift and lowering
    path_speed: float = 0.03  # [m/s] along the benchmark path
    path_acceleration: float = 0.3  # [m/s^2] to reach and leave the path speed
    close_time: float = 0.3  # [s] gripper from open to closed
    open_time: float = 0.2  # [s]
    dwell: float = 0.1  # [s] pause after closing and after opening
    release_clearance: float = 0.001  # [m] ring bottom above the pad when the jaws open
    settle_time: float = 0.5  # [s] after retracting

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not (math.isfinite(value) and value > 0.0):
                raise TwinscopeError(f"PickPlaceScript.{name} must be a positive finite number, got {value!r}")


@dataclass(frozen=True, kw_only=True)
class PickPlaceOutcome:
    placed_on: str | None  # ring_on_pin at the end
    dropped: bool  # ring_dropped at the end
    grasped_on_path: bool  # ring_grasped all along the carried part of the path
    height_error: float  # [m] ring centre above pad top + tube radius, at the end
    speed: float  # [m/s] ring speed at the end
    events: tuple[str, ...]

    @property
    def placed_at_goal(self) -> bool:
        """On the goal pin, resting at its base."""
        return self.placed_on == "goal" and not self.dropped and abs(self.height_error) < 5e-4 and self.speed < 1e-3


def opening_direction(scene: Scene) -> np.ndarray:
    """The jaws' opening direction (TCP x at the start pose) in the pad plane: the operator grasps
    the tube where this direction from the ring's centre crosses it, so the jaws close across it."""
    across = scene.start.T_world_tcp[:3, 0].copy()
    across[2] = 0.0
    return across / np.linalg.norm(across)


class ScriptedOperator:
    """Steps the twin along straight segments with smooth (cosine) speed profiles, jaws pointing down."""

    def __init__(self, twin: DigitalTwin, on_tick: Callable[[], None] | None = None) -> None:
        self.twin = twin
        self.on_tick = on_tick  # called after every twin step (e.g. SCOPE watching the motion)
        self.T = homogeneous(twin.scene.start.T_world_tcp[:3, :3], twin.state.T_world_tcp[:3, 3])
        self.gripper = twin.state.gripper_angle
        self.dt = twin.robot.settings.dt

    def tick(self, position: np.ndarray, gripper: float) -> None:
        self.T[:3, 3] = position
        self.gripper = gripper
        self.twin.step(self.T, gripper)
        if self.on_tick is not None:
            self.on_tick()

    def move(self, target: np.ndarray, speed: float) -> None:
        start = self.T[:3, 3].copy()
        length = float(np.linalg.norm(target - start))
        ticks = max(1, math.ceil(2.0 * length / speed / self.dt))  # cosine profile: peak = 2 x mean speed
        for k in range(1, ticks + 1):
            s = 0.5 - 0.5 * math.cos(math.pi * k / ticks)
            self.tick(start + (target - start) * s, self.gripper)

    def grip(self, target: float, duration: float) -> None:
        start = self.gripper
        ticks = max(1, round(duration / self.dt))
        for k in range(1, ticks + 1):
            self.tick(self.T[:3, 3], start + (target - start) * k / ticks)

    def wait(self, duration: float) -> None:
        for _ in range(round(duration / self.dt)):
            self.tick(self.T[:3, 3], self.gripper)

    def grasp(self, ring: str, script: PickPlaceScript) -> None:
        """Approach the tube from above, close the jaws on it and lift it by the script's lift height."""
        spec = self.twin.scene.ring(ring)
        grasp = self.twin.objects.pose(ring)[:3, 3] + spec.major_radius * opening_direction(self.twin.scene)
        self.move(grasp + np.array([0.0, 0.0, script.approach_height]), script.move_speed)
        self.move(grasp, script.move_speed)
        self.grip(self.twin.robot.gripper_range[0], script.close_time)
        self.wait(script.dwell)
        self.move(grasp + np.array([0.0, 0.0, script.lift_height]), script.move_speed)


def _path_samples(scene: Scene, speed: float, acceleration: float, dt: float) -> np.ndarray:
    """TCP positions along the benchmark path at constant speed with ramps at both ends, one per tick."""
    dense = scene.drawn_path("the ODT benchmark's carry along the path").point(np.linspace(0.0, 1.0, 4001))
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
    length = arc[-1]
    ramp = speed / acceleration
    cruise = (length - speed * ramp) / speed
    total = 2.0 * ramp + cruise
    t = np.arange(1, math.ceil(total / dt) + 1) * dt
    t = np.minimum(t, total)
    s = np.where(
        t < ramp,
        0.5 * acceleration * t**2,
        np.where(t < ramp + cruise, 0.5 * speed * ramp + speed * (t - ramp), length - 0.5 * acceleration * (total - t) ** 2),
    )
    return np.stack([np.interp(s, arc, dense[:, i]) for i in range(3)], axis=1)


def pick_and_place(
    twin: DigitalTwin,
    script: PickPlaceScript | None = None,
    *,
    open_at: float | None = None,
    ring: str = "ring",
    on_tick: Callable[[], None] | None = None,
) -> PickPlaceOutcome:
    """Run the scripted pick, path transfer and place of benchmark two from the twin's current state.

    The operator sees the ring (its pose from the twin) when it plans the grasp and the place; it
    grasps the tube where the jaws' opening direction (TCP x) crosses it. `open_at` in (0, 1): open
    the jaws at that fraction of the path instead of placing.
    """
    script = script or PickPlaceScript()
    scene = twin.scene
    spec = scene.ring(ring)
    operator = ScriptedOperator(twin, on_tick)
    open_angle = twin.robot.gripper_range[1]
    operator.grasp(ring, script)
    path = _path_samples(scene, script.path_speed, script.path_acceleration, operator.dt)
    operator.move(path[0], script.move_speed)
    grasped_on_path = True
    open_tick = None if open_at is None else int(open_at * len(path))
    for k, position in enumerate(path):
        if k == open_tick:
            operator.grip(open_angle, script.open_time)
        operator.tick(position, operator.gripper)
        if open_tick is None:
            grasped_on_path &= bool(twin.semantic("ring_grasped", ring))
    if open_tick is None:
        goal = scene.pin("goal")
        offset = operator.T[:3, 3] - twin.objects.pose(ring)[:3, 3]  # TCP relative to the ring centre, as carried
        over = np.array([goal.base[0], goal.base[1], operator.T[2, 3]]) + np.array([offset[0], offset[1], 0.0])
        operator.move(over, script.move_speed)
        down = over.copy()
        down[2] = scene.pad.top_z + spec.tube_radius + script.release_clearance + offset[2]
        operator.move(down, script.move_speed)
        operator.grip(open_angle, script.open_time)
        operator.wait(script.dwell)
    operator.move(operator.T[:3, 3] + np.array([0.0, 0.0, script.lift_height]), script.move_speed)
    operator.wait(script.settle_time)
    T_ring = twin.objects.pose(ring)
    return PickPlaceOutcome(
        placed_on=twin.semantic("ring_on_pin", ring),  # type: ignore[arg-type]
        dropped=bool(twin.semantic("ring_dropped", ring)),
        grasped_on_path=grasped_on_path,
        height_error=float(T_ring[2, 3] - scene.pad.top_z - spec.tube_radius),
        speed=float(np.linalg.norm(twin.objects.velocity(ring)[:3])),
        events=tuple(f"{e.time:.3f} {e.kind.value} {e.obj}: {e.detail}" for e in twin.events),
    )


def ring_start_offsets(
    scene: Scene, runs: int, seed: int, max_offset: float = 1e-3, max_yaw: float = math.radians(3.0)
) -> list[dict[str, np.ndarray]]:
    """Ring start poses offset uniformly within a disc of max_offset [m] and by up to max_yaw [rad]."""
    rng = np.random.default_rng(seed)
    poses = []
    for _ in range(runs):
        radius = max_offset * math.sqrt(rng.uniform())
        angle = rng.uniform(0.0, 2.0 * math.pi)
        yaw = rng.uniform(-max_yaw, max_yaw)
        ring = scene.rings[0]
        center = np.array(ring.center) + np.array([radius * math.cos(angle), radius * math.sin(angle), 0.0])
        poses.append({ring.name: homogeneous(rpy_to_matrix((0.0, 0.0, yaw)), center)})
    return poses


def resting(scene: Scene, duration: float) -> tuple[float, float]:
    """Drift [m] of the ring lying on the pad over `duration` [s], and its final height error [m]."""
    odt = ObjectTwin(scene)
    ring = scene.rings[0]
    start = odt.pose(ring.name)[:3, 3].copy()
    for _ in range(round(duration / odt.settings.dt)):
        odt.step()
    end = odt.pose(ring.name)[:3, 3]
    return float(np.linalg.norm(end - start)), float(end[2] - scene.pad.top_z - ring.tube_radius)


def single_jaw_press(twin: DigitalTwin, ring: str = "ring") -> tuple[float, float, bool]:
    """One jaw presses the tube onto the pad (TCP 3 mm off across the tube) while the gripper closes.

    The operator lowers the instrument until the lower jaw presses on the tube with 1.5 x the grasp
    force, then closes the gripper. Returns the largest normal force [N] of the pressing jaw and of the
    other jaw on the ring while closing, and whether the ring ever counted as grasped.
    """
    scene, odt = twin.scene, twin.objects
    spec = scene.ring(ring)
    operator = ScriptedOperator(twin)
    center = odt.pose(ring)[:3, 3]
    operator.move(center + (spec.major_radius + 0.003) * opening_direction(scene) + np.array([0.0, 0.0, 0.01]), 0.02)
    press = 1.5 * odt.settings.grasp_force
    grasped = False
    while odt.jaw_forces(ring)[1] < press and operator.T[2, 3] > center[2]:
        operator.tick(operator.T[:3, 3] - np.array([0.0, 0.0, 1e-6]), operator.gripper)
        grasped |= bool(twin.semantic("ring_grasped", ring))
    pressing = other = 0.0
    closed = twin.robot.gripper_range[0]
    while operator.gripper > closed:
        operator.tick(operator.T[:3, 3], max(closed, operator.gripper - 5e-4))
        upper, lower = odt.jaw_forces(ring)
        pressing, other = max(pressing, lower), max(other, upper)
        grasped |= bool(twin.semantic("ring_grasped", ring))
    operator.wait(0.1)
    return pressing, other, grasped or bool(twin.semantic("ring_grasped", ring))


def step_cost(scene: Scene, ticks: int) -> np.ndarray:
    """Wall time [s] of ODT steps (jaws driven, physics, grasp logic, jaw-ring wrench) holding the ring against a pin."""
    twin = DigitalTwin(scene)
    script = PickPlaceScript()
    ring = scene.rings[0]
    operator = ScriptedOperator(twin)
    operator.grasp(ring.name, script)
    goal = scene.pin("goal")
    offset = operator.T[:3, 3] - twin.objects.pose(ring.name)[:3, 3]
    over = np.array([goal.base[0] + offset[0], goal.base[1] + offset[1], operator.T[2, 3]])
    operator.move(over, script.move_speed)
    operator.move(np.array([over[0], over[1], scene.pad.top_z + ring.tube_radius + 0.003 + offset[2]]), script.move_speed)
    # press the inside of the tube a quarter turn from the jaws against the pin, 0.1 mm past contact
    along_tube = np.cross([0.0, 0.0, 1.0], opening_direction(scene))
    contact = ring.major_radius - ring.tube_radius - goal.radius + 1e-4
    operator.move(operator.T[:3, 3] - contact * along_tube, 0.005)
    odt = twin.objects
    if not (odt.semantic("ring_grasped", ring.name) and np.linalg.norm(odt.wrench(ring.name, goal.name)[:3]) > 0.0):
        raise TwinscopeError(f"step-cost set-up failed: the ring is not held against the pin; events: {odt.events}")
    T = twin.state.T_world_tcp
    angle = twin.state.gripper_angle
    clock = time.perf_counter_ns
    wall = np.empty(ticks)
    for k in range(ticks):
        start = clock()
        odt.drive_jaws(T, angle)
        odt.step()
        odt.wrench(INSTRUMENT, ring.name)
        wall[k] = clock() - start
    if not odt.semantic("ring_grasped", ring.name):
        raise TwinscopeError(f"the hold broke while timing the step; events: {odt.events}")
    return wall * 1e-9


def run() -> dict[str, float | int | bool]:
    scene = load_scene("dlr")
    drift, height_error = resting(scene, duration=10.0)
    runs = ring_start_offsets(scene, runs=20, seed=20240603)
    successes = 0
    twin = DigitalTwin(scene)
    started = time.perf_counter()
    for T_world_rings in runs:
        twin.reset(T_world_rings=T_world_rings)
        successes += pick_and_place(twin).placed_at_goal
    place_wall = (time.perf_counter() - started) / len(runs)
    twin.reset()
    dropped = pick_and_place(twin, open_at=0.5)
    twin.reset()
    pressing, other, grasped = single_jaw_press(twin)
    settings = twin.objects.settings
    wall = step_cost(scene, ticks=5000)
    return {
        "resting_drift_mm": drift * 1e3,
        "resting_height_error_mm": abs(height_error) * 1e3,
        "place_successes": successes,
        "place_runs": len(runs),
        "drop_detected": dropped.dropped and dropped.placed_on is None,
        "single_jaw_grasp_rejected": pressing >= settings.grasp_force and other < settings.touch_force and not grasped,
        "step_us_p50": float(np.percentile(wall, 50) * 1e6),
        "step_us_p99": float(np.percentile(wall, 99) * 1e6),
        "single_jaw_force_n": pressing,
        "place_run_wall_s": place_wall,
    }
