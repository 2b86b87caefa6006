"""Continuous lander dynamics and their analytic Jacobians (difftraj_ros.vehicle.dynamics)."""

import numpy as np
import pytest

from difftraj_ros.core import layout as L
from difftraj_ros.core.quaternion import from_euler_deg, to_dcm
from difftraj_ros.vehicle.dynamics import LanderDynamics
from difftraj_ros.vehicle.problem import Problem

# A vehicle with an asymmetric inertia and an offset thrust point, so that every block of the
# Jacobians (including ω × Jω and r_T × T) is non-trivial.
VEHICLE = Problem(J=(0.012, 0.02, 0.03), r_T=(0.002, -0.001, -0.01), alpha_m=0.03, g=(0.0, 0.0, -1.0))


def random_states(rng, n):
    x = np.empty((n, L.STATE_DIM))
    x[:, L.R] = rng.uniform(-3, 3, (n, 3))
    x[:, L.V] = rng.uniform(-1, 1, (n, 3))
    q = rng.standard_normal((n, 4))
    x[:, L.Q] = q / np.linalg.norm(q, axis=1, keepdims=True)
    x[:, L.W] = rng.uniform(-1, 1, (n, 3))
    x[:, L.M] = rng.uniform(1.0, 4.0, n)
    return x


def random_controls(rng, n):
    u = rng.uniform(-2, 2, (n, 3))
    u[:, 2] = rng.uniform(0.5, 5.0, n)
    return u


def fd_jacobians(dyn, x, u, eps=1e-6):
    """Central finite differences of f at one (x, u)."""
    A = np.empty((L.STATE_DIM, L.STATE_DIM))
    B = np.empty((L.STATE_DIM, L.CONTROL_DIM))
    for i in range(L.STATE_DIM):
        dx = np.zeros(L.STATE_DIM)
        dx[i] = eps
        A[:, i] = (dyn.f(x + dx, u) - dyn.f(x - dx, u)) / (2 * eps)
    for i in range(L.CONTROL_DIM):
        du = np.zeros(L.CONTROL_DIM)
        du[i] = eps
        B[:, i] = (dyn.f(x, u + du) - dyn.f(x, u - du)) / (2 * eps)
    return A, B


@pytest.fixture(scope="module")
def dyn():
    return LanderDynamics(VEHICLE)


def test_jacobians_match_finite_differences_unbatched(dyn, rng):
    for x, u in zip(random_states(rng, 6), random_controls(rng, 6)):
        A, B = dyn.jacobians(x, u)
        assert A.shape == (14, 14) and B.shape == (14, 3)
        A_fd, B_fd = fd_jacobians(dyn, x, u)
        np.testing.assert_allclose(A, A_fd, rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(B, B_fd, rtol=1e-6, atol=1e-8)


def test_jacobians_match_finite_differences_batched(dyn, rng):
    x, u = random_states(rng, 8).reshape(2, 4, 14), random_controls(rng, 8).reshape(2, 4, 3)
    f, A, B = dyn.f_and_jacobians(x, u)
    assert f.shape == (2, 4, 14) and A.shape == (2, 4, 14, 14) and B.shape == (2, 4, 14, 3)
    for i in range(2):
        for j in range(4):
            A_fd, B_fd = fd_jacobians(dyn, x[i, j], u[i, j])
            np.testing.assert_allclose(A[i, j], A_fd, rtol=1e-6, atol=1e-8)
            np.testing.assert_allclose(B[i, j], B_fd, rtol=1e-6, atol=1e-8)
            np.testing.assert_allclose(f[i, j], dyn.f(x[i, j], u[i, j]), rtol=1e-14, atol=1e-14)


def test_jacobians_of_default_vehicle_match_finite_differences(rng):
    dyn = LanderDynamics(Problem())
    for x, u in zip(random_states(rng, 3), random_controls(rng, 3)):
        A, B = dyn.jacobians(x, u)
        A_fd, B_fd = fd_jacobians(dyn, x, u)
        np.testing.assert_allclose(A, A_fd, rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(B, B_fd, rtol=1e-6, atol=1e-8)


def test_broadcasting_a_single_control_over_states(dyn, rng):
    x, u = random_states(rng, 5), random_controls(rng, 1)[0]
    f, A, B = dyn.f_and_jacobians(x, u)
    for k in range(5):
        f_k, A_k, B_k = dyn.f_and_jacobians(x[k], u)
        np.testing.assert_allclose(f[k], f_k, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(A[k], A_k, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(B[k], B_k, rtol=1e-14, atol=1e-14)


def test_f_without_jacobians_equals_f_and_jacobians(dyn, rng):
    x, u = random_states(rng, 4), random_controls(rng, 4)
    np.testing.assert_array_equal(dyn.f(x, u), dyn.f_and_jacobians(x, u)[0])


def test_hover_has_zero_acceleration():
    problem = Problem()
    dyn = LanderDynamics(problem)
    m = 2.7
    x = np.zeros(14)
    x[L.V] = (0.3, -0.2, 0.1)
    x[L.Q] = (1.0, 0.0, 0.0, 0.0)
    x[L.M] = m
    u = np.array([0.0, 0.0, m * np.linalg.norm(problem.g)])
    f = dyn.f(x, u)
    np.testing.assert_allclose(f[L.V], 0.0, atol=1e-15)
    np.testing.assert_allclose(f[L.R], x[L.V], atol=0)          # ṙ = v
    np.testing.assert_allclose(f[L.Q], 0.0, atol=0)             # no rotation at ω = 0
    np.testing.assert_allclose(f[L.W], 0.0, atol=1e-15)         # thrust through r_T along body z: no torque
    # with no thrust the vehicle falls at g
    np.testing.assert_allclose(dyn.f(x, np.zeros(3))[L.V], problem.g, atol=1e-15)


def test_acceleration_is_rotated_thrust_over_mass(dyn, rng):
    x, u = random_states(rng, 10), random_controls(rng, 10)
    expected = np.einsum("nij,nj->ni", to_dcm(x[:, L.Q]), u) / x[:, L.M, None] + np.array(VEHICLE.g)
    np.testing.assert_allclose(dyn.f(x, u)[:, L.V], expected, rtol=1e-12, atol=1e-12)


def test_tilted_thrust_points_along_body_z():
    """Roll of +30° about x: body z maps to (0, -sin 30°, cos 30°) in the inertial frame."""
    dyn = LanderDynamics(Problem())
    x = np.zeros(14)
    x[L.Q], x[L.M] = from_euler_deg(30.0, 0.0, 0.0), 2.0
    f = dyn.f(x, np.array([0.0, 0.0, 4.0]))
    np.testing.assert_allclose(f[L.V], np.array([0.0, -0.5, np.sqrt(3) / 2]) * 2.0 + np.array([0, 0, -1.0]),
                               atol=1e-12)


def test_mass_rate_is_minus_alpha_times_thrust_norm(dyn, rng):
    x, u = random_states(rng, 10), random_controls(rng, 10)
    np.testing.assert_allclose(dyn.f(x, u)[:, L.M], -VEHICLE.alpha_m * np.linalg.norm(u, axis=1), rtol=1e-14)


def test_quaternion_norm_is_preserved(dyn, rng):
    """d/dt ‖q‖² = 2 q·q̇ = 0, for unit and non-unit q."""
    x, u = random_states(rng, 20), random_controls(rng, 20)
    x[10:, L.Q] *= rng.uniform(0.5, 2.0, (10, 1))
    q_dot = dyn.f(x, u)[:, L.Q]
    np.testing.assert_allclose(np.einsum("ni,ni->n", x[:, L.Q], q_dot), 0.0, atol=1e-14)
    assert np.abs(q_dot).max() > 1e-2  # the check is not vacuous


def test_angular_acceleration_euler_equations(dyn, rng):
    """ω̇ = J⁻¹ (r_T × T − ω × Jω)."""
    x, u = random_states(rng, 10), random_controls(rng, 10)
    J, r_T = np.array(VEHICLE.J), np.array(VEHICLE.r_T)
    w = x[:, L.W]
    expected = (np.cross(r_T, u) - np.cross(w, J * w)) / J
    np.testing.assert_allclose(dyn.f(x, u)[:, L.W], expected, rtol=1e-12, atol=1e-12)
