"""Arm reach: the task volume's grid of poses, and whether the twin tracks the TCP to each with margin."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from twinscope.app.bench.workspace import evaluate, task_volume
from twinscope.twin.scene import Scene, homogeneous
from twinscope.twin.workspace import ReachSettings, TaskVolume, reach, task_poses

R_DOWN = np.diag([1.0, -1.0, -1.0])  # jaws straight down, x along world x


def _tilt_deg(T: np.ndarray) -> float:
    return math.degrees(math.acos(np.clip(-T[2, 2], -1.0, 1.0)))


def test_the_grid_has_every_position_tilt_direction_and_roll() -> None:
    volume = TaskVolume(low=(0.0, 0.0, 0.0), high=(0.2, 0.1, 0.04), max_tilt=math.radians(40.0), position_steps=2,
                        tilt_steps=2, tilt_directions=4, rolls=4)  # fmt: skip
    poses = task_poses(volume, R_DOWN)
    orientations = (1 + 2 * 4) * 4
    assert poses.shape == (8 * orientations, 4, 4)
    corners = {tuple(np.round(p[:3, 3], 9)) for p in poses}
    assert corners == {(x, y, z) for x in (0.0, 0.2) for y in (0.0, 0.1) for z in (0.0, 0.04)}
    first = poses[:orientations]
    for T in first:
        np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)
    tilts = sorted({round(_tilt_deg(T), 6) for T in first})
    assert tilts == [0.0, 20.0, 40.0]
    # The 40-degree ring leans the jaws toward +x, +y, -x, -y.
    leans = {tuple(np.round(-T[:2, 2] / math.sin(math.radians(40.0)), 6)) for T in first if abs(_tilt_deg(T) - 40.0) < 1e-6}
    assert leans == {(-1.0, 0.0), (0.0, -1.0), (1.0, 0.0), (0.0, 1.0)} or leans == {(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)}
    # Straight down, the four rolls turn the jaws' x axis by -90, -45, 0 and 45 degrees about the
    # jaws' axis (world -z), i.e. 90, 45, 0, -45 about world z: a half turn, as the jaws are
    # symmetric (test below).
    rolls = sorted(round(math.degrees(math.atan2(T[1, 0], T[0, 0])), 6) for T in first[:4])
    assert rolls == [-45.0, 0.0, 45.0, 90.0]


@pytest.mark.parametrize("opening", [0.002, 0.1, 0.2])
def test_the_jaws_are_the_same_after_a_half_turn_about_the_tcp_z(scene: Scene, opening: float) -> None:
    # Why the grid rolls through a half turn only: turned 180 degrees about the TCP's z, each jaw's
    # collision box lies where the other's was (a box is the same turned a half turn about its own z).
    model, collision, _ = pin.buildModelsFromUrdf(str(scene.robot.urdf_path))
    data, geometry = model.createData(), pin.GeometryData(collision)
    q = pin.neutral(model)
    q[model.joints[model.getJointId("jaw_upper")].idx_q] = 0.5 * opening
    q[model.joints[model.getJointId("jaw_lower")].idx_q] = -0.5 * opening
    pin.framesForwardKinematics(model, data, q)
    pin.updateGeometryPlacements(model, data, collision, geometry, q)
    T_world_tcp = data.oMf[model.getFrameId("tcp")]
    half_turn = pin.SE3(np.diag([-1.0, -1.0, 1.0]), np.zeros(3))

    def box(link: str) -> tuple[pin.SE3, np.ndarray]:
        (k,) = [k for k, g in enumerate(collision.geometryObjects) if g.parentFrame == model.getFrameId(link)]
        return T_world_tcp.inverse() * geometry.oMg[k], 2.0 * collision.geometryObjects[k].geometry.halfSide

    (upper, upper_size), (lower, lower_size) = box("jaw_upper_link"), box("jaw_lower_link")
    assert not np.allclose(upper.translation, lower.translation)
    np.testing.assert_allclose(upper_size, lower_size)
    np.testing.assert_allclose((half_turn * upper * half_turn).homogeneous, lower.homogeneous, atol=1e-12)


def test_the_start_pose_is_reached_with_the_rest_postures_margin(scene: Scene) -> None:
    (result,) = reach(scene, [scene.start.T_world_tcp])
    model = pin.buildModelFromUrdf(str(scene.robot.urdf_path))
    from twinscope.twin.rdt import RobotTwin

    robot = RobotTwin(scene)  # its reset() put it in the rest posture at the start pose
    margins = []
    for name in robot.motion_joint_names:
        joint = model.getJointId(name)
        q = robot.q[model.joints[joint].idx_q]
        margins.append(
            min(q - model.lowerPositionLimit[model.joints[joint].idx_q], model.upperPositionLimit[model.joints[joint].idx_q] - q)
        )
    assert result.reachable
    assert result.min_joint_margin == pytest.approx(min(margins), abs=1e-6)
    assert result.limited_ticks == 0
    assert result.tcp_error < 1e-6 and result.rcm_error < 1e-6


def test_a_pose_beyond_the_wrist_is_not_reachable(scene: Scene) -> None:
    # 20 cm beside the trocar and jaws leaning 60 degrees toward it: the wrist would bend past 80 degrees.
    trocar = np.array(scene.trocar.position)
    p = trocar + np.array([0.0, 0.2, -0.12])
    lean = math.radians(60.0)
    R = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(lean), math.sin(lean)], [0.0, math.sin(lean), -math.cos(lean)]]) @ R_DOWN
    (result,) = reach(scene, [homogeneous(R, p)], ReachSettings(settle_time=0.1))
    assert not result.reachable
    assert result.limited_ticks > 0 or result.min_joint_margin < 0.1


def test_the_workspace_figures_on_a_small_grid(scene: Scene) -> None:
    start = tuple(scene.start.tcp_position)
    at_start = replace(task_volume(), low=start, high=start, position_steps=1, tilt_steps=0, rolls=1)
    figures = evaluate(scene, at_start)  # the start pose alone (its jaws point straight down)
    assert figures["poses"] == 1
    assert figures["reachable_fraction"] == 1.0
    assert figures["min_joint_margin_rad"] >= 0.1
    assert figures["rcm_error_max_mm"] <= 0.05 and figures["min_manipulability"] > 0.0
    # The same pose and rolled -90 degrees about the jaws: a7 rolls the shaft toward its limit, so the
    # rolled pose is reached, if at all, with less margin.
    rolled = evaluate(scene, replace(at_start, rolls=2))
    assert rolled["poses"] == 2
    assert rolled["min_joint_margin_rad"] < figures["min_joint_margin_rad"]
    # Shared out to two processes (one pose each), the figures are the same.
    assert evaluate(scene, replace(at_start, rolls=2), workers=2) == rolled
