"""Teleoperation mapping: scaling, hand-eye rotation, relative orientation, clutch, grip, insertion clamp."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest

from twinscope.app.operator.teleop import Teleoperation, TeleopParameters, load_teleop, teleop_names
from twinscope.twin.errors import InvalidCommandError, ParameterError, UnknownNameError
from twinscope.twin.rdt import RobotTwin
from twinscope.twin.scene import Scene, homogeneous, rpy_to_matrix


@pytest.fixture(scope="module")
def station() -> TeleopParameters:
    return load_teleop("dlr")


Vector3 = tuple[float, float, float]


def handle(position: Vector3 = (0.0, 0.0, 0.0), rotvec: Vector3 = (0.0, 0.0, 0.0)) -> np.ndarray:
    return homogeneous(pin.exp3(np.array(rotvec)), position)


def test_the_dlr_station_preset(station: TeleopParameters) -> None:
    assert teleop_names() == ["dlr"]
    assert station.motion_scaling == 0.5
    assert np.allclose(station.R_world_device, rpy_to_matrix((0.0, 0.0, math.pi)))
    assert (station.gripper_angle_closed, station.gripper_angle_open) == (0.002, 0.21)


@pytest.mark.parametrize("scaling", [0.25, 0.5, 1.0])
@pytest.mark.parametrize("hand_eye_rpy", [(0.0, 0.0, math.pi), (0.3, -0.2, 1.1)])
def test_handle_motion_is_scaled_and_rotated_into_the_world(
    scene: Scene, station: TeleopParameters, scaling: float, hand_eye_rpy: tuple[float, float, float]
) -> None:
    params = dataclasses.replace(station, motion_scaling=scaling, hand_eye_rpy=hand_eye_rpy)
    teleop = Teleoperation(params, scene.trocar)
    T_handle_0 = handle((0.01, -0.02, 0.005), (0.1, 0.0, -0.2))
    T_tcp_0 = scene.start.T_world_tcp
    teleop.reset(T_handle_0, T_tcp_0, 0.45)
    rng = np.random.default_rng(7)
    R_wd = rpy_to_matrix(hand_eye_rpy)
    for _ in range(5):
        shift = rng.uniform(-0.02, 0.02, 3)
        turn = rng.uniform(-0.3, 0.3, 3)
        T_handle = homogeneous(pin.exp3(turn) @ T_handle_0[:3, :3], T_handle_0[:3, 3] + shift)
        command = teleop.step(T_handle, 0.45, False)
        assert command.T_world_tcp[:3, 3] == pytest.approx(T_tcp_0[:3, 3] + scaling * R_wd @ shift, abs=1e-12)
        # Orientation relative to the anchor, through the hand-eye rotation, unscaled.
        R_delta_device = T_handle[:3, :3] @ T_handle_0[:3, :3].T
        expected = R_wd @ R_delta_device @ R_wd.T @ T_tcp_0[:3, :3]
        assert command.T_world_tcp[:3, :3] == pytest.approx(expected, abs=1e-12)
        assert np.allclose(command.T_world_tcp[3], [0.0, 0.0, 0.0, 1.0])
        assert not command.clutched and not command.insertion_clamped


def test_the_dlr_hand_eye_rotation_maps_push_away_to_world_x(scene: Scene, station: TeleopParameters) -> None:
    teleop = Teleoperation(station, scene.trocar)
    teleop.reset(handle(), scene.start.T_world_tcp, 0.45)
    command = teleop.step(handle((-0.02, 0.0, 0.0)), 0.45, False)  # away from the operator
    assert command.T_world_tcp[:3, 3] - scene.start.T_world_tcp[:3, 3] == pytest.approx([0.01, 0.0, 0.0], abs=1e-12)


def test_while_clutched_the_tcp_holds_and_on_release_the_mapping_reanchors(scene: Scene, station: TeleopParameters) -> None:
    teleop = Teleoperation(station, scene.trocar)
    teleop.reset(handle(), scene.start.T_world_tcp, 0.45)
    before = teleop.step(handle((0.03, 0.0, 0.0), (0.0, 0.0, 0.2)), 0.45, False)
    held = []
    for position in ((0.03, 0.0, 0.0), (0.02, 0.01, 0.0), (-0.04, 0.02, 0.01), (-0.05, 0.0, 0.0)):  # re-centring
        command = teleop.step(handle(position, (0.0, 0.0, -0.3)), 0.1, True)
        held.append(command)
        assert command.clutched
        assert np.array_equal(command.T_world_tcp, before.T_world_tcp)
        assert command.gripper_angle == before.gripper_angle  # the jaws hold too
    assert teleop.clutch_count == 1  # one press, however long it is held
    release_pose = handle((-0.05, 0.0, 0.0), (0.0, 0.0, -0.3))
    after = teleop.step(release_pose, 0.45, False)
    assert not after.clutched
    assert after.T_world_tcp == pytest.approx(before.T_world_tcp, abs=1e-12)  # no jump on release
    moved = teleop.step(handle((-0.03, 0.0, 0.0), (0.0, 0.0, -0.3)), 0.45, False)
    expected = 0.5 * station.R_world_device @ [0.02, 0.0, 0.0]
    assert moved.T_world_tcp[:3, 3] - before.T_world_tcp[:3, 3] == pytest.approx(expected, abs=1e-12)
    teleop.step(release_pose, 0.45, True)
    teleop.step(release_pose, 0.45, True)
    teleop.step(release_pose, 0.45, False)
    teleop.step(release_pose, 0.45, True)
    assert teleop.clutch_count == 3


def test_the_grip_maps_linearly_onto_the_jaw_range(scene: Scene, station: TeleopParameters) -> None:
    teleop = Teleoperation(station, scene.trocar)
    closed, opened = station.device_grip_closed, station.device_grip_open
    gain = (0.21 - 0.002) / (0.40 - 0.05)  # the dlr preset's two points, by hand
    assert teleop.gripper_angle(closed) == pytest.approx(0.002)
    assert teleop.gripper_angle(opened) == pytest.approx(0.21)
    assert teleop.gripper_angle(0.5 * (closed + opened)) == pytest.approx(0.106)
    assert teleop.gripper_angle(0.0) == pytest.approx(0.002 - 0.05 * gain)  # the same line beyond the two points
    assert teleop.gripper_angle(0.5) == pytest.approx(0.21 + 0.10 * gain)
    teleop.reset(handle(), scene.start.T_world_tcp, opened)
    assert teleop.step(handle(), closed + 0.25 * (opened - closed), False).gripper_angle == pytest.approx(0.002 + 0.25 * 0.208)


def test_the_robot_twin_keeps_the_commanded_jaws_in_their_range(scene: Scene, station: TeleopParameters, robot: RobotTwin) -> None:
    """The one clamp of the gripper angle: the robot twin's, to the instrument's jaw range (the URDF's 0.002 .. 0.21 rad)."""
    teleop = Teleoperation(station, scene.trocar)
    robot.reset()
    teleop.reset(handle(), scene.start.T_world_tcp, 0.45)
    for device_grip, jaws, limited in ((0.0, 0.002, True), (0.2, 0.002 + 0.15 / 0.35 * 0.208, False), (0.5, 0.21, True)):
        command = teleop.step(handle(), device_grip, False)
        state = robot.step(command.T_world_tcp, command.gripper_angle)
        assert state.gripper_angle == pytest.approx(jaws) and state.gripper_limited is limited


def test_commands_behind_the_trocar_are_clamped_into_the_patient(scene: Scene, station: TeleopParameters, robot: RobotTwin) -> None:
    teleop = Teleoperation(station, scene.trocar)
    robot.reset()
    teleop.reset(handle(), scene.start.T_world_tcp, 0.45)
    axis, trocar = np.array(scene.trocar.axis), np.array(scene.trocar.position)
    for step in range(1, 80):  # pull the instrument out, far beyond where the trocar would stop it
        command = teleop.step(handle((0.0, 0.0, 0.005 * step)), 0.45, False)
        depth = float((command.T_world_tcp[:3, 3] - trocar) @ axis)
        assert depth >= scene.trocar.min_tcp_depth + station.insertion_margin - 1e-12
        robot.step(command.T_world_tcp, command.gripper_angle)  # never TargetBehindTrocarError
    assert command.insertion_clamped
    assert depth == pytest.approx(scene.trocar.min_tcp_depth + station.insertion_margin)
    # Moving back re-engages the mapping where it was: the clamp holds no state.
    back = teleop.step(handle((0.0, 0.0, 0.01)), 0.45, False)
    assert not back.insertion_clamped
    assert back.T_world_tcp[:3, 3] == pytest.approx(scene.start.T_world_tcp[:3, 3] + [0.0, 0.0, 0.005], abs=1e-12)


def test_commands_too_deep_are_clamped(scene: Scene, station: TeleopParameters) -> None:
    params = dataclasses.replace(station, max_insertion_depth=0.15, motion_scaling=2.0)
    teleop = Teleoperation(params, scene.trocar)
    teleop.reset(handle(), scene.start.T_world_tcp, 0.45)
    command = teleop.step(handle((0.0, 0.0, -0.07)), 0.45, False)
    depth = float((command.T_world_tcp[:3, 3] - np.array(scene.trocar.position)) @ np.array(scene.trocar.axis))
    assert command.insertion_clamped and depth == pytest.approx(0.15)


def test_step_before_reset_and_bad_poses_raise(scene: Scene, station: TeleopParameters) -> None:
    teleop = Teleoperation(station, scene.trocar)
    with pytest.raises(InvalidCommandError, match="before reset"):
        teleop.step(handle(), 0.45, False)
    teleop.reset(handle(), scene.start.T_world_tcp, 0.45)
    broken = handle()
    broken[1, 3] = math.nan
    with pytest.raises(InvalidCommandError, match="NaN or inf"):
        teleop.step(broken, 0.45, False)
    with pytest.raises(InvalidCommandError, match="4x4"):
        teleop.step(np.eye(3), 0.45, False)


def test_bad_parameters_are_named(station: TeleopParameters, scene: Scene) -> None:
    with pytest.raises(UnknownNameError, match="unknown teleoperation preset 'davinci'; valid teleoperation presets are: dlr"):
        load_teleop("davinci")
    with pytest.raises(ParameterError, match=r"device_grip_closed 0\.5 must be below device_grip_open"):
        dataclasses.replace(station, device_grip_closed=0.5)
    with pytest.raises(ParameterError, match=r"TeleopParameters.motion_scaling must be a finite number in \(0.0, 10.0\], got 0.0"):
        dataclasses.replace(station, motion_scaling=0.0)
    with pytest.raises(ParameterError, match="max_insertion_depth"):
        Teleoperation(dataclasses.replace(station, max_insertion_depth=0.01), scene.trocar)
