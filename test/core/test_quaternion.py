"""Hamilton quaternion helpers (difftraj_ros.core.quaternion): [w, x, y, z], v_I = q ⊗ v_B ⊗ q*."""

import numpy as np
import pytest

from difftraj_ros.core import quaternion as Q


def random_unit_quaternions(rng, n):
    q = rng.standard_normal((n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def conjugate(q):
    return np.asarray(q) * np.array([1.0, -1.0, -1.0, -1.0])


def axis_angle(axis, angle_deg):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    half = np.radians(angle_deg) / 2.0
    return np.array([np.cos(half), *(np.sin(half) * axis)])


def test_dcm_is_a_rotation(rng):
    C = Q.to_dcm(random_unit_quaternions(rng, 50))
    assert C.shape == (50, 3, 3)
    np.testing.assert_allclose(C @ np.swapaxes(C, -1, -2), np.broadcast_to(np.eye(3), C.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(C), 1.0, atol=1e-12)


def test_dcm_of_q_and_minus_q_agree(rng):
    q = random_unit_quaternions(rng, 10)
    np.testing.assert_allclose(Q.to_dcm(q), Q.to_dcm(-q), atol=1e-15)


def test_multiply_matches_dcm_rotation(rng):
    """q ⊗ (0, v) ⊗ q* == (0, C(q) v)."""
    q = random_unit_quaternions(rng, 30)
    v = rng.standard_normal((30, 3))
    pure = np.concatenate([np.zeros((30, 1)), v], axis=1)
    rotated = Q.multiply(Q.multiply(q, pure), conjugate(q))
    np.testing.assert_allclose(rotated[:, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(rotated[:, 1:], np.einsum("nij,nj->ni", Q.to_dcm(q), v), atol=1e-12)


def test_multiply_composes_rotations(rng):
    """C(p ⊗ q) == C(p) C(q), and the product of unit quaternions is a unit quaternion."""
    p, q = random_unit_quaternions(rng, 20), random_unit_quaternions(rng, 20)
    pq = Q.multiply(p, q)
    np.testing.assert_allclose(np.linalg.norm(pq, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(Q.to_dcm(pq), Q.to_dcm(p) @ Q.to_dcm(q), atol=1e-12)


def test_multiply_identity_and_inverse(rng):
    q = random_unit_quaternions(rng, 5)
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(Q.multiply(identity, q), q, atol=1e-15)
    np.testing.assert_allclose(Q.multiply(q, identity), q, atol=1e-15)
    np.testing.assert_allclose(Q.multiply(q, conjugate(q)), np.tile(identity, (5, 1)), atol=1e-12)


def test_omega_matrix_is_right_multiplication_by_pure_rate(rng):
    """Ω(ω) q == q ⊗ (0, ω)."""
    q, w = rng.standard_normal((8, 4)), rng.standard_normal((8, 3))
    pure = np.concatenate([np.zeros((8, 1)), w], axis=1)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", Q.omega_matrix(w), q), Q.multiply(q, pure), atol=1e-12)


def test_euler_zero_is_identity():
    np.testing.assert_allclose(Q.from_euler_deg(0.0, 0.0, 0.0), [1.0, 0.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(Q.to_dcm(Q.from_euler_deg(0.0, 0.0, 0.0)), np.eye(3), atol=1e-15)


def test_euler_single_axis_conventions():
    """Roll about x, pitch about y, yaw about z, each right-handed, body -> inertial."""
    roll = Q.to_dcm(Q.from_euler_deg(90.0, 0.0, 0.0))
    np.testing.assert_allclose(roll @ [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], atol=1e-12)   # body y -> inertial z
    np.testing.assert_allclose(roll @ [0.0, 0.0, 1.0], [0.0, -1.0, 0.0], atol=1e-12)  # body z -> inertial -y
    np.testing.assert_allclose(roll @ [1.0, 0.0, 0.0], [1.0, 0.0, 0.0], atol=1e-12)
    pitch = Q.to_dcm(Q.from_euler_deg(0.0, 90.0, 0.0))
    np.testing.assert_allclose(pitch @ [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], atol=1e-12)  # body z -> inertial x
    yaw = Q.to_dcm(Q.from_euler_deg(0.0, 0.0, 90.0))
    np.testing.assert_allclose(yaw @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)    # body x -> inertial y
    np.testing.assert_allclose(Q.from_euler_deg(90.0, 0.0, 0.0), axis_angle([1, 0, 0], 90.0), atol=1e-15)


@pytest.mark.parametrize("angles", [(30.0, 0.0, 0.0), (-20.0, 15.0, 70.0), (10.0, -40.0, -135.0)])
def test_euler_is_intrinsic_zyx(angles):
    """from_euler_deg(roll, pitch, yaw) == q_z(yaw) ⊗ q_y(pitch) ⊗ q_x(roll), unit norm."""
    roll, pitch, yaw = angles
    q = Q.from_euler_deg(roll, pitch, yaw)
    expected = Q.multiply(Q.multiply(axis_angle([0, 0, 1], yaw), axis_angle([0, 1, 0], pitch)),
                          axis_angle([1, 0, 0], roll))
    np.testing.assert_allclose(q, expected, atol=1e-12)
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12)
