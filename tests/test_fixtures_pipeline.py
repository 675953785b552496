"""The per-tick pipeline: eq. (1) mapping, switching fade, hand-eye rotation, limits, bad input."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings, target
from hypothesis import strategies as st

from twinscope.app.bench.fixtures import pad_workspace_limit
from twinscope.fixtures import (
    AttractiveParams,
    CapsuleBoxProbe,
    CapsulePoi,
    ConstantScale,
    DeviceSample,
    FixturePipeline,
    GripperWallParams,
    LorentzianScale,
    PassivitySettings,
    PathParams,
    PipelineConfig,
    RepulsiveParams,
    SineCurve,
    attractive_wrench,
    gripper_wall_force,
    repulsive_point_force,
)
from twinscope.twin.errors import TwinscopeError
from twinscope.twin.rdt import RobotTwin
from twinscope.twin.scene import Scene, homogeneous, load_scene

NO_PASSIVITY = PassivitySettings(enabled=False)


def _frames(robot: RobotTwin, pipeline: FixturePipeline) -> dict[str, np.ndarray]:
    return {name: robot.frame_pose(name) for name in pipeline.required_frames}


def _device_at(T: np.ndarray, gripper: float) -> DeviceSample:
    return DeviceSample(position=T[:3, 3].copy(), rotation=T[:3, :3].copy(), gripper_angle=gripper)


def _af_near(T_tcp: np.ndarray, offset: np.ndarray, stiffness: float, half_distance: float) -> AttractiveParams:
    T = T_tcp.copy()
    T[:3, 3] += offset
    return AttractiveParams(T_world_af=T, td_af=0.0, rd_af=0.3, stiffness=stiffness, s_f=LorentzianScale(half_distance=half_distance))


def _run(pipeline: FixturePipeline, frames, device: DeviceSample, ticks: int, switches: dict[int, list]) -> tuple[np.ndarray, np.ndarray]:
    rendered, computed = [], []
    for k in range(ticks):
        if k in switches:
            pipeline.set_fixtures(switches[k])
        out = pipeline.tick(frames, device.gripper_angle, device)
        rendered.append(out.wrench_device[:3])
        computed.append(out.wrench_tcp[:3])
    return np.array(rendered), np.array(computed)


def _steps(forces: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.diff(forces, axis=0), axis=1)


# --------------------------------------------------------------------------------- switching
def test_replacing_one_af_by_another_never_steps_more_than_50_mN_per_tick(robot: RobotTwin, scene: Scene) -> None:
    rng = np.random.default_rng(21)
    T_tcp = robot.frame_pose("tcp")
    device = _device_at(T_tcp, scene.start.gripper_angle)
    big_switches = 0
    for _ in range(8):
        # Stiffness and scale keep each AF within the device's 12 N (K h / 2 <= 12 N).
        first, second = (
            _af_near(T_tcp, rng.uniform(-0.015, 0.015, size=3), rng.uniform(500.0, 2400.0), rng.uniform(0.005, 0.01)) for _ in range(2)
        )
        pipeline = FixturePipeline(robot, pad_workspace_limit(scene))
        frames = _frames(robot, pipeline)
        rendered, computed = _run(pipeline, frames, device, 2000, {0: [first], 300: [second]})
        assert _steps(rendered).max() <= 0.05
        # Without the fade the device would get the whole difference between the two AFs at once.
        difference = attractive_wrench(T_tcp, np.zeros(6), second)[:3] - attractive_wrench(T_tcp, np.zeros(6), first)[:3]
        np.testing.assert_allclose(computed[300] - computed[299], difference, atol=1e-9)
        big_switches += np.linalg.norm(difference) > 1.0
        # Faded over after 1.7 s: (1 + t/tau) exp(-t/tau) = 0.2 % of the difference left.
        np.testing.assert_allclose(rendered[-1], computed[-1], atol=0.05)
    assert big_switches >= 6


def test_switching_again_during_a_fade_stays_smooth(robot: RobotTwin, scene: Scene) -> None:
    T_tcp = robot.frame_pose("tcp")
    device = _device_at(T_tcp, scene.start.gripper_angle)
    afs = [_af_near(T_tcp, np.array(o), 2000.0, 0.01) for o in ((0.01, 0, 0), (0, -0.01, 0), (-0.01, 0.005, 0))]
    pipeline = FixturePipeline(robot, pad_workspace_limit(scene))
    rendered, computed = _run(pipeline, _frames(robot, pipeline), device, 1500, {0: [afs[0]], 300: [afs[1]], 340: [afs[2]], 360: []})
    assert _steps(computed).max() > 5.0
    assert _steps(rendered).max() <= 0.05


def test_assistance_off_fades_the_rendered_wrench_out_and_keeps_computing(robot: RobotTwin, scene: Scene) -> None:
    T_tcp = robot.frame_pose("tcp")
    device = _device_at(T_tcp, scene.start.gripper_angle)
    pipeline = FixturePipeline(robot, pad_workspace_limit(scene))
    pipeline.set_fixtures([_af_near(T_tcp, np.array([0.01, 0.0, 0.0]), 2000.0, 0.01)])
    frames = _frames(robot, pipeline)
    rendered = []
    for k in range(5000):
        if k == 2500:
            pipeline.assistance = False
        out = pipeline.tick(frames, device.gripper_angle, device)
        rendered.append(out.wrench_device[:3])
        assert out.wrench_tcp[0] == pytest.approx(10.0)  # 2000 N/m x 10 mm x s_f(10 mm) = 1/2
    rendered = np.array(rendered)
    assert _steps(rendered).max() <= 0.05
    assert np.linalg.norm(rendered[2499]) == pytest.approx(10.0, abs=0.01)
    assert np.linalg.norm(rendered[-1]) < 0.01


# ----------------------------------------------------------------------------------- mapping
def _no_fade(**kwargs: object) -> PipelineConfig:
    return PipelineConfig(fade_time_constant=1e-9, passivity=NO_PASSIVITY, **kwargs)


def test_wrist_and_shaft_wrenches_go_through_eq_1(robot: RobotTwin, scene: Scene) -> None:
    p_wrist = robot.frame_pose("wrist")[:3, 3]
    T_shaft = robot.frame_pose("shaft_base")
    length = float(np.linalg.norm(robot.frame_pose("shaft_tip")[:3, 3] - T_shaft[:3, 3]))
    shaft = CapsulePoi(frame="shaft_base", length=length, radius=0.005)
    # A box around the wrist only (the TCP is 25 mm below it, outside).
    rf = RepulsiveParams(
        T_world_rf=homogeneous(np.eye(3), p_wrist + (0.0, 0.0, -0.004)),
        dim_rf=(0.02, 0.02, 0.012),
        pd_rf=0.006,
        pois=("tcp", "wrist", shaft),
    )
    pipeline = FixturePipeline(robot, pad_workspace_limit(scene), _no_fade())
    pipeline.set_fixtures([rf])
    frames = _frames(robot, pipeline)
    device = _device_at(frames["tcp"], scene.start.gripper_angle)
    pipeline.tick(frames, device.gripper_angle, device)
    out = pipeline.tick(frames, device.gripper_angle, device)
    f_wrist = repulsive_point_force(p_wrist, np.zeros(3), rf)
    depth, n, point = CapsuleBoxProbe(rf, (shaft,)).penetration(shaft, frames["shaft_base"])
    f_shaft = 1000.0 * min(depth, rf.pd_rf) * np.array(n)
    assert np.linalg.norm(f_wrist) > 1.0 and np.linalg.norm(f_shaft) > 1.0
    expected, _ = robot.map_wrenches_to_tcp(
        [("wrist", np.concatenate([f_wrist, np.zeros(3)]), None), ("shaft_base", np.concatenate([f_shaft, np.zeros(3)]), np.array(point))]
    )
    # fcl's EPA gives the contact to about 10 um, not bit-for-bit the same from call to call.
    np.testing.assert_allclose(out.wrench_tcp, expected, atol=1e-4)


def test_the_mapper_takes_the_contact_point_as_a_tuple_as_well_as_an_array(robot: RobotTwin) -> None:
    """fcl's contact point comes as a float tuple; the mapping must not depend on the sequence type."""
    T_shaft = robot.frame_pose("shaft_base")
    point = T_shaft[:3, 3] + 0.1 * T_shaft[:3, 2] + 0.004 * T_shaft[:3, 0]
    w = np.array([1.0, -2.0, 0.5, 0.01, 0.0, -0.02])
    as_array = robot.map_wrenches_to_tcp([("wrist", w, None), ("shaft_base", w, point)])
    as_tuple = robot.map_wrenches_to_tcp([("wrist", w, None), ("shaft_base", w, tuple(point.tolist()))])
    for a, b in zip(as_array, as_tuple, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("scale", [1.0, 0.4])
def test_tcp_wrench_is_rotated_into_the_device_frame_and_scaled_with_the_motion(robot: RobotTwin, scene: Scene, scale: float) -> None:
    R_device_world = pin.exp3(np.array([0.3, -1.2, 0.5]))
    T_tcp = robot.frame_pose("tcp")
    T_af = T_tcp.copy()
    T_af[:3, 3] += (0.004, -0.003, 0.0)
    T_af[:3, :3] = pin.exp3(np.array([0.0, 0.0, 0.5])) @ T_af[:3, :3]
    af = AttractiveParams(T_world_af=T_af, td_af=0.0, rd_af=0.0, stiffness=1000.0)
    pipeline = FixturePipeline(robot, pad_workspace_limit(scene), _no_fade(R_device_world=R_device_world, force_scale=scale))
    pipeline.set_fixtures([af])
    frames = _frames(robot, pipeline)
    device = _device_at(T_tcp, scene.start.gripper_angle)
    pipeline.tick(frames, device.gripper_angle, device)
    out = pipeline.tick(frames, device.gripper_angle, device)
    w = attractive_wrench(T_tcp, np.zeros(6), af)
    np.testing.assert_allclose(out.wrench_tcp, w, atol=1e-12)
    np.testing.assert_allclose(out.wrench_device, np.concatenate([scale * R_device_world @ w[:3], R_device_world @ w[3:]]), atol=1e-12)


def test_gripper_wall_reaches_the_device_gripper(robot: RobotTwin, scene: Scene) -> None:
    wall = GripperWallParams(angle=0.17, force=1.0, width=0.02)
    pipeline = FixturePipeline(robot, pad_workspace_limit(scene), _no_fade())
    pipeline.set_fixtures([wall])
    frames = _frames(robot, pipeline)
    for q in (0.2, 0.183, 0.176, 0.165, 0.151):
        device = _device_at(frames["tcp"], q)
        out = pipeline.tick(frames, q, device)
        out = pipeline.tick(frames, q, device)
        assert out.gripper_force_device == pytest.approx(gripper_wall_force(q, wall)) == pytest.approx(out.gripper_force)


# ------------------------------------------------------------------------------- limits, input
def test_rendered_force_is_saturated_keeping_its_direction(robot: RobotTwin, scene: Scene) -> None:
    T_tcp = robot.frame_pose("tcp")
    T_af = T_tcp.copy()
    T_af[:3, 3] += (0.02, 0.01, 0.0)
    af = AttractiveParams(T_world_af=T_af, td_af=0.0, rd_af=0.0, stiffness=4000.0, s_f=ConstantScale(value=1.0))
    pipeline = FixturePipeline(robot, pad_workspace_limit(scene), _no_fade())
    pipeline.set_fixtures([af])
    frames = _frames(robot, pipeline)
    device = _device_at(T_tcp, scene.start.gripper_angle)
    pipeline.tick(frames, device.gripper_angle, device)
    out = pipeline.tick(frames, device.gripper_angle, device)
    assert np.linalg.norm(out.wrench_tcp[:3]) > 80.0 and out.saturated
    assert np.linalg.norm(out.wrench_device[:3]) == pytest.approx(12.0)
    direction = out.wrench_tcp[:3] / np.linalg.norm(out.wrench_tcp[:3])
    np.testing.assert_allclose(out.wrench_device[:3] / 12.0, direction, atol=1e-12)


def test_non_finite_input_gives_zero_output_then_fades_back_in(robot: RobotTwin, scene: Scene) -> None:
    T_tcp = robot.frame_pose("tcp")
    pipeline = FixturePipeline(robot, pad_workspace_limit(scene), PipelineConfig(passivity=NO_PASSIVITY))
    pipeline.set_fixtures([_af_near(T_tcp, np.array([0.01, 0.0, 0.0]), 2000.0, 0.01)])
    frames = _frames(robot, pipeline)
    device = _device_at(T_tcp, scene.start.gripper_angle)
    for _ in range(1500):
        before = pipeline.tick(frames, device.gripper_angle, device)
    bad = dict(frames)
    bad["tcp"] = frames["tcp"].copy()
    bad["tcp"][0, 3] = math.nan
    out = pipeline.tick(bad, device.gripper_angle, device)
    assert not out.valid and np.array_equal(out.wrench_device, np.zeros(6)) and out.gripper_force_device == 0.0
    nan_device = DeviceSample(position=np.array([math.inf, 0.0, 0.0]), rotation=np.eye(3), gripper_angle=0.1)
    assert not pipeline.tick(frames, 0.1, nan_device).valid
    assert not pipeline.tick(frames, math.nan, device).valid
    rendered = [np.zeros(3)]
    for _ in range(1000):
        out = pipeline.tick(frames, device.gripper_angle, device)
        assert out.valid
        rendered.append(out.wrench_device[:3])
    assert np.linalg.norm(before.wrench_device[:3]) == pytest.approx(10.0, abs=0.05)
    assert _steps(np.array(rendered)).max() <= 0.05


def test_missing_frame_is_named_with_the_frames_needed(robot: RobotTwin, scene: Scene) -> None:
    pipeline = FixturePipeline(robot, pad_workspace_limit(scene))
    pipeline.set_fixtures([RepulsiveParams(T_world_rf=np.eye(4), dim_rf=(0.1, 0.1, 0.1), pd_rf=0.004, pois=("tcp", "wrist"))])
    assert pipeline.required_frames == ("tcp", "wrist")
    device = _device_at(np.eye(4), 0.1)
    with pytest.raises(TwinscopeError, match=r"frame 'wrist' missing.*need: tcp, wrist"):
        pipeline.tick({"tcp": np.eye(4)}, 0.1, device)


def test_path_tracker_survives_a_switch_that_keeps_the_same_path(robot: RobotTwin, scene: Scene) -> None:
    pf = PathParams(curve=SineCurve.from_scene(scene.path), td_af=0.001)
    af = _af_near(robot.frame_pose("tcp"), np.zeros(3), 400.0, 0.01)
    pipeline = FixturePipeline(robot, pad_workspace_limit(scene))
    pipeline.set_fixtures([pf])
    frames = _frames(robot, pipeline)
    device = _device_at(frames["tcp"], 0.1)
    assert pipeline.path_parameter(pf) is None
    pipeline.tick(frames, 0.1, device)
    s = pipeline.path_parameter(pf)
    assert s is not None
    pipeline.set_fixtures([af, pf])  # the same path object stays: its tracker too
    assert pipeline.path_parameter(pf) == s
    fresh = PathParams(curve=pf.curve, td_af=0.001)
    pipeline.set_fixtures([af, fresh])  # an equal but new path starts afresh
    assert pipeline.path_parameter(fresh) is None
    with pytest.raises(TwinscopeError, match="not active"):
        pipeline.path_parameter(pf)
    assert pipeline.fixtures[0] is af
    pipeline.set_fixtures([GripperWallParams(angle=0.1, force=1.0, width=0.01, enabled=False)])
    assert pipeline.fixtures == ()


# ------------------------------------------------------------------------------ property test
_SCENE = load_scene("dlr")
_ROBOT = RobotTwin(_SCENE)
_SHAFT = CapsulePoi(frame="shaft_base", length=0.4, radius=0.005)


def _pose(rotvec: list[float], position: list[float]) -> np.ndarray:
    return homogeneous(pin.exp3(np.array(rotvec)), np.array(position) + (0.33, -0.38, 0.2))


vectors = st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3)
positions = st.lists(st.floats(-0.05, 0.05), min_size=3, max_size=3)


@st.composite
def fixture_sets(draw: st.DrawFn) -> list:
    fixtures: list = [
        AttractiveParams(
            T_world_af=_pose(draw(vectors), draw(positions)),
            td_af=draw(st.floats(0.0, 0.02)),
            rd_af=draw(st.floats(0.0, math.pi)),
            stiffness=draw(st.floats(0.0, 4000.0)),
            damping=draw(st.floats(0.0, 30.0)),
            rotational_stiffness=draw(st.floats(0.0, 1.0)),
            rotational_damping=draw(st.floats(0.0, 0.07)),
            s_f=draw(st.sampled_from([LorentzianScale(half_distance=0.01), ConstantScale(value=1.0)])),
            s_m=ConstantScale(value=draw(st.floats(0.0, 1.0))),
            poi=draw(st.sampled_from(["tcp", "wrist"])),
        ),
        RepulsiveParams(
            T_world_rf=_pose(draw(vectors), draw(positions)),
            dim_rf=(draw(st.floats(0.01, 0.2)), draw(st.floats(0.01, 0.2)), draw(st.floats(0.01, 0.2))),
            pd_rf=draw(st.floats(0.0005, 0.005)),
            stiffness=draw(st.floats(0.0, 4000.0)),
            damping=draw(st.floats(0.0, 30.0)),
            pois=("tcp", "wrist", _SHAFT),
        ),
        GripperWallParams(angle=draw(st.floats(0.0, 0.25)), force=draw(st.floats(0.0, 8.0)), width=draw(st.floats(0.001, 0.1))),
    ]
    if draw(st.booleans()):
        fixtures.append(
            PathParams(
                curve=SineCurve.from_scene(_SCENE.path),
                td_af=draw(st.floats(0.0, 0.01)),
                stiffness=draw(st.floats(0.0, 4000.0)),
                damping=draw(st.floats(0.0, 30.0)),
            )
        )
    return fixtures


@settings(max_examples=40, deadline=None)
@given(
    fixtures=fixture_sets(),
    poses=st.lists(st.tuples(vectors, positions), min_size=3, max_size=3),
    motion=st.lists(st.floats(-0.01, 0.01), min_size=7, max_size=7),
    gripper=st.floats(0.0, 0.25),
    broken=st.sampled_from([None, "tcp", "gripper"]),
)
def test_rendered_wrench_never_exceeds_the_limits_and_is_always_finite(fixtures, poses, motion, gripper, broken) -> None:
    pipeline = FixturePipeline(_ROBOT, pad_workspace_limit(_SCENE))
    pipeline.set_fixtures(fixtures)
    frames = {name: _pose(r, p) for name, (r, p) in zip(("tcp", "wrist", "shaft_base"), poses, strict=True)}
    step = np.array(motion)
    limits = pipeline.config.limits
    largest = 0.0
    for k in range(30):
        moved = {name: T.copy() for name, T in frames.items()}
        for T in moved.values():
            T[:3, 3] += k * step[:3]  # up to 10 m/s, through and out of the boxes
        q = gripper + k * step[6]
        if broken == "tcp" and k == 15:
            moved["tcp"][1, 1] = math.inf
        if broken == "gripper" and k == 20:
            q = math.nan
        T_dev = homogeneous(pin.exp3(k * step[3:6]), k * step[:3])
        out = pipeline.tick(moved, q, DeviceSample(position=T_dev[:3, 3], rotation=T_dev[:3, :3], gripper_angle=q))
        assert np.isfinite(out.wrench_device).all() and math.isfinite(out.gripper_force_device)
        assert np.linalg.norm(out.wrench_device[:3]) <= limits.max_force * (1 + 1e-12)
        assert np.linalg.norm(out.wrench_device[3:]) <= limits.max_torque * (1 + 1e-12)
        assert abs(out.gripper_force_device) <= limits.max_gripper_force
        assert out.valid == (not ((broken == "tcp" and k == 15) or (broken == "gripper" and k == 20)))
        largest = max(largest, float(np.linalg.norm(out.wrench_tcp[:3])))
    target(largest, label="largest computed force [N]")  # steer the search toward wrenches beyond the limits


# --------------------------------------------------------------------- velocities for damping
def test_damping_uses_the_velocities_over_the_last_tick(robot: RobotTwin, scene: Scene) -> None:
    """POI velocities are finite differences of consecutive poses: linear, angular and of a body point."""
    dt = 0.001
    w = np.array([-2.0, 0.0, 0.0])  # the tilted shaft swings about world x at 2 rad/s ...
    v = np.array([0.05, 0.0, -0.02])  # ... while its base frame moves
    T0 = homogeneous(pin.exp3(np.array([0.5, 0.0, 0.0])) @ np.diag([1.0, -1.0, -1.0]), (0.3, -0.4, 0.6))  # +z down, tilted
    T_af = homogeneous(pin.exp3(np.array([0.3, 0.0, 0.0])) @ T0[:3, :3], T0[:3, 3])
    af = AttractiveParams(
        T_world_af=T_af,
        td_af=0.0,
        rd_af=0.0,
        stiffness=0.0,
        damping=0.0,
        rotational_stiffness=0.0,
        rotational_damping=0.05,
        s_m=ConstantScale(value=1.0),
        poi="shaft_base",
    )
    shaft = CapsulePoi(frame="shaft_base", length=0.4, radius=0.005)
    tip = T0[:3, 3] + 0.4 * T0[:3, 2]
    rf = RepulsiveParams(
        T_world_rf=homogeneous(np.eye(3), (tip[0], tip[1], tip[2] - 0.005 + 0.002 - 0.01)),
        dim_rf=(0.2, 0.2, 0.02),
        pd_rf=0.008,
        stiffness=0.0,
        damping=10.0,
        damping_ramp=1e-4,
        pois=(shaft,),
    )
    pipeline = FixturePipeline(robot, pad_workspace_limit(scene), _no_fade())
    T1 = homogeneous(pin.exp3(w * dt) @ T0[:3, :3], T0[:3, 3] + v * dt)
    T_tcp = homogeneous(np.eye(3), (0.3, -0.4, 0.3))  # above the workspace limit: no force there
    for fixtures, check in (([af], "torque"), ([rf], "force")):
        pipeline.set_fixtures(fixtures)
        device = _device_at(np.eye(4), 0.1)
        pipeline.tick({"tcp": T_tcp, "shaft_base": T0}, 0.1, device)
        out = pipeline.tick({"tcp": T_tcp, "shaft_base": T1}, 0.1, device)
        if check == "torque":
            u = pin.log3(T_af[:3, :3] @ T1[:3, :3].T)
            u /= np.linalg.norm(u)
            expected = -0.05 * (w @ u) * u
            mapped = robot.map_wrenches_to_tcp([("shaft_base", np.concatenate([np.zeros(3), expected]), None)])[0]
            np.testing.assert_allclose(out.wrench_tcp, mapped, rtol=1e-5, atol=1e-12)
        else:
            _, n, point = CapsuleBoxProbe(rf, (shaft,)).penetration(shaft, T1)
            x = np.array(point)
            x_prev = T0[:3, :3] @ T1[:3, :3].T @ (x - T1[:3, 3]) + T0[:3, 3]  # where the body point was a tick ago
            v_point = (x - x_prev) / dt
            np.testing.assert_allclose(v_point, v + np.cross(w, x - T1[:3, 3]), rtol=5e-3)  # rigid-body velocity
            f = -10.0 * (v_point @ n) * np.array(n)
            assert f @ np.array(n) > 3.0  # mostly from w x r: the frame origin alone moves in at 0.02 m/s
            mapped = robot.map_wrenches_to_tcp([("shaft_base", np.concatenate([f, np.zeros(3)]), np.array(point))])[0]
            np.testing.assert_allclose(out.wrench_tcp, mapped, rtol=1e-4, atol=1e-3)  # fcl EPA: ~10 um


def test_reset_forgets_velocities_trackers_fade_and_energy(robot: RobotTwin, scene: Scene) -> None:
    rf = RepulsiveParams(
        T_world_rf=homogeneous(np.eye(3), (0.3, -0.4, 0.25)), dim_rf=(0.1, 0.1, 0.1), pd_rf=0.005, stiffness=1000.0, damping=20.0
    )  # above the workspace limit
    pf = PathParams(curve=SineCurve.from_scene(scene.path), td_af=0.001, stiffness=0.0, damping=0.0)  # tracks, no force
    pipeline = FixturePipeline(robot, pad_workspace_limit(scene), _no_fade())
    pipeline.set_fixtures([rf, pf])
    device = _device_at(np.eye(4), 0.1)
    outside = homogeneous(np.eye(3), (0.3, -0.4, 0.45))
    inside = homogeneous(np.eye(3), (0.3, -0.4, 0.298))  # 2 mm below the box's top face
    pipeline.tick({"tcp": outside}, 0.1, device)
    moved = pipeline.tick({"tcp": inside}, 0.1, device)  # the jump reads as 152 m/s into the box
    assert moved.wrench_tcp[2] > 100.0
    pipeline.reset()
    assert pipeline.path_parameter(pf) is None and pipeline._port.energy == 0.0
    fresh = pipeline.tick({"tcp": inside}, 0.1, device)
    np.testing.assert_allclose(fresh.wrench_tcp, (0.0, 0.0, 1000.0 * 0.002, 0.0, 0.0, 0.0), atol=1e-12)  # spring only
    assert pipeline.path_parameter(pf) is not None
