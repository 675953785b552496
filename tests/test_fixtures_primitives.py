"""The fixture laws against their analytic values: dead zones, spring law, s_f(d), penetration, detent."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from twinscope.fixtures import (
    AttractiveParams,
    CapsuleBoxProbe,
    CapsulePoi,
    ConstantScale,
    GripperWallParams,
    LorentzianScale,
    PathParams,
    RepulsiveParams,
    SineCurve,
    TableScale,
    WorkspaceLimitParams,
    attractive_wrench,
    closest_parameter_global,
    gripper_wall_force,
    path_force,
    repulsive_point_force,
    workspace_force,
)
from twinscope.twin.scene import homogeneous


def _random_pose(rng: np.random.Generator, spread: float = 0.1) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = pin.exp3(rng.normal(size=3))
    T[:3, 3] = rng.uniform(-spread, spread, size=3)
    return T


def _unit_perpendicular(rng: np.random.Generator, axis: np.ndarray) -> np.ndarray:
    u = np.cross(axis, rng.normal(size=3))
    return u / np.linalg.norm(u)


def _poi(T_world_af: np.ndarray, along: float, radial: np.ndarray, R_poi: np.ndarray | None = None) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = T_world_af[:3, :3] if R_poi is None else R_poi
    T[:3, 3] = T_world_af[:3, 3] + along * T_world_af[:3, 2] + radial
    return T


# ------------------------------------------------------------------------------- attractive
def test_af_is_exactly_zero_inside_both_dead_zones() -> None:
    rng = np.random.default_rng(1)
    for _ in range(200):
        af = AttractiveParams(T_world_af=_random_pose(rng), td_af=rng.uniform(0.001, 0.02), rd_af=rng.uniform(0.05, 0.5))
        z = af.T_world_af[:3, 2]
        rho = rng.uniform(0.0, 0.999) * af.td_af
        R_poi = pin.exp3(rng.uniform(0.0, 0.999) * af.rd_af * _unit_perpendicular(rng, rng.normal(size=3))) @ af.T_world_af[:3, :3]
        T = _poi(af.T_world_af, rng.uniform(-0.1, 0.1), rho * _unit_perpendicular(rng, z), R_poi)
        twist = rng.normal(size=6)  # any velocity: the damper acts only on an extension
        assert np.array_equal(attractive_wrench(T, twist, af), np.zeros(6))


def test_af_force_points_to_the_axis_with_the_spring_law_scaled_by_s_f() -> None:
    rng = np.random.default_rng(2)
    for scale in (LorentzianScale(half_distance=0.01), TableScale(distances=(0.0, 0.02, 0.05), scales=(1.0, 0.4, 0.1))):
        for _ in range(100):
            af = AttractiveParams(
                T_world_af=_random_pose(rng), td_af=rng.uniform(0.0, 0.01), rd_af=math.pi, stiffness=rng.uniform(100, 4000), s_f=scale
            )
            z = af.T_world_af[:3, 2]
            u = _unit_perpendicular(rng, z)
            rho = af.td_af + rng.uniform(1e-4, 0.05)
            along = rng.uniform(-0.05, 0.05)
            T = _poi(af.T_world_af, along, rho * u)
            w = attractive_wrench(T, np.zeros(6), af)
            d = math.hypot(rho, along)
            expected = scale(d) * af.stiffness * (rho - af.td_af)
            assert np.linalg.norm(w[:3]) == pytest.approx(expected, rel=1e-9)
            assert w[:3] / np.linalg.norm(w[:3]) @ -u == pytest.approx(1.0, abs=1e-12)  # toward the axis
            assert w[:3] @ z == pytest.approx(0.0, abs=1e-9)  # the proxy is free along z
            assert np.array_equal(w[3:], np.zeros(3))  # rd_af = pi: no torque


def test_af_damping_fades_in_with_the_extension_so_it_does_not_jump() -> None:
    af = AttractiveParams(
        T_world_af=np.eye(4), td_af=0.005, rd_af=math.pi, stiffness=500.0, damping=10.0, damping_ramp=0.001, s_f=ConstantScale(value=1.0)
    )
    outward = np.array([0.2, 0.0, 0.0, 0.0, 0.0, 0.0])  # leaving the dead zone at 0.2 m/s along +x
    for x in (1e-7, 2e-4, 5e-4, 1e-3, 3e-3):
        f = attractive_wrench(_poi(af.T_world_af, 0.0, np.array([0.005 + x, 0.0, 0.0])), outward, af)[0]
        g = min(x / 0.001, 1.0)
        assert f == pytest.approx(-(500.0 * x + 10.0 * g * 0.2), rel=1e-9)
    just_out = attractive_wrench(_poi(af.T_world_af, 0.0, np.array([0.005 + 1e-7, 0.0, 0.0])), outward, af)
    assert np.linalg.norm(just_out) < 1e-3  # no damping step at the boundary (a plain damper would give 2 N)


def test_af_torque_turns_the_poi_back_beyond_the_rotational_dead_zone() -> None:
    rng = np.random.default_rng(3)
    for _ in range(100):
        af = AttractiveParams(
            T_world_af=_random_pose(rng),
            td_af=0.01,
            rd_af=rng.uniform(0.0, 0.5),
            rotational_stiffness=0.8,
            s_m=LorentzianScale(half_distance=0.02),
        )
        k = _unit_perpendicular(rng, rng.normal(size=3))
        theta = af.rd_af + rng.uniform(0.01, 1.0)
        R_poi = pin.exp3(-theta * k) @ af.T_world_af[:3, :3]  # the AF is theta about k away from the POI
        offset = rng.uniform(-0.05, 0.05)
        T = _poi(af.T_world_af, offset, np.zeros(3), R_poi)
        w = attractive_wrench(T, np.zeros(6), af)
        expected = af.s_m(abs(offset)) * 0.8 * (theta - af.rd_af) * k
        np.testing.assert_allclose(w[3:], expected, atol=1e-9)
        np.testing.assert_array_equal(w[:3], np.zeros(3))


def test_default_scale_is_gentle_far_and_full_near() -> None:
    s = LorentzianScale(half_distance=0.01)
    assert s(0.0) == 1.0 and s(0.01) == pytest.approx(0.5)
    d = np.linspace(0.0, 0.5, 2001)
    values = np.array([s(x) for x in d])
    assert np.all(np.diff(values) < 0.0)
    force = 4000.0 * d * values  # the largest spring law it scales: K d s(d) <= K h / 2
    assert force.max() <= 4000.0 * 0.01 / 2 + 1e-9
    far = d > 0.01
    assert np.all(np.diff(force[far]) < 0.0)  # beyond h, the pull grows as the POI approaches


def test_table_scale_interpolates_and_holds_its_ends() -> None:
    s = TableScale(distances=(0.01, 0.03), scales=(1.0, 0.2))
    assert s(0.0) == 1.0 and s(0.02) == pytest.approx(0.6) and s(1.0) == 0.2


def test_disabled_fixtures_give_nothing() -> None:
    af = AttractiveParams(T_world_af=np.eye(4), td_af=0.0, rd_af=0.0, enabled=False)
    T = np.eye(4)
    T[:3, 3] = (0.1, 0.0, 0.0)
    assert np.array_equal(attractive_wrench(T, np.zeros(6), af), np.zeros(6))


# -------------------------------------------------------------------------------- repulsive
def _box(rng: np.random.Generator, **overrides: object) -> RepulsiveParams:
    return RepulsiveParams(
        **{
            "T_world_rf": _random_pose(rng),
            "dim_rf": tuple(rng.uniform(0.03, 0.1, size=3)),
            "pd_rf": 0.004,
            "stiffness": 1500.0,
            **overrides,
        }
    )


def test_rf_force_is_zero_outside_the_box() -> None:
    rng = np.random.default_rng(5)
    rf = _box(rng)
    half = np.array(rf.dim_rf) / 2
    outside = 0
    for _ in range(2000):
        local = rng.uniform(-1.5, 1.5, size=3) * half
        if np.all(np.abs(local) < half):
            continue
        outside += 1
        p = rf.T_world_rf[:3, :3] @ local + rf.T_world_rf[:3, 3]
        assert np.array_equal(repulsive_point_force(p, rng.normal(size=3), rf), np.zeros(3))
    assert outside > 1000


def test_rf_force_grows_with_penetration_up_to_pd_rf_along_the_nearest_face() -> None:
    rng = np.random.default_rng(6)
    for _ in range(50):
        rf = _box(rng)
        half = np.array(rf.dim_rf) / 2
        axis = int(rng.integers(3))
        side = float(rng.choice([-1.0, 1.0]))
        n_world = side * rf.T_world_rf[:3, axis]
        depths = np.linspace(1e-5, 0.008, 200)  # up to twice pd_rf, always the nearest face
        magnitudes = []
        for depth in depths:
            local = rng.uniform(-0.3, 0.3, size=3) * half
            local[axis] = side * (half[axis] - depth)
            p = rf.T_world_rf[:3, :3] @ local + rf.T_world_rf[:3, 3]
            f = repulsive_point_force(p, np.zeros(3), rf)
            np.testing.assert_allclose(f, 1500.0 * min(depth, rf.pd_rf) * n_world, atol=1e-9)
            magnitudes.append(np.linalg.norm(f))
        assert np.all(np.diff(magnitudes) >= -1e-12)
        assert magnitudes[-1] == pytest.approx(1500.0 * rf.pd_rf)


def test_rf_only_pushes_even_when_leaving_fast() -> None:
    rf = RepulsiveParams(T_world_rf=np.eye(4), dim_rf=(0.1, 0.1, 0.1), pd_rf=0.004, stiffness=1000.0, damping=20.0)
    p = np.array([0.0, 0.0, 0.05 - 0.001])  # 1 mm below the top face
    assert repulsive_point_force(p, np.array([0.0, 0.0, 0.5]), rf)[2] == 0.0  # leaving at 0.5 m/s: no pull
    assert repulsive_point_force(p, np.array([0.0, 0.0, -0.5]), rf)[2] == pytest.approx(1.0 + 20.0 * 1.0 * 0.5)


def test_capsule_penetration_by_fcl_matches_the_geometry() -> None:
    rng = np.random.default_rng(7)
    for _ in range(30):
        T_rf = np.eye(4)
        T_rf[:3, :3] = pin.exp3(np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)]))  # a yawed box, top face up
        T_rf[:3, 3] = (0.36, -0.38, 0.175)
        rf = RepulsiveParams(T_world_rf=T_rf, dim_rf=(0.16, 0.12, 0.02), pd_rf=0.005)
        shaft = CapsulePoi(frame="shaft_base", length=0.4, radius=0.005)
        probe = CapsuleBoxProbe(rf, (shaft,))
        tilt = pin.exp3(rng.uniform(-0.6, 0.6) * _unit_perpendicular(rng, np.array([0.0, 0.0, 1.0])))
        R = tilt @ np.diag([1.0, -1.0, -1.0])  # shaft +z pointing down into the box
        depth = rng.uniform(1e-4, 0.004)
        tip = np.array([0.36, -0.38, 0.185 + 0.005 - depth]) + np.append(rng.uniform(-0.02, 0.02, 2), 0.0)
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = tip - 0.4 * R[:, 2]  # the frame sits at the far end of the segment
        found_depth, normal, point = probe.penetration(shaft, T)
        assert found_depth == pytest.approx(depth, abs=1e-6)
        np.testing.assert_allclose(normal, (0.0, 0.0, 1.0), atol=1e-4)
        np.testing.assert_allclose(point, tip - (0.0, 0.0, 0.005), atol=1e-4)  # EPA's witness point: tens of um
        T[2, 3] += 2 * depth  # lifted clear
        assert probe.penetration(shaft, T) is None


def test_a_probe_answers_every_query_as_a_fresh_one_would() -> None:
    """The probe reuses its fcl objects: contacts, misses and deeper or shallower contacts in any order."""
    rf = RepulsiveParams(T_world_rf=homogeneous(np.eye(3), (0.36, -0.38, 0.175)), dim_rf=(0.16, 0.12, 0.02), pd_rf=0.005)
    shaft = CapsulePoi(frame="shaft_base", length=0.4, radius=0.005)
    probe = CapsuleBoxProbe(rf, (shaft,))
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # shaft +z pointing down into the box
    for depth in (0.003, 0.001, -0.002, 0.004, 0.0005, -0.001, 0.002):
        T[:3, 3] = (0.36, -0.38, 0.185 + 0.005 - depth + 0.4)
        assert probe.penetration(shaft, T) == CapsuleBoxProbe(rf, (shaft,)).penetration(shaft, T)


def test_workspace_limit_pushes_back_into_the_half_space_only_below_it() -> None:
    ws = WorkspaceLimitParams(normal=(0.0, 0.0, 1.0), offset=0.165, stiffness=2000.0, damping=5.0)
    assert np.array_equal(workspace_force(np.array([0.3, -0.4, 0.1651]), np.array([0.0, 0.0, -1.0]), ws), np.zeros(3))
    f = workspace_force(np.array([0.3, -0.4, 0.163]), np.zeros(3), ws)
    np.testing.assert_allclose(f, (0.0, 0.0, 2000.0 * 0.002), atol=1e-12)


# ------------------------------------------------------------------------------------- path
def _pf_pose(rng: np.random.Generator, p: np.ndarray) -> np.ndarray:
    """A POI at p with a random orientation: its z axis (the instrument's) anywhere."""
    T = np.eye(4)
    T[:3, :3] = pin.exp3(rng.normal(size=3))
    T[:3, 3] = p
    return T


def test_pf_force_pulls_to_the_attractive_point_on_the_path() -> None:
    curve = SineCurve(x_start=0.325, x_end=0.4, y_center=-0.381, amplitude=0.014, periods=1.0, z=0.205)
    pf = PathParams(curve=curve, td_af=0.001, stiffness=300.0, s_f=LorentzianScale(half_distance=0.01))
    rng = np.random.default_rng(8)
    for _ in range(50):
        s = rng.uniform(0.05, 0.95)
        c, dc, _ = curve.evaluate(s)
        normal = _unit_perpendicular(rng, np.array(dc) / np.linalg.norm(dc))
        distance = rng.uniform(0.0015, 0.006)
        p = np.array(c) + distance * normal
        s_closest = closest_parameter_global(curve, tuple(p))
        f = path_force(_pf_pose(rng, p), np.zeros(3), s_closest, pf)
        np.testing.assert_allclose(f, -pf.s_f(distance) * 300.0 * (distance - 0.001) * normal, atol=1e-9)


def test_pf_spring_is_softer_along_the_instrument_axis_by_its_axial_scale() -> None:
    """F = K (I - (1 - a) w w^T) (|rho| - td) (-rho / |rho|): the identified law, written out."""
    curve = SineCurve(x_start=0.33, x_end=0.39, y_center=-0.381, amplitude=-0.015, periods=0.7, z=0.205)
    pf = PathParams(curve=curve, td_af=0.002, stiffness=3000.0, damping=0.0, axial_scale=0.5, s_f=ConstantScale(value=1.0))
    rng = np.random.default_rng(19)
    for _ in range(50):
        s = rng.uniform(0.05, 0.95)
        c, dc, _ = curve.evaluate(s)
        rho = rng.uniform(0.0025, 0.03) * _unit_perpendicular(rng, np.array(dc) / np.linalg.norm(dc))  # curve to POI
        T = _pf_pose(rng, np.array(c) + rho)
        w = T[:3, 2]
        distance = np.linalg.norm(rho)
        expected = 3000.0 * (np.eye(3) - 0.5 * np.outer(w, w)) @ (-(distance - 0.002) * rho / distance)
        np.testing.assert_allclose(path_force(T, np.zeros(3), s, pf), expected, atol=1e-9)
    # along the axis half the pull, across it the whole: no fall-off at 26 mm
    T = np.eye(4)
    T[:3, 3] = np.array(curve.evaluate(0.5)[0]) + (0.0, 0.0, 0.026)
    assert path_force(T, np.zeros(3), 0.5, pf) == pytest.approx((0.0, 0.0, -0.5 * 3000.0 * 0.024), abs=1e-9)
    T[:3, :3] = pin.exp3(np.array([0.5 * math.pi, 0.0, 0.0]))  # the instrument lying along y: z is across it now
    assert path_force(T, np.zeros(3), 0.5, pf) == pytest.approx((0.0, 0.0, -3000.0 * 0.024), abs=1e-9)


def test_pf_has_a_hard_dead_zone_and_pulls_radially_about_the_tangent_at_the_curve_ends() -> None:
    curve = SineCurve(x_start=0.33, x_end=0.39, y_center=-0.381, amplitude=-0.015, periods=0.7, z=0.205)
    pf = PathParams(curve=curve, td_af=0.002, stiffness=3000.0, damping=0.0, axial_scale=0.5, s_f=ConstantScale(value=1.0))
    rng = np.random.default_rng(3)
    c, dc, _ = curve.evaluate(0.3)
    for _ in range(20):  # inside the tube: nothing
        inside = rng.uniform(0.0, 0.00199) * _unit_perpendicular(rng, np.array(dc) / np.linalg.norm(dc))
        assert not path_force(_pf_pose(rng, np.array(c) + inside), rng.normal(size=3), 0.3, pf).any()
    start, tangent, _ = curve.evaluate(0.0)
    t = np.array(tangent) / np.linalg.norm(tangent)
    before = np.array(start) - 0.01 * t + (0.0, 0.0, 0.008)  # 10 mm before the start, 8 mm above it
    T = np.eye(4)
    T[:3, 3] = before
    T[:3, :3] = pin.exp3(np.array([0.5 * math.pi, 0.0, 0.0]))  # z along -y: the pull up is across the instrument
    f = path_force(T, np.zeros(3), 0.0, pf)
    radial = before - np.array(start)
    radial -= (radial @ t) * t  # the part across the end tangent: no pull back along the path
    expected = -3000.0 * (np.linalg.norm(radial) - 0.002) * radial / np.linalg.norm(radial)
    expected -= 0.5 * (expected @ T[:3, 2]) * T[:3, 2]
    np.testing.assert_allclose(f, expected, atol=1e-9)
    assert abs(f @ t) < 1e-9


# ---------------------------------------------------------------------------------- gripper
def test_gripper_wall_opposes_closing_then_gives_way_and_opposes_opening_the_same() -> None:
    wall = GripperWallParams(angle=0.17, force=1.0, width=0.02)
    assert gripper_wall_force(0.1901, wall) == 0.0 and gripper_wall_force(0.1499, wall) == 0.0
    assert gripper_wall_force(0.18, wall) == pytest.approx(1.0)  # closing toward the wall: pushed open
    assert gripper_wall_force(0.16, wall) == pytest.approx(-1.0)  # past the crest: opening is resisted
    q = np.linspace(0.14, 0.20, 60001)
    f = np.array([gripper_wall_force(x, wall) for x in q])
    assert np.max(np.abs(f)) <= 1.0 + 1e-12
    assert abs(np.trapezoid(f, q)) < 1e-9  # a potential: no net work over a close-and-open cycle
    assert gripper_wall_force(0.18, GripperWallParams(angle=0.17, force=1.0, width=0.02, enabled=False)) == 0.0
