"""The compiled fixture tick (twinscope.fixtures.kernel) against references outside it.

The main check runs one pipeline tick with every kind of fixture, POIs on and off the TCP, and
compares it with the same laws written out in NumPy: Pinocchio's log3 and frame Jacobians for the
torques and eq. (1), np.interp for the table scale, a bounded scalar minimisation for the path's
closest point, python-fcl's contact (the library the pipeline queries) for the capsule.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest
from scipy.optimize import minimize_scalar

from twinscope.app.bench.fixtures import busiest_state
from twinscope.fixtures import (
    AttractiveParams,
    CapsuleBoxProbe,
    CapsulePoi,
    DeviceSample,
    FixtureCapacityError,
    FixturePipeline,
    GripperWallParams,
    LorentzianScale,
    PassivitySettings,
    PathParams,
    PipelineConfig,
    PolynomialCurve,
    RepulsiveParams,
    SineCurve,
    SplineCurve,
    TableScale,
    WorkspaceLimitParams,
)
from twinscope.fixtures.kernel import MAX_ATTRACTIVE, MAX_TABLE
from twinscope.twin.rdt import RobotTwin
from twinscope.twin.scene import Scene, homogeneous

DT = 0.001


def test_curves_agree_with_numpy_and_scipy() -> None:
    rng = np.random.default_rng(7)
    waypoints = tuple(tuple(p) for p in rng.uniform(-0.05, 0.05, (6, 3)) + (0.35, -0.38, 0.2))
    spline = SplineCurve(waypoints=waypoints)
    poly = PolynomialCurve(coefficients=((0.325, 0.075), (-0.381, 0.02, -0.05, 0.03), (0.205, 0.0, 0.01)))
    for s in rng.uniform(0.0, 1.0, 200):
        c, d1, d2 = (np.array(v) for v in spline.evaluate(s))
        np.testing.assert_allclose(c, spline._spline(s), atol=1e-14)
        np.testing.assert_allclose(d1, spline._spline(s, 1), atol=1e-12)
        np.testing.assert_allclose(d2, spline._spline(s, 2), atol=1e-10)
        c, d1, d2 = (np.array(v) for v in poly.evaluate(s))
        for i, coefficients in enumerate(poly.coefficients):
            p = np.polynomial.Polynomial(coefficients)
            assert abs(c[i] - p(s)) < 1e-15
            assert abs(d1[i] - p.deriv(1)(s)) < 1e-14 and abs(d2[i] - p.deriv(2)(s)) < 1e-13


# ------------------------------------------------------------------------- NumPy reference
def _spring_force(x: float, v_along: float, stiffness: float, damping: float, ramp: float) -> float:
    """K x - D g(x) v_along, g(x) = min(x / ramp, 1)."""
    return stiffness * x - damping * min(x / ramp, 1.0) * v_along


def _af_reference(af: AttractiveParams, T: np.ndarray, v: np.ndarray, w: np.ndarray, s_f, s_m) -> np.ndarray:
    """The AF law of primitives.py's docstring: force to the cylinder axis, torque on log(R_af R_poi^T)."""
    r = T[:3, 3] - af.T_world_af[:3, 3]
    d = np.linalg.norm(r)
    z = af.T_world_af[:3, 2]
    q = r - (r @ z) * z
    wrench = np.zeros(6)
    x = np.linalg.norm(q) - af.td_af
    if x > 0.0:
        n = -q / np.linalg.norm(q)
        wrench[:3] = s_f(d) * _spring_force(x, v @ n, af.stiffness, af.damping, af.damping_ramp) * n
    u = pin.log3(af.T_world_af[:3, :3] @ T[:3, :3].T)
    theta = np.linalg.norm(u)
    if theta - af.rd_af > 0.0:
        k = u / theta
        spring = _spring_force(theta - af.rd_af, w @ k, af.rotational_stiffness, af.rotational_damping, af.rotational_damping_ramp)
        wrench[3:] = s_m(d) * spring * k
    return wrench


def _push_reference(
    depth: float, n: np.ndarray, v: np.ndarray, stiffness: float, damping: float, ramp: float, max_depth: float
) -> np.ndarray:
    fn = _spring_force(min(depth, max_depth), v @ n, stiffness, damping, ramp)
    return max(fn, 0.0) * n


def _box_reference(rf: RepulsiveParams, p: np.ndarray, v: np.ndarray) -> np.ndarray:
    local = rf.T_world_rf[:3, :3].T @ (p - rf.T_world_rf[:3, 3])
    gaps = 0.5 * np.array(rf.dim_rf) - np.abs(local)
    if (gaps <= 0.0).any():
        return np.zeros(3)
    axis = int(np.argmin(gaps))
    n = math.copysign(1.0, local[axis]) * rf.T_world_rf[:3, axis]
    return _push_reference(gaps[axis], n, v, rf.stiffness, rf.damping, rf.damping_ramp, rf.pd_rf)


def _closest_parameter(curve: SineCurve, p: np.ndarray) -> float:
    grid = np.linspace(0.0, 1.0, 20001)
    k = int(np.argmin(((curve.points(grid) - p) ** 2).sum(axis=1)))
    bounds = (grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)])
    result = minimize_scalar(
        lambda s: float(((curve.points(np.array([s]))[0] - p) ** 2).sum()), bounds=bounds, method="bounded", options={"xatol": 1e-14}
    )
    return float(result.x)


def _path_reference(pf: PathParams, T_world_poi: np.ndarray, v: np.ndarray) -> np.ndarray:
    p, w = T_world_poi[:3, 3], T_world_poi[:3, 2]
    curve = pf.curve
    assert isinstance(curve, SineCurve)
    s = _closest_parameter(curve, p)
    c = curve.points(np.array([s]))[0]
    tangent = np.array(
        [curve.x_end - curve.x_start, curve.amplitude * 2.0 * math.pi * curve.periods * math.cos(2.0 * math.pi * curve.periods * s), 0.0]
    )
    tangent /= np.linalg.norm(tangent)
    r = p - c
    q = r - (r @ tangent) * tangent
    x = np.linalg.norm(q) - pf.td_af
    if x <= 0.0:
        return np.zeros(3)
    n = -q / np.linalg.norm(q)
    h = pf.s_f.half_distance  # type: ignore[union-attr]
    f = 1.0 / (1.0 + (np.linalg.norm(r) / h) ** 2) * _spring_force(x, v @ n, pf.stiffness, pf.damping, pf.damping_ramp) * n
    return (np.eye(3) - (1.0 - pf.axial_scale) * np.outer(w, w)) @ f


def _joint_torques(robot: RobotTwin, frame: str, wrench: np.ndarray, point: np.ndarray) -> np.ndarray:
    """J_frame^T [f; m about the frame origin] through Pinocchio's frame Jacobian (LOCAL_WORLD_ALIGNED)."""
    model, data = robot.model, robot.data
    frame_id = robot.frame_id(frame)
    pin.updateFramePlacement(model, data, frame_id)
    J = pin.getFrameJacobian(model, data, frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:, robot._active]
    m_origin = wrench[3:] + np.cross(point - data.oMf[frame_id].translation, wrench[:3])
    return J.T @ np.concatenate([wrench[:3], m_origin])


def test_one_tick_of_every_fixture_kind_matches_the_laws_written_out_in_numpy(robot: RobotTwin, scene: Scene) -> None:
    T_start = scene.start.T_world_tcp
    robot.step(T_start, 0.17)
    poses_a = {name: robot.frame_pose(name) for name in ("tcp", "wrist", "shaft_base")}
    T_next = T_start.copy()
    T_next[:3, 3] += (0.0004, -0.0003, 0.0002)
    T_next[:3, :3] = pin.exp3(np.array([0.0, 0.002, 0.001])) @ T_start[:3, :3]
    robot.step(T_next, 0.17)
    poses_b = {name: robot.frame_pose(name) for name in ("tcp", "wrist", "shaft_base")}
    p_tcp, p_wrist = poses_b["tcp"][:3, 3], poses_b["wrist"][:3, 3]

    table = TableScale(distances=(0.0, 0.01, 0.03), scales=(1.0, 0.6, 0.1))
    af_wrist = AttractiveParams(
        T_world_af=homogeneous(pin.exp3(np.array([0.3, -0.2, 0.1])) @ poses_b["wrist"][:3, :3], p_wrist + (0.006, -0.004, 0.01)),
        td_af=0.002,
        rd_af=0.1,
        stiffness=400.0,
        damping=8.0,
        rotational_stiffness=0.5,
        rotational_damping=0.05,
        s_f=table,
        s_m=LorentzianScale(half_distance=0.02),
        poi="wrist",
    )
    af_tcp = AttractiveParams(
        T_world_af=homogeneous(poses_b["tcp"][:3, :3], p_tcp + (-0.003, 0.002, 0.0)), td_af=0.001, rd_af=0.3, stiffness=300.0
    )
    shaft = CapsulePoi(frame="shaft_base", length=0.4, radius=0.005)
    rf = RepulsiveParams(
        T_world_rf=homogeneous(pin.exp3(np.array([0.0, 0.0, 0.3])), (p_wrist[0], p_wrist[1], p_wrist[2] - 0.03)),
        dim_rf=(0.1, 0.1, 0.066),
        pd_rf=0.004,
        stiffness=1000.0,
        damping=5.0,
        pois=("tcp", "wrist", shaft),
    )
    curve = dataclasses.replace(SineCurve.from_scene(scene.path), z=scene.path.z - 0.006)  # below the TCP: a pull along the jaws
    pf = PathParams(curve=curve, td_af=0.0005, stiffness=300.0, damping=4.0, axial_scale=0.3)
    wall = GripperWallParams(angle=0.165, force=1.5, width=0.02)
    workspace = WorkspaceLimitParams(normal=(0.0, 0.0, 1.0), offset=p_tcp[2] + 0.002, pois=("tcp", "wrist"), stiffness=2000.0, damping=5.0)

    R_device_world = pin.exp3(np.array([0.2, -0.5, 1.0]))
    config = PipelineConfig(
        fade_time_constant=1e-9, passivity=PassivitySettings(enabled=False), R_device_world=R_device_world, force_scale=0.5
    )
    pipeline = FixturePipeline(robot, workspace, config)
    pipeline.set_fixtures([af_wrist, af_tcp, rf, pf, wall])
    device = DeviceSample(position=np.zeros(3), rotation=np.eye(3), gripper_angle=0.17)
    pipeline.tick(poses_a, 0.17, device)
    out = pipeline.tick(poses_b, 0.17, device)

    v = {name: (poses_b[name][:3, 3] - poses_a[name][:3, 3]) / DT for name in poses_b}
    w_wrist = pin.log3(poses_b["wrist"][:3, :3] @ poses_a["wrist"][:3, :3].T) / DT
    applied = []  # (frame, wrench [f; m] about point, point), world
    applied.append(
        (
            "wrist",
            _af_reference(
                af_wrist, poses_b["wrist"], v["wrist"], w_wrist, lambda d: np.interp(d, table.distances, table.scales), af_wrist.s_m
            ),
            p_wrist,
        )
    )
    applied.append(("tcp", _af_reference(af_tcp, poses_b["tcp"], v["tcp"], np.zeros(3), af_tcp.s_f, lambda d: 0.0), p_tcp))
    for name in ("tcp", "wrist"):
        applied.append((name, np.concatenate([_box_reference(rf, poses_b[name][:3, 3], v[name]), np.zeros(3)]), poses_b[name][:3, 3]))
    contact = CapsuleBoxProbe(rf, (shaft,)).penetration(shaft, poses_b["shaft_base"])
    assert contact is not None, "the scene must put the shaft into the box"
    depth, normal, point = contact
    x = np.array(point)
    Ta, Tb = poses_a["shaft_base"], poses_b["shaft_base"]
    x_before = Ta[:3, :3] @ Tb[:3, :3].T @ (x - Tb[:3, 3]) + Ta[:3, 3]  # where the body point was a tick ago
    f_shaft = _push_reference(depth, np.array(normal), (x - x_before) / DT, rf.stiffness, rf.damping, rf.damping_ramp, rf.pd_rf)
    applied.append(("shaft_base", np.concatenate([f_shaft, np.zeros(3)]), x))
    f_path = _path_reference(pf, poses_b["tcp"], v["tcp"])
    assert abs(f_path @ poses_b["tcp"][:3, 2]) > 0.01  # the path pulls partly along the jaws, where axial_scale acts
    applied.append(("tcp", np.concatenate([f_path, np.zeros(3)]), p_tcp))
    f_floor = _push_reference(workspace.offset - p_tcp[2], np.array([0.0, 0.0, 1.0]), v["tcp"], 2000.0, 5.0, 0.001, math.inf)
    applied.append(("tcp", np.concatenate([f_floor, np.zeros(3)]), p_tcp))
    assert np.linalg.norm(f_floor) > 1.0 and np.linalg.norm(f_shaft) > 1.0 and np.linalg.norm(applied[0][1][3:]) > 1e-3

    expected = np.zeros(6)
    tau = np.zeros(9)
    mapped = 0
    for frame, wrench, where in applied:
        if not wrench.any():
            continue
        if frame == "tcp":
            expected += np.concatenate([wrench[:3], wrench[3:] + np.cross(where - p_tcp, wrench[:3])])
        else:
            tau += _joint_torques(robot, frame, wrench, where)
            mapped += 1
    J_a = robot.augmented_jacobian()
    expected += np.linalg.solve(J_a @ J_a.T, J_a @ tau)[:6]
    gripper = 1.5 * math.sin(math.pi * (0.17 - 0.165) / 0.02)

    assert out.valid and out.mapped_wrenches == mapped == 3
    np.testing.assert_allclose(out.wrench_tcp, expected, rtol=1e-7, atol=1e-6)  # w: finite rotation vs its skew part, ~1e-7
    assert out.gripper_force == pytest.approx(gripper, rel=1e-12)
    f_device, m_device = 0.5 * R_device_world @ expected[:3], R_device_world @ expected[3:]
    f_device *= min(1.0, 12.0 / np.linalg.norm(f_device))
    m_device *= min(1.0, 0.2 / np.linalg.norm(m_device))
    np.testing.assert_allclose(out.wrench_device, np.concatenate([f_device, m_device]), rtol=1e-7, atol=1e-6)
    assert out.gripper_force_device == pytest.approx(gripper, rel=1e-12)


def test_tables_and_fixture_sets_beyond_the_kernels_capacity_are_refused(robot: RobotTwin, scene: Scene) -> None:
    n = MAX_TABLE + 1
    with pytest.raises(FixtureCapacityError, match=rf"TableScale samples: {n} is more than the fixture kernel holds \({MAX_TABLE}"):
        TableScale(distances=tuple(0.001 * k for k in range(n)), scales=(0.5,) * n)
    pipeline = FixturePipeline(robot, busiest_state(scene, robot)[1])
    many = [AttractiveParams(T_world_af=scene.start.T_world_tcp, td_af=0.001, rd_af=0.1) for _ in range(MAX_ATTRACTIVE + 1)]
    with pytest.raises(FixtureCapacityError, match=f"attractive fixtures: {MAX_ATTRACTIVE + 1}"):
        pipeline.set_fixtures(many)


def test_tick_reads_the_poses_from_the_mapper_when_given_none(scene: Scene) -> None:
    robot = RobotTwin(scene)
    fixtures, workspace = busiest_state(scene, robot)
    with_frames, without = FixturePipeline(robot, workspace), FixturePipeline(robot, workspace)
    for pipeline in (with_frames, without):
        pipeline.set_fixtures(fixtures)
    T0 = scene.start.T_world_tcp
    for k in range(200):
        T = T0.copy()
        T[:3, 3] += (0.004 * math.cos(0.01 * k) - 0.004, 0.004 * math.sin(0.01 * k), 0.0)
        state = robot.step(T, 0.17 + 0.03 * math.sin(0.02 * k))
        device = DeviceSample(position=state.T_world_tcp[:3, 3], rotation=state.T_world_tcp[:3, :3], gripper_angle=state.gripper_angle)
        a = with_frames.tick({name: robot.frame_pose(name) for name in with_frames.required_frames}, state.gripper_angle, device)
        b = without.tick(None, state.gripper_angle, device)
        assert a.mapped_wrenches > 0
        for x, y in zip(a, b, strict=True):
            np.testing.assert_allclose(x, y, rtol=0.0, atol=1e-4)  # fcl's EPA: ~10 um, see test_fixtures_pipeline
