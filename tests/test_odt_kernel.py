"""The ODT's compiled tick arithmetic against NumPy and SciPy on random poses, and the PyBullet boundary's quaternions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from twinscope.twin.odt import _from_bullet, _to_bullet
from twinscope.twin.odt_kernel import carried_pose, clevis_twist, command_pose, hold_slip, tcp_offset
from twinscope.twin.scene import homogeneous, rpy_to_matrix


def _random_pose(rng: np.random.Generator, max_angle: float = math.pi) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = rng.uniform(0.0, max_angle)
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    R = np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * K @ K
    return homogeneous(R, rng.uniform(-0.5, 0.5, 3))


def _scipy_xyzw(R: np.ndarray) -> np.ndarray:
    """SciPy's quaternion (x, y, z, w) of R, the sign chosen with w >= 0 (as the project's)."""
    q = Rotation.from_matrix(R).as_quat()
    return -q if q[3] < 0.0 else q


def test_command_pose_is_the_product_and_its_quaternion() -> None:
    rng = np.random.default_rng(0)
    for _ in range(200):
        T_world_tcp, T_tcp_clevis = _random_pose(rng), _random_pose(rng)
        T = np.empty((4, 4))
        finite, position, xyzw = command_pose(T_world_tcp, T_tcp_clevis, T)
        expected = T_world_tcp @ T_tcp_clevis
        assert finite
        assert pytest.approx(expected, abs=1e-15) == T
        assert position == pytest.approx(expected[:3, 3], abs=1e-15)
        np.testing.assert_allclose(xyzw, _scipy_xyzw(expected[:3, :3]), atol=1e-12)


def test_a_half_turn_about_x_is_the_quaternion_x() -> None:
    """By hand: R = diag(1, -1, -1) is a half turn about x, quaternion (x, y, z, w) = (1, 0, 0, 0)."""
    T_tcp_clevis = homogeneous(np.diag([1.0, -1.0, -1.0]), (0.0, 0.0, 0.0))
    finite, _, xyzw = command_pose(np.eye(4), T_tcp_clevis, np.empty((4, 4)))
    assert finite and xyzw == pytest.approx((1.0, 0.0, 0.0, 0.0), abs=1e-15)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_command_pose_flags_a_non_finite_command(bad: float) -> None:
    T = np.eye(4)
    T[1, 2] = bad
    assert command_pose(T, np.eye(4), np.empty((4, 4)))[0] is False


def test_clevis_twist_reaches_the_next_pose_in_one_step() -> None:
    rng = np.random.default_rng(1)
    inv_dt = 1000.0
    for max_angle in (1e-9, 1e-3, 0.5, 3.0):
        for _ in range(50):
            T0 = _random_pose(rng)
            T1 = _random_pose(rng, max_angle) @ T0
            T1[:3, 3] = T0[:3, 3] + rng.uniform(-1e-3, 1e-3, 3)
            velocity, spin = clevis_twist(T0, T1, inv_dt, 0.25)
            assert velocity == pytest.approx((T1[:3, 3] - T0[:3, 3]) * inv_dt + [0.0, 0.0, 0.25], abs=1e-12)
            # the rotation vector spin / inv_dt turns T0 into T1
            w = np.asarray(spin) / inv_dt
            np.testing.assert_allclose(Rotation.from_rotvec(w).as_matrix() @ T0[:3, :3], T1[:3, :3], atol=1e-9)


def test_tcp_offset_is_the_distance_and_angle_between_the_tcps() -> None:
    rng = np.random.default_rng(2)
    T_clevis_tcp = homogeneous(np.eye(3), (0.0, 0.0, 0.021))
    for _ in range(100):
        T_world_clevis = _random_pose(rng)
        T_world_tcp = T_world_clevis @ T_clevis_tcp @ _random_pose(rng, 0.3)
        T_world_tcp[:3, 3] += rng.uniform(-1e-3, 1e-3, 3)
        xyzw = tuple(_scipy_xyzw(T_world_clevis[:3, :3]).tolist())
        distance, angle = tcp_offset(tuple(T_world_clevis[:3, 3].tolist()), xyzw, T_world_tcp, T_clevis_tcp)
        T_physics = T_world_clevis @ T_clevis_tcp
        assert distance == pytest.approx(float(np.linalg.norm(T_physics[:3, 3] - T_world_tcp[:3, 3])), abs=1e-12)
        expected = Rotation.from_matrix(T_physics[:3, :3].T @ T_world_tcp[:3, :3]).magnitude()
        assert angle == pytest.approx(expected, abs=1e-7)


def test_hold_slip_is_the_ring_s_distance_and_turn_from_where_the_hold_keeps_it() -> None:
    rng = np.random.default_rng(3)
    for _ in range(100):
        T_world_clevis, T_clevis_ring, T_offset = _random_pose(rng), _random_pose(rng), _random_pose(rng, 0.2)
        T_offset[:3, 3] *= 1e-2
        T_world_ring = T_world_clevis @ T_clevis_ring @ T_offset
        xyzw = tuple(_scipy_xyzw(T_world_ring[:3, :3]).tolist())
        slip, turn = hold_slip(T_world_clevis, T_clevis_ring, tuple(T_world_ring[:3, 3].tolist()), xyzw)
        expected = T_world_clevis @ T_clevis_ring
        assert slip == pytest.approx(float(np.linalg.norm(T_world_ring[:3, 3] - expected[:3, 3])), abs=1e-12)
        assert turn == pytest.approx(Rotation.from_matrix(T_offset[:3, :3]).magnitude(), abs=1e-7)


angles = st.floats(min_value=-math.pi, max_value=math.pi, allow_nan=False)


@settings(deadline=None)  # the first example may compile the kernels
@given(st.tuples(angles, angles, angles), st.tuples(*(st.floats(-1.0, 1.0) for _ in range(3))))
def test_pybullet_boundary_round_trip(rpy: tuple[float, float, float], position: tuple[float, float, float]) -> None:
    T = homogeneous(rpy_to_matrix(rpy), position)
    bullet_position, xyzw = _to_bullet(T)
    assert bullet_position == pytest.approx(position, abs=0.0)
    assert xyzw[3] >= 0.0
    if xyzw[3] > 1e-9:  # at w = 0 both signs are the rotation
        np.testing.assert_allclose(xyzw, _scipy_xyzw(T[:3, :3]), atol=1e-12)  # PyBullet's order, as SciPy's
    assert _from_bullet(tuple(bullet_position), xyzw) == pytest.approx(T, abs=1e-12)
    scaled = tuple(3.0 * v for v in xyzw)  # normalised first
    assert _from_bullet(tuple(bullet_position), scaled) == pytest.approx(T, abs=1e-12)


def test_a_carried_pose_keeps_the_ring_where_it_was_in_the_clevis() -> None:
    """T_world_clevis_new inv(T_world_clevis) T_world_ring, against NumPy's inverse and SciPy's quaternion."""
    rng = np.random.default_rng(5)
    for _ in range(200):
        T_old, T_new, T_ring = _random_pose(rng), _random_pose(rng), _random_pose(rng)
        (p_old, q_old), (p_ring, q_ring) = _to_bullet(T_old), _to_bullet(T_ring)
        position, xyzw = carried_pose(T_new, tuple(p_old), q_old, tuple(p_ring), q_ring)  # tuples, as PyBullet returns them
        expected = T_new @ np.linalg.inv(T_old) @ T_ring
        assert position == pytest.approx(expected[:3, 3], abs=1e-12)
        np.testing.assert_allclose(xyzw, _scipy_xyzw(expected[:3, :3]), atol=1e-12)
