"""twinscope.twin.spatial against independent implementations: Pinocchio's log3 / exp3, SciPy's quaternions, NumPy's products."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from twinscope.twin import spatial

finite = st.floats(-1.0, 1.0, allow_nan=False)
vectors = st.tuples(finite, finite, finite).filter(lambda v: math.hypot(*v) > 1e-9)
angles = st.one_of(
    st.floats(0.0, 1e-5),  # the small-angle series
    st.floats(1e-5, math.pi - 2e-3),
    st.floats(math.pi - 2e-3, math.pi),  # near a half turn
)


def _rotation(axis: tuple[float, float, float], angle: float) -> np.ndarray:
    a = np.array(axis) / np.linalg.norm(axis)
    return pin.exp3(a * angle)


@settings(max_examples=300, deadline=None)
@given(vectors, angles)
def test_log3_matches_pinocchio_everywhere_including_near_zero_and_half_turns(axis: tuple[float, float, float], angle: float) -> None:
    R = _rotation(axis, angle)
    ours = np.array(spatial.log3(R))
    theirs = pin.log3(R)
    if angle > math.pi - 1e-6:  # +-pi a are the same rotation
        np.testing.assert_allclose(pin.exp3(ours), R, atol=1e-9)
    else:
        np.testing.assert_allclose(ours, theirs, atol=1e-9)
    pose = np.eye(4)
    pose[:3, :3] = R
    assert spatial.log3(pose) == spatial.log3(R)  # a pose's rotation block is read


@settings(max_examples=300, deadline=None)
@given(vectors, angles)
def test_exp3_matches_pinocchio(axis: tuple[float, float, float], angle: float) -> None:
    v = np.array(axis) / np.linalg.norm(axis) * angle
    out = np.full((3, 3), np.nan)
    spatial.exp3(v[0], v[1], v[2], out)
    np.testing.assert_allclose(out, pin.exp3(v), atol=1e-12)
    np.testing.assert_allclose(spatial.rotation_from_vector(v), out, atol=0.0)


@settings(max_examples=200, deadline=None)
@given(vectors, angles)
def test_quaternions_match_scipy_and_round_trip(axis: tuple[float, float, float], angle: float) -> None:
    R = _rotation(axis, angle)
    w, x, y, z = spatial.quat_wxyz_from_matrix(R)
    sx, sy, sz, sw = Rotation.from_matrix(R).as_quat()
    if sw < 0.0:
        sx, sy, sz, sw = -sx, -sy, -sz, -sw
    assert w >= 0.0
    if w > 1e-9:  # at w = 0 both signs are valid
        np.testing.assert_allclose((w, x, y, z), (sw, sx, sy, sz), atol=1e-12)
    np.testing.assert_allclose(spatial.rotation_from_quat_wxyz((w, x, y, z)), R, atol=1e-12)
    scaled = spatial.rotation_from_quat_wxyz((3.0 * w, 3.0 * x, 3.0 * y, 3.0 * z))  # normalised first
    np.testing.assert_allclose(scaled, R, atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(vectors, angles, vectors, angles)
def test_quaternion_product_is_the_product_of_rotations(a1: tuple, t1: float, a2: tuple, t2: float) -> None:
    A, B = _rotation(a1, t1), _rotation(a2, t2)
    q = spatial.quat_multiply(spatial.quat_wxyz_from_matrix(A), spatial.quat_wxyz_from_matrix(B))
    np.testing.assert_allclose(spatial.rotation_from_quat_wxyz(q), A @ B, atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(vectors, angles, vectors, angles)
def test_rotation_angle_is_the_angle_of_the_relative_rotation(a1: tuple, t1: float, a2: tuple, t2: float) -> None:
    A, B = _rotation(a1, t1), _rotation(a2, t2)
    expected = np.linalg.norm(pin.log3(A.T @ B))
    assert spatial.rotation_angle(A, B) == np.float64(spatial.rotation_angle(B, A))
    assert abs(spatial.rotation_angle(A, B) - expected) < 1e-6


def test_products_match_numpy() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        A, B = _rotation(tuple(rng.normal(size=3)), rng.uniform(0, 3)), _rotation(tuple(rng.normal(size=3)), rng.uniform(0, 3))
        out = np.empty((3, 3))
        spatial.mul3(A, B, out)
        np.testing.assert_allclose(out, A @ B, atol=1e-14)
        spatial.mul3_bt(A, B, out)
        np.testing.assert_allclose(out, A @ B.T, atol=1e-14)
        T1, T2 = np.eye(4), np.eye(4)
        T1[:3, :3], T1[:3, 3] = A, rng.normal(size=3)
        T2[:3, :3], T2[:3, 3] = B, rng.normal(size=3)
        T = np.full((4, 4), np.nan)
        spatial.mul4(T1, T2, T)
        np.testing.assert_allclose(T, T1 @ T2, atol=1e-14)
        p = rng.normal(size=3)
        np.testing.assert_allclose(spatial.transform_point(T1, *p), (T1 @ np.append(p, 1.0))[:3], atol=1e-14)
        a, b = rng.normal(size=3), rng.normal(size=3)
        np.testing.assert_allclose(spatial.cross(*a, *b), np.cross(a, b), atol=1e-14)


def test_limit_norm_keeps_the_direction_and_says_when_it_cut() -> None:
    x, y, z, cut = spatial.limit_norm(3.0, 4.0, 0.0, 2.0)
    assert cut and math.isclose(math.hypot(x, y, z), 2.0) and math.isclose(y / x, 4.0 / 3.0)
    assert spatial.limit_norm(0.3, 0.4, 0.0, 2.0) == (0.3, 0.4, 0.0, False)
    assert spatial.clamp(5.0, 0.0, 1.0) == 1.0 and spatial.clamp(-5.0, 0.0, 1.0) == 0.0 and spatial.clamp(0.5, 0.0, 1.0) == 0.5
