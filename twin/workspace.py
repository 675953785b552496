"""Reach of the arm through the trocar: can the twin take the TCP to a pose, and with what margin.

:func:`reach` answers per TCP pose as a trial does: the robot starts at the scene's start pose (the
posture :meth:`RobotTwin.reset` finds from the seed, which is also the rest posture the IK's null
space pulls toward) and tracks a smooth minimum-jerk motion at 1 kHz from the start pose to the pose,
then holds it while the null space settles. A pose is reachable when the IK follows the whole motion
without a limited tick, ends on the pose (TCP and trocar errors within :class:`ReachSettings`), and
every motion joint stays at least ``min_joint_margin`` from its limits and the shaft passes through
the trocar (not pulled out past it with its axis still on it) all the way.

:func:`task_poses` lays a grid over a :class:`TaskVolume`: a box of TCP positions [m, world] times a
set of orientations, the jaws' axis tilted from straight down by up to ``max_tilt`` in every
direction and rolled about itself through a half turn: the two jaws open symmetrically about the
TCP's z axis (the URDF's jaw_lower mimics jaw_upper mirrored), so a roll r and r + 180 degrees give
the same jaws, swapped, and the rolls [-90, 90) degrees about the heading cover every roll. Evidence
for the shipped volume and the search that placed the robot: docs/calibration.md#arm-reach.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from twinscope.twin.config import check_ranges, parameter, where
from twinscope.twin.errors import AssetError, TwinscopeError
from twinscope.twin.rdt import IkSettings, RobotTwin
from twinscope.twin.scene import Scene, Vector3, homogeneous
from twinscope.twin.spatial import exp3, log3, mul3, rotation_from_vector


@dataclass(frozen=True, kw_only=True)
class TaskVolume:
    """TCP poses a task needs: a box of positions and the jaws' axis within ``max_tilt`` of straight down, any roll of the jaws."""

    low: Vector3 = parameter("m")  # lowest x, y, z of the TCP, world
    high: Vector3 = parameter("m")  # highest x, y, z
    max_tilt: float = parameter("rad", 0.0, math.pi / 2)  # jaws' axis from straight down (world -z)
    position_steps: int = parameter("-", 1, 20)  # grid points along each of x, y, z (1: the box centre)
    tilt_steps: int = parameter("-", 0, 10)  # tilt rings from 0 to max_tilt past straight down (0: straight down only)
    tilt_directions: int = parameter("-", 1, 36)  # directions of tilt on each ring
    # Rolls about the jaws' axis, 180 / rolls degrees apart through a half turn, one of them 0 (the
    # jaws are symmetric): with an even number [-90, 90) degrees, e.g. 4: -90, -45, 0, 45.
    rolls: int = parameter("-", 1, 36)

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclass(frozen=True, kw_only=True)
class ReachSettings:
    """How a pose is approached and when it counts as reached."""

    speed: float = parameter("m/s", 0.0, 0.2, default=0.1)  # peak TCP speed of the approach (the IK's limit is 0.2)
    angular_speed: float = parameter("rad/s", 0.0, 2.0, default=1.5)  # peak TCP angular speed (the IK's limit is 2.0)
    min_duration: float = parameter("s", 0.0, default=0.2)  # shortest approach
    settle_time: float = parameter("s", 0.0, default=0.5)  # the pose held after the approach
    min_joint_margin: float = parameter("rad", 0.0, default=0.1)  # every joint at least this far from its limits
    max_tcp_error: float = parameter("m", 0.0, default=1e-4)  # at the pose, after settling
    max_orientation_error: float = parameter("rad", 0.0, default=math.radians(0.2))
    max_rcm_error: float = parameter("m", 0.0, default=5e-5)  # all the way

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclass(frozen=True, kw_only=True)
class PoseReach:
    """What :func:`reach` finds for one TCP pose."""

    reachable: bool
    min_joint_margin: float  # [rad] smallest distance of any motion joint from a limit, over the approach and the hold
    limiting_joint: str  # the joint with that margin
    manipulability: float  # smallest sqrt(det(J_a J_a^T)) over the approach and the hold
    rcm_error: float  # [m] largest, over the approach and the hold
    tcp_error: float  # [m] at the pose after the hold
    orientation_error: float  # [rad] at the pose after the hold
    limited_ticks: int  # ticks the IK could not follow exactly
    through_trocar: bool  # the shaft passed through the trocar all the way (not pulled out past it, the axis still on it)


def task_poses(volume: TaskVolume, R_world_heading: np.ndarray) -> np.ndarray:
    """(N, 4, 4) TCP poses of the volume's grid; roll 0 and tilt 0 is R_world_heading (jaws straight down).

    Positions vary slowest, then tilt, then roll.
    """
    if abs(R_world_heading[2, 2] + 1.0) > 1e-9:
        raise ValueError("R_world_heading must have its z axis (the jaws') straight down")
    low, high = np.array(volume.low), np.array(volume.high)
    steps = volume.position_steps
    axes = [np.linspace(lo, hi, steps) if steps > 1 else np.array([0.5 * (lo + hi)]) for lo, hi in zip(low, high, strict=True)]
    positions = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    tilts = [(0.0, 0.0)]
    for ring in range(1, volume.tilt_steps + 1):
        tilt = volume.max_tilt * ring / volume.tilt_steps
        tilts += [(tilt, 2.0 * math.pi * k / volume.tilt_directions) for k in range(volume.tilt_directions)]
    rotations = []
    for tilt, direction in tilts:
        # Tilt: a turn about the horizontal axis that swings world -z toward the direction's azimuth.
        R_tilt = rotation_from_vector((tilt * math.sin(direction), -tilt * math.cos(direction), 0.0))
        for k in range(volume.rolls):
            roll = math.pi * (k - volume.rolls // 2) / volume.rolls
            rotations.append(R_tilt @ R_world_heading @ rotation_from_vector((0.0, 0.0, roll)))
    return np.array([homogeneous(R, p) for p in positions for R in rotations])


def reach(
    scene: Scene, T_world_tcp_poses: Sequence[np.ndarray] | np.ndarray, settings: ReachSettings | None = None, ik: IkSettings | None = None
) -> list[PoseReach]:
    """Per pose, whether the twin tracks the TCP there from the scene's start pose, and with what margin."""
    settings = settings or ReachSettings()
    robot = RobotTwin(scene, ik)
    dt = robot.settings.dt
    q_lower, q_upper = robot.motion_joint_limits
    columns = [robot.joint_names.index(n) for n in robot.motion_joint_names]
    gripper = scene.start.gripper_angle
    T = np.eye(4)
    R_step = np.empty((3, 3))
    results = []
    for T_target in T_world_tcp_poses:
        T_start = robot.reset().T_world_tcp.copy()
        R_start, p_start, p_target = T_start[:3, :3], T_start[:3, 3], np.asarray(T_target)[:3, 3]
        rx, ry, rz = log3(R_start.T @ T_target[:3, :3])
        ticks = max(1, round(_approach_duration(p_target - p_start, math.sqrt(rx * rx + ry * ry + rz * rz), settings) / dt))
        total = ticks + round(settings.settle_time / dt)
        q = np.empty((total, len(columns)))
        manipulability, rcm, limited, inserted = math.inf, 0.0, 0, True
        for k in range(total):
            s = _minimum_jerk(min((k + 1) / ticks, 1.0))
            exp3(s * rx, s * ry, s * rz, R_step)
            mul3(R_start, R_step, T)
            T[:3, 3] = p_start + s * (p_target - p_start)
            state = robot.step(T, gripper)
            q[k] = state.q[columns]
            manipulability = min(manipulability, robot.manipulability)
            rcm = max(rcm, state.rcm_error)
            limited += state.limited
            inserted = inserted and 0.0 < robot.trocar_insertion < robot.shaft_length
        distance = np.minimum(q - q_lower, q_upper - q).min(axis=0)
        worst = int(distance.argmin())
        margin = float(distance[worst])
        reachable = (
            inserted
            and limited == 0
            and margin >= settings.min_joint_margin
            and rcm <= settings.max_rcm_error
            and state.tcp_position_error <= settings.max_tcp_error
            and state.tcp_orientation_error <= settings.max_orientation_error
        )
        results.append(
            PoseReach(
                reachable=reachable,
                min_joint_margin=margin,
                limiting_joint=robot.motion_joint_names[worst],
                manipulability=manipulability,
                rcm_error=rcm,
                tcp_error=state.tcp_position_error,
                orientation_error=state.tcp_orientation_error,
                limited_ticks=limited,
                through_trocar=inserted,
            )
        )
    return results


def _approach_duration(offset: np.ndarray, angle: float, settings: ReachSettings) -> float:
    """Length [s] of a minimum-jerk motion by offset [m] and angle [rad] whose peak speeds (1.875 x the mean) stay within the settings'."""
    distance = float(np.linalg.norm(offset))
    return max(settings.min_duration, 1.875 * distance / settings.speed, 1.875 * angle / settings.angular_speed)


def _minimum_jerk(tau: float) -> float:
    """The minimum-jerk profile from 0 to 1 over tau in [0, 1]."""
    return tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau))


def check_task_reach(scene: Scene, settings: ReachSettings | None = None) -> None:
    """Refuse a scene whose task the arm cannot reach through the trocar (:class:`AssetError` naming file and key).

    The task's poses, jaws down with the start heading: the start pose, `hover` above each step's
    ring (over the tube's grasp side, as a trainee comes down onto it) and at its tube, and over each
    step's goal pin at the height a ring clears it. Each is tracked from the start pose as
    :func:`reach` does, joint margin included.
    """
    try:
        robot_start = RobotTwin(scene).reset()
    except TwinscopeError as exc:
        raise AssetError(
            f"{where(scene.source, 'start.tcp_position')} the arm cannot take the TCP there through the trocar: {exc}"
        ) from None
    R = robot_start.T_world_tcp[:3, :3].copy()
    R[:, 2] = (0.0, 0.0, -1.0)  # jaws straight down, the start heading kept
    R[:, 0] -= R[2, 0] * np.array((0.0, 0.0, 1.0))
    R[:, 0] /= np.linalg.norm(R[:, 0])
    R[:, 1] = np.cross(R[:, 2], R[:, 0])
    poses: list[tuple[str, str, np.ndarray]] = [("start.tcp_position", "the start pose", scene.start.T_world_tcp)]
    for index, step in enumerate(scene.roles.steps):
        ring = scene.ring(step.ring)
        pin = scene.pin(step.goal_pin)
        key = f"rings[{[r.name for r in scene.rings].index(ring.name)}].center"
        x, y, z = ring.center
        for height, what in ((0.0, "at"), (TASK_HOVER, f"{TASK_HOVER * 1e3:.0f} mm above")):
            poses.append((key, f"{what} ring {ring.name!r} (step {index + 1})", homogeneous(R, (x - ring.major_radius, y, z + height))))
        px, py, pz = pin.base
        clear = pz + pin.height + 2.0 * ring.tube_radius + TASK_HOVER / 2.0
        pin_key = f"pins[{[p.name for p in scene.pins].index(pin.name)}].base"
        poses.append((pin_key, f"over pin {pin.name!r} (step {index + 1})", homogeneous(R, (px, py, clear))))
    results = reach(scene, [T for _, _, T in poses], settings)
    for (key, what, T), result in zip(poses, results, strict=True):
        if not result.reachable:
            raise AssetError(
                f"{where(scene.source, key)} the arm cannot reach the TCP {what} ({_mm(T[:3, 3])}) through the trocar: "
                + ("the shaft leaves the trocar, " if not result.through_trocar else "")
                + f"joint {result.limiting_joint} comes within {result.min_joint_margin:.3f} rad of its limit, {result.limited_ticks} "
                f"limited ticks, TCP error {result.tcp_error * 1e3:.2f} mm; move the objects or the robot's base, trocar or rest posture"
            )


TASK_HOVER = 0.02  # [m] above a ring where a trainee lines up before coming down onto it


def _mm(position: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.4f}" for v in position) + "] m"
