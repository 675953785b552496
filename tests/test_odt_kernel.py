"""The ODT's compiled tick arithmetic agrees with the same maths in NumPy, on random poses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twinscope.twin.odt_kernel import clevis_twist, command_pose, hold_slip, tcp_offset
from twinscope.twin.scene import homogeneous
from twinscope.twin.transforms import matrix_from_quat_wxyz, quat_wxyz_from_matrix


def _random_pose(rng: np.random.Generator, max_angle: float = math.pi) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = rng.uniform(0.0, max_angle)
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    R = np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * K @ K
    return homogeneous(R, rng.uniform(-0.5, 0.5, 3))


def _xyzw(wxyz: tuple[float, ...]) -> tuple[float, ...]:
    return (*wxyz[1:], wxyz[0])


def test_command_pose_is_the_product_and_its_quaternion() -> None:
    rng = np.random.default_rng(0)
    for _ in range(200):
        T_world_tcp, T_tcp_clevis = _random_pose(rng), _random_pose(rng)
        T = np.empty((4, 4))
        finite, position, xyzw = command_pose(T_world_tcp, T_tcp_clevis, T)
        expected = T_world_tcp @ T_tcp_clevis
        assert finite
        assert pytest.approx(expected, abs=1e-15) == T
        assert position == tuple(T[:3, 3].tolist())
        assert xyzw == _xyzw(quat_wxyz_from_matrix(T[:3, :3]))  # the same operations: bit for bit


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
            angle = float(np.linalg.norm(w))
            if angle < 1e-12:
                assert max_angle < 1e-6
                continue
            K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]]) / angle
            R = np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * K @ K
            assert R @ T0[:3, :3] == pytest.approx(T1[:3, :3], abs=1e-9)


def test_tcp_offset_is_the_distance_and_angle_between_the_tcps() -> None:
    rng = np.random.default_rng(2)
    T_clevis_tcp = homogeneous(np.eye(3), (0.0, 0.0, 0.021))
    for _ in range(100):
        T_world_clevis = _random_pose(rng)
        T_world_tcp = T_world_clevis @ T_clevis_tcp @ _random_pose(rng, 0.3)
        T_world_tcp[:3, 3] += rng.uniform(-1e-3, 1e-3, 3)
        xyzw = _xyzw(quat_wxyz_from_matrix(T_world_clevis[:3, :3]))
        distance, angle = tcp_offset(tuple(T_world_clevis[:3, 3].tolist()), xyzw, T_world_tcp, T_clevis_tcp)
        T_physics = T_world_clevis @ T_clevis_tcp
        assert distance == pytest.approx(float(np.linalg.norm(T_physics[:3, 3] - T_world_tcp[:3, 3])), abs=1e-12)
        cosine = 0.5 * (np.trace(T_physics[:3, :3].T @ T_world_tcp[:3, :3]) - 1.0)
        assert angle == pytest.approx(math.acos(min(1.0, max(-1.0, cosine))), abs=1e-7)


def test_hold_slip_is_the_ring_s_distance_and_turn_from_where_the_hold_keeps_it() -> None:
    rng = np.random.default_rng(3)
    for _ in range(100):
        T_world_clevis, T_clevis_ring, T_offset = _random_pose(rng), _random_pose(rng), _random_pose(rng, 0.2)
        T_offset[:3, 3] *= 1e-2
        T_world_ring = T_world_clevis @ T_clevis_ring @ T_offset
        q_world_ring = quat_wxyz_from_matrix(T_world_ring[:3, :3])
        slip, turn = hold_slip(
            T_world_clevis, T_clevis_ring[:3, 3].copy(), quat_wxyz_from_matrix(T_clevis_ring[:3, :3]),
            _xyzw(quat_wxyz_from_matrix(T_world_clevis[:3, :3])), tuple(T_world_ring[:3, 3].tolist()), _xyzw(q_world_ring),
        )  # fmt: skip
        expected = T_world_clevis @ T_clevis_ring
        assert slip == pytest.approx(float(np.linalg.norm(T_world_ring[:3, 3] - expected[:3, 3])), abs=1e-12)
        R = expected[:3, :3].T @ matrix_from_quat_wxyz(q_world_ring)
        assert turn == pytest.approx(math.acos(min(1.0, max(-1.0, 0.5 * (np.trace(R) - 1.0)))), abs=1e-7)
