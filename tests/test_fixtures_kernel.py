"""The compiled fixture tick (twinscope.fixtures.kernel) against references outside it."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from twinscope.app.bench.fixtures import busiest_state
from twinscope.fixtures import DeviceSample, FixturePipeline, PathParams, PathTracker, PolynomialCurve, SineCurve, SplineCurve
from twinscope.fixtures.paths import closest_parameter_local
from twinscope.fixtures.primitives import rotation_vector
from twinscope.twin.rdt import RobotTwin
from twinscope.twin.scene import Scene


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


def test_tracker_squares_like_python() -> None:
    """The tracker's window uses Python's ** 2 (C pow), which differs from x * x in the last bit now and then."""
    sine = SineCurve(x_start=0.325, x_end=0.4, y_center=-0.381, amplitude=0.014, periods=1.0, z=0.205)
    tracker = PathTracker(PathParams(curve=sine, td_af=0.001))
    rng = np.random.default_rng(3)
    p = np.array(sine.evaluate(0.1)[0])
    s = tracker.update(tuple(p))
    for _ in range(300):
        q = p + rng.normal(0.0, 2e-4, 3)
        px, py, pz = q.tolist()
        ox, oy, oz = p.tolist()
        moved = math.sqrt((px - ox) ** 2 + (py - oy) ** 2 + (pz - oz) ** 2)
        _, (dx, dy, dz), _ = sine.evaluate(s)
        ds = (2.0 * moved + 1e-4) / math.sqrt(dx * dx + dy * dy + dz * dz)
        expected = closest_parameter_local(sine, (px, py, pz), s, max(0.0, s - ds), min(1.0, s + ds))
        s = tracker.update((px, py, pz))
        assert s == expected
        p = q


def test_rotation_vector_near_pi_matches_pinocchio_closely() -> None:
    rng = np.random.default_rng(5)
    for delta in (1e-3, 1e-4, 1e-6, 1e-8):
        for _ in range(20):
            k = rng.normal(size=3)
            k /= np.linalg.norm(k)
            R = pin.exp3((math.pi - delta) * k)
            np.testing.assert_allclose(rotation_vector(R.tolist()), pin.log3(R), atol=1e-9)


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
