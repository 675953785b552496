"""Robot twin: trocar-constrained tracking, Jacobians, the eq. (1) wrench mapping, bad input."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from twinscope.app.bench.rdt import Lissajous, track
from twinscope.twin import ik_kernel
from twinscope.twin.errors import (
    AssetError,
    InvalidCommandError,
    TargetBehindTrocarError,
    UnknownNameError,
    UnreachableTargetError,
)
from twinscope.twin.rdt import RobotTwin
from twinscope.twin.scene import Scene, load_scene


def _shaft_trocar_offset(robot: RobotTwin) -> np.ndarray:
    """The trocar point in shaft coordinates at the robot's current joint positions."""
    T_world_shaft = robot.frame_pose(robot.scene.robot.shaft_frame)
    r = np.array(robot.scene.trocar.position) - T_world_shaft[:3, 3]
    return T_world_shaft[:3, :3].T @ r


def _set_motion_joints(robot: RobotTwin, q_motion: np.ndarray) -> None:
    robot.q[robot._active] = q_motion
    robot._update_kinematics()


def test_reset_puts_the_tcp_at_the_start_pose_through_the_trocar(robot: RobotTwin, scene: Scene) -> None:
    state = robot.reset()
    assert state.tcp_position_error < 1e-9
    assert state.tcp_orientation_error < 1e-9
    assert state.rcm_error < 1e-9
    np.testing.assert_allclose(state.T_world_tcp, scene.start.T_world_tcp, atol=1e-9)
    assert state.gripper_angle == pytest.approx(scene.start.gripper_angle)


def test_the_whole_lissajous_is_tracked_within_the_issue_bounds(scene: Scene) -> None:
    figures = track(scene, Lissajous(), duration=10.0)
    assert figures["ticks"] == 10_000
    assert figures["rcm_error_max_mm"] <= 0.05
    assert figures["tcp_error_max_mm"] <= 0.1
    assert figures["orientation_error_max_deg"] <= 0.2
    assert figures["limited_ticks"] == 0


def test_rcm_error_is_the_distance_of_the_trocar_from_the_shaft_axis(robot: RobotTwin, scene: Scene) -> None:
    rng = np.random.default_rng(3)
    q_rest = robot.q[robot._active].copy()
    _set_motion_joints(robot, q_rest + rng.normal(0.0, 0.02, q_rest.size))
    T_world_shaft = robot.frame_pose(scene.robot.shaft_frame)
    u = T_world_shaft[:3, 2]
    expected = np.linalg.norm(np.cross(np.array(scene.trocar.position) - T_world_shaft[:3, 3], u))
    state = robot.step(robot.frame_pose("tcp"), 0.1)
    # step() moves the robot; compare the formula on the pose it reached instead.
    T_world_shaft = robot.frame_pose(scene.robot.shaft_frame)
    u = T_world_shaft[:3, 2]
    reached = np.linalg.norm(np.cross(np.array(scene.trocar.position) - T_world_shaft[:3, 3], u))
    assert state.rcm_error == pytest.approx(reached, abs=1e-12)
    assert expected > 1e-4  # the perturbation really moved the shaft off the trocar
    assert state.rcm_error < expected  # and one tick pulled it back toward it


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_augmented_jacobian_matches_finite_differences(robot: RobotTwin, seed: int) -> None:
    rng = np.random.default_rng(seed)
    q0 = robot.q[robot._active] + rng.normal(0.0, 0.05, 9)
    _set_motion_joints(robot, q0)
    J_a = robot.augmented_jacobian()
    h = 1e-6
    for i in range(9):
        samples = []
        for sign in (+1.0, -1.0):
            q = q0.copy()
            q[i] += sign * h
            _set_motion_joints(robot, q)
            samples.append((robot.frame_pose("tcp"), _shaft_trocar_offset(robot)))
        (T_plus, r_plus), (T_minus, r_minus) = samples
        column = np.concatenate(
            [
                (T_plus[:3, 3] - T_minus[:3, 3]) / (2 * h),
                pin.log3(T_plus[:3, :3] @ T_minus[:3, :3].T) / (2 * h),
                # The trocar rows are the lateral velocity of the shaft point at the trocar, which
                # is minus the rate of the trocar's offset in shaft coordinates.
                -(r_plus[:2] - r_minus[:2]) / (2 * h),
            ]
        )
        np.testing.assert_allclose(J_a[:, i], column, atol=1e-7)


@pytest.mark.parametrize("frame", ["tcp", "wrist", "shaft_tip", "shaft_mid"])
def test_wrench_mapping_preserves_virtual_work(robot: RobotTwin, frame: str) -> None:
    rng = np.random.default_rng(11)
    J_a = robot.augmented_jacobian()
    J_poi = robot.point_jacobian(frame)
    for _ in range(20):
        w_poi = rng.normal(0.0, 1.0, 6) * np.array([1, 1, 1, 0.05, 0.05, 0.05])
        dq = rng.normal(0.0, 1e-3, 9)  # any small joint motion, null-space motion included
        w_tcp, w_trocar = robot.map_wrench_to_tcp(frame, w_poi)
        work_poi = w_poi @ (J_poi @ dq)
        work_task = np.concatenate([w_tcp, w_trocar]) @ (J_a @ dq)
        scale = np.linalg.norm(w_poi) * np.linalg.norm(J_poi @ dq) + 1e-300
        assert abs(work_poi - work_task) <= 1e-9 * scale


def test_wrench_mapping_virtual_work_against_finite_difference_motion(robot: RobotTwin, scene: Scene) -> None:
    """The same identity with the motions measured by forward kinematics instead of Jacobians."""
    rng = np.random.default_rng(5)
    q0 = robot.q[robot._active].copy()
    T_shaft = robot.frame_pose(scene.robot.shaft_frame)
    point = T_shaft[:3, 3] + 0.3 * T_shaft[:3, 2]  # a point on the shaft, 30 cm from its base
    w_poi = np.array([0.7, -0.4, 0.2, 0.0, 0.0, 0.0])
    w_tcp, w_trocar = robot.map_wrench_to_tcp(scene.robot.shaft_frame, w_poi, point_world=point)
    r0 = _shaft_trocar_offset(robot)
    T_tcp0 = robot.frame_pose("tcp")
    point_in_shaft = np.linalg.solve(T_shaft, np.append(point, 1.0))
    h = 1e-6
    dq = rng.normal(0.0, 1.0, 9)
    dq *= h / np.linalg.norm(dq)
    _set_motion_joints(robot, q0 + dq)
    moved_point = (robot.frame_pose(scene.robot.shaft_frame) @ point_in_shaft)[:3]
    T_tcp1 = robot.frame_pose("tcp")
    dx_task = np.concatenate(
        [T_tcp1[:3, 3] - T_tcp0[:3, 3], pin.log3(T_tcp1[:3, :3] @ T_tcp0[:3, :3].T), -(_shaft_trocar_offset(robot)[:2] - r0[:2])]
    )
    work_poi = w_poi[:3] @ (moved_point - point)
    work_task = np.concatenate([w_tcp, w_trocar]) @ dx_task
    assert work_poi == pytest.approx(work_task, rel=1e-4)


def test_a_pure_tcp_wrench_maps_to_itself(robot: RobotTwin) -> None:
    w = np.array([1.5, -2.0, 0.5, 0.01, 0.03, -0.02])
    w_tcp, w_trocar = robot.map_wrench_to_tcp("tcp", w)
    np.testing.assert_allclose(w_tcp, w, atol=1e-10)
    np.testing.assert_allclose(w_trocar, 0.0, atol=1e-10)


def test_a_lateral_force_on_the_shaft_is_shared_between_trocar_and_tcp(robot: RobotTwin, scene: Scene) -> None:
    T_shaft = robot.frame_pose(scene.robot.shaft_frame)
    push = 1.0 * T_shaft[:3, 0]  # 1 N across the shaft, at its middle (outside the patient)
    w_tcp, w_trocar = robot.map_wrench_to_tcp("shaft_mid", np.concatenate([push, np.zeros(3)]))
    assert np.linalg.norm(w_trocar) > 0.5  # most of it is taken by the trocar
    assert np.all(np.isfinite(w_tcp))
    several = robot.map_wrenches_to_tcp([("shaft_mid", np.concatenate([push, np.zeros(3)]), None)] * 2)
    np.testing.assert_allclose(several[0], 2 * w_tcp, atol=1e-12)


def test_unreachable_target_gives_bounded_flagged_motion(robot: RobotTwin, scene: Scene) -> None:
    far = scene.start.T_world_tcp.copy()
    far[:3, 3] += np.array([0.0, 0.4, -0.05])  # 0.4 m on, away from the base: past the arm's joint limits
    dq_max = robot.model.velocityLimit[robot._active] * robot.settings.dt
    q_prev = robot.q.copy()
    flagged = 0
    worst_rcm = 0.0
    for _ in range(1500):
        state = robot.step(far, scene.start.gripper_angle)
        assert np.all(np.isfinite(state.q))
        step = np.abs(state.q[robot._active] - q_prev[robot._active])
        assert np.all(step <= dq_max * (1 + 1e-9)), "a joint moved faster than its limit"
        assert np.all(state.q >= robot.model.lowerPositionLimit - 1e-12)
        assert np.all(state.q <= robot.model.upperPositionLimit + 1e-12)
        flagged += state.limited
        worst_rcm = max(worst_rcm, state.rcm_error)
        q_prev = state.q
    assert flagged > 0
    assert state.tcp_position_error > 0.01  # it really could not get there, and says so
    assert worst_rcm < 1e-4  # the TCP gave way, the shaft stayed in the trocar


def test_gripper_angle_is_clamped_to_its_range_and_flagged(robot: RobotTwin) -> None:
    T = robot.frame_pose("tcp")
    assert robot.step(T, 0.1).gripper_angle == pytest.approx(0.1)
    wide = robot.step(T, 0.5)
    assert wide.gripper_limited and wide.gripper_angle == pytest.approx(robot.gripper_range[1])
    shut = robot.step(T, -0.2)
    assert shut.gripper_limited and shut.gripper_angle == pytest.approx(robot.gripper_range[0])
    assert robot.gripper_range == pytest.approx((0.002, 0.21))


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_commands_are_rejected(robot: RobotTwin, bad: float) -> None:
    T = robot.frame_pose("tcp")
    q_before = robot.q.copy()
    T_bad = T.copy()
    T_bad[1, 3] = bad
    with pytest.raises(InvalidCommandError, match="NaN or inf"):
        robot.step(T_bad, 0.1)
    with pytest.raises(InvalidCommandError):
        robot.step(T, bad)
    np.testing.assert_array_equal(robot.q, q_before)


def test_target_behind_the_trocar_is_rejected(robot: RobotTwin, scene: Scene) -> None:
    T = robot.frame_pose("tcp").copy()
    T[:3, 3] = np.array(scene.trocar.position) - 0.01 * np.array(scene.trocar.axis)
    with pytest.raises(TargetBehindTrocarError, match="inside the patient"):
        robot.step(T, 0.1)


def test_malformed_command_shape_is_rejected(robot: RobotTwin) -> None:
    with pytest.raises(InvalidCommandError, match="4x4"):
        robot.step(np.eye(3), 0.1)


def test_unknown_frame_names_list_the_valid_ones(robot: RobotTwin) -> None:
    with pytest.raises(UnknownNameError, match=r"valid frames are: .*tcp"):
        robot.frame_pose("gripper_tip")


def test_malformed_robot_description_is_an_asset_error(scene: Scene, tmp_path: Path) -> None:
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(AssetError, match=r"broken\.urdf"):
        RobotTwin(dataclasses.replace(scene, robot=dataclasses.replace(scene.robot, urdf_path=broken)))


def test_a_scene_missing_a_key_names_file_and_key(scene: Scene, tmp_path: Path) -> None:
    text = scene.source.read_text().replace("min_tcp_depth = 0.03", "")
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('"../robots/mirosurge.urdf"', f'"{scene.robot.urdf_path}"'))
    with pytest.raises(AssetError, match=r"bad.toml: \[trocar.min_tcp_depth\] is missing"):
        load_scene(bad)


def test_a_scene_with_a_wrong_type_names_the_key(scene: Scene, tmp_path: Path) -> None:
    trocar_line = f"position = {list(scene.trocar.position)}"
    assert trocar_line in scene.source.read_text()
    text = scene.source.read_text().replace(trocar_line, 'position = "above the pad"')
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('"../robots/mirosurge.urdf"', f'"{scene.robot.urdf_path}"'))
    with pytest.raises(AssetError, match=r"\[trocar.position\] must be a list of 3 finite numbers"):
        load_scene(bad)


def test_unknown_scene_preset_lists_the_presets() -> None:
    with pytest.raises(UnknownNameError, match="valid scenes are: dlr"):
        load_scene("operating_room")


def test_poi_poses_lie_along_the_instrument(robot: RobotTwin, scene: Scene) -> None:
    poses = robot.poi_poses()
    assert set(poses) == set(scene.robot.pois)
    T_shaft = robot.frame_pose(scene.robot.shaft_frame)
    axis = T_shaft[:3, 2]
    for name in ("shaft_mid", "shaft_tip"):
        offset = poses[name][:3, 3] - T_shaft[:3, 3]
        assert np.linalg.norm(np.cross(offset, axis)) < 1e-12  # on the shaft axis
    assert np.linalg.norm(poses["shaft_tip"][:3, 3] - T_shaft[:3, 3]) == pytest.approx(0.4)


def test_near_a_singularity_the_motion_stays_bounded_and_is_flagged(robot: RobotTwin, scene: Scene) -> None:
    q = robot.q[robot._active].copy()
    q[3] = 0.0  # elbow stretched straight: the arm loses a direction
    q[5] = 0.0
    _set_motion_joints(robot, q)
    dq_max = robot.model.velocityLimit[robot._active] * robot.settings.dt
    target = scene.start.T_world_tcp
    damped = 0
    for _ in range(50):
        q_prev = robot.q[robot._active].copy()
        state = robot.step(target, 0.1)
        assert np.all(np.isfinite(state.q))
        assert np.all(np.abs(state.q[robot._active] - q_prev) <= dq_max * (1 + 1e-9))
        damped += state.damped
    assert damped > 0


def test_unreachable_start_pose_is_reported(robot: RobotTwin, scene: Scene) -> None:
    far = scene.start.T_world_tcp.copy()
    far[:3, 3] += np.array([0.0, 0.0, -0.6])  # 0.6 m below the pad: deeper than the instrument reaches
    with pytest.raises(UnreachableTargetError, match=r"past the trocar; the instrument reaches \d+ mm"):
        robot.reset(far)


def test_a_target_deeper_than_the_instrument_reaches_is_pulled_back(robot: RobotTwin, scene: Scene) -> None:
    deep = scene.start.T_world_tcp.copy()
    deep[:3, 3] = np.array(scene.trocar.position) + 0.6 * np.array(scene.trocar.axis)
    for _ in range(2000):
        state = robot.step(deep, 0.1)
    assert state.insertion_limited and state.limited
    depth = (state.T_world_tcp[:3, 3] - np.array(scene.trocar.position)) @ np.array(scene.trocar.axis)
    assert depth <= robot.max_tcp_depth + 1e-6
    assert state.rcm_error < 1e-6  # still through the trocar


def test_the_compiled_cholesky_solve_matches_numpy() -> None:
    rng = np.random.default_rng(3)
    J = rng.standard_normal((8, 9))
    L = np.empty((8, 8))
    manipulability = ik_kernel.factor(J, L)
    M = J @ J.T
    assert manipulability == pytest.approx(math.sqrt(np.linalg.det(M)), rel=1e-10)
    b, x = rng.standard_normal(8), np.empty(8)
    ik_kernel.cholesky_solve(L, b, x)
    np.testing.assert_allclose(x, np.linalg.solve(M, b), rtol=1e-10)


def test_wrench_mapping_matches_pinocchios_frame_jacobians_at_every_posture(robot: RobotTwin, scene: Scene) -> None:
    """Eq. (1) from data.J and the joint supports against J_poi^T w through pin.getFrameJacobian, solved by NumPy.

    The robot moves first: the mapping reads Pinocchio's data.J, which must follow the posture.
    """
    rng = np.random.default_rng(17)
    T0 = scene.start.T_world_tcp
    for k in range(40):
        T = T0.copy()
        T[:3, 3] += (0.01 * math.sin(0.05 * k), 0.01 * math.cos(0.05 * k) - 0.01, 0.002 * k / 40)
        robot.step(T, 0.1)
    model, data = robot.model, robot.data
    J_a = robot.augmented_jacobian()
    active = robot._active
    for frame in ("tcp", "wrist", "shaft_mid", "shaft_base", "shaft_tip"):
        frame_id = robot.frame_id(frame)
        pin.updateFramePlacement(model, data, frame_id)
        J_frame = pin.getFrameJacobian(model, data, frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:, active]
        origin = data.oMf[frame_id].translation
        for with_point in (False, True):
            w = rng.normal(0.0, 1.0, 6) * np.array([1, 1, 1, 0.05, 0.05, 0.05])
            point = origin + rng.normal(0.0, 0.02, 3) if with_point else None
            m_origin = w[3:] + (np.cross(point - origin, w[:3]) if with_point else 0.0)  # the moment about the frame origin
            tau = J_frame.T @ np.concatenate([w[:3], m_origin])
            expected = np.linalg.solve(J_a @ J_a.T, J_a @ tau)
            w_tcp, w_trocar = robot.map_wrench_to_tcp(frame, w, point)
            np.testing.assert_allclose(np.concatenate([w_tcp, w_trocar]), expected, rtol=1e-9, atol=1e-11)
