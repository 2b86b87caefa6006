"""First-order-hold discretization (difftraj_ros.scvx.discretization) against an independent integrator."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from difftraj_ros.core import layout as L
from difftraj_ros.scvx import solver as scvx
from difftraj_ros.scvx.discretization import discretize
from difftraj_ros.vehicle.distribution import ProblemDistribution, problem_rng
from difftraj_ros.vehicle.dynamics import LanderDynamics

SUBSTEPS = scvx.ScvxSettings().rk4_substeps  # what the solver uses


def interval_flows(dyn, X, U, t_f, rtol=1e-12, atol=1e-12):
    """x(t_{k+1}) from x(t_k) = X[k] under the FOH thrust of interval k, by adaptive DOP853."""
    K = X.shape[0]
    dt = t_f / (K - 1)
    out = []
    for k in range(K - 1):
        def rhs(t, x, k=k):
            s = t / dt
            return dyn.f(x, (1.0 - s) * U[k] + s * U[k + 1])
        sol = solve_ivp(rhs, (0.0, dt), X[k], method="DOP853", rtol=rtol, atol=atol)
        assert sol.success
        out.append(sol.y[:, -1])
    return np.array(out)


@pytest.fixture(scope="module")
def reference():
    """A sampled problem's straight-line guess, perturbed into a genuinely rotating, curved reference."""
    problem = ProblemDistribution().sample(problem_rng(7, 0))
    Z, t_f = scvx.straight_line_guess(problem)
    rng = np.random.default_rng(3)
    K = problem.K
    s = np.linspace(0.0, 1.0, K)[:, None]
    Z = Z.copy()
    Z[:, L.R] += 0.2 * np.sin(np.pi * s * rng.uniform(1, 3, 3))
    Z[:, L.V] += 0.1 * np.cos(np.pi * s * rng.uniform(1, 3, 3))
    Z[:, L.Q] += 0.1 * np.sin(np.pi * s * rng.uniform(1, 3, 4))
    Z[:, L.Q] /= np.linalg.norm(Z[:, L.Q], axis=1, keepdims=True)
    Z[:, L.W] += 0.4 * np.sin(2 * np.pi * s * rng.uniform(0.5, 1.5, 3))  # ~20°/s
    Z[:, L.T] += 0.5 * np.sin(2 * np.pi * s * rng.uniform(0.5, 1.5, 3))
    X, U = Z[:, :L.STATE_DIM], Z[:, L.STATE_DIM:]
    assert np.all(X[:, L.M] > 0) and np.all(np.linalg.norm(U, axis=1) > 0.1)
    dyn = LanderDynamics(problem)
    return dyn, X, U, t_f


@pytest.fixture(scope="module")
def disc(reference):
    dyn, X, U, t_f = reference
    return discretize(dyn, X, U, t_f, SUBSTEPS)


def test_shapes(reference, disc):
    K = reference[1].shape[0]
    assert disc.A.shape == (K - 1, 14, 14)
    assert disc.B_minus.shape == disc.B_plus.shape == (K - 1, 14, 3)
    assert disc.Sigma.shape == disc.z.shape == disc.x_next.shape == (K - 1, 14)


def test_flow_matches_adaptive_integration(reference, disc):
    dyn, X, U, t_f = reference
    exact = interval_flows(dyn, X, U, t_f)
    np.testing.assert_allclose(disc.x_next, exact, rtol=0, atol=1e-6)


def test_flow_is_fourth_order_in_substeps(reference):
    """Halving the RK4 step cuts the flow error by about 16 (at least 8)."""
    dyn, X, U, t_f = reference
    exact = interval_flows(dyn, X, U, t_f)
    err = [np.abs(discretize(dyn, X, U, t_f, n).x_next - exact).max() for n in (1, 2, 4)]
    assert err[0] / err[1] > 8 and err[1] / err[2] > 8, err


def test_affine_model_reproduces_flow_at_reference(reference, disc):
    _, X, U, t_f = reference
    model = (np.einsum("kij,kj->ki", disc.A, X[:-1]) + np.einsum("kij,kj->ki", disc.B_minus, U[:-1])
             + np.einsum("kij,kj->ki", disc.B_plus, U[1:]) + disc.Sigma * t_f + disc.z)
    np.testing.assert_allclose(model, disc.x_next, rtol=0, atol=1e-10)


def _flow(dyn, X, U, t_f):
    return discretize(dyn, X, U, t_f, SUBSTEPS).x_next


def test_A_matches_finite_differences(reference, disc):
    """Column i of every A_k at once: perturbing X[k, i] moves only interval k's flow."""
    dyn, X, U, t_f = reference
    eps = 1e-6
    for i in range(L.STATE_DIM):
        dX = np.zeros_like(X)
        dX[:, i] = eps
        fd = (_flow(dyn, X + dX, U, t_f) - _flow(dyn, X - dX, U, t_f)) / (2 * eps)
        np.testing.assert_allclose(disc.A[:, :, i], fd, rtol=1e-5, atol=1e-7, err_msg=f"column {i}")


def test_B_minus_and_B_plus_match_finite_differences(reference, disc):
    """Perturbing U at even nodes moves interval k through u_k (k even) or u_{k+1} (k odd)."""
    dyn, X, U, t_f = reference
    K, eps = X.shape[0], 1e-6
    intervals = np.arange(K - 1)
    for parity in (0, 1):
        nodes = (np.arange(K) % 2) == parity
        via_minus = (intervals % 2) == parity
        for i in range(L.CONTROL_DIM):
            dU = np.zeros_like(U)
            dU[nodes, i] = eps
            fd = (_flow(dyn, X, U + dU, t_f) - _flow(dyn, X, U - dU, t_f)) / (2 * eps)
            np.testing.assert_allclose(disc.B_minus[via_minus, :, i], fd[via_minus], rtol=1e-5, atol=1e-7)
            np.testing.assert_allclose(disc.B_plus[~via_minus, :, i], fd[~via_minus], rtol=1e-5, atol=1e-7)


def test_Sigma_matches_finite_differences(reference, disc):
    dyn, X, U, t_f = reference
    eps = 1e-6
    fd = (_flow(dyn, X, U, t_f + eps) - _flow(dyn, X, U, t_f - eps)) / (2 * eps)
    np.testing.assert_allclose(disc.Sigma, fd, rtol=1e-5, atol=1e-7)


def test_sensitivities_approximate_the_true_flow(reference, disc):
    """The RK4 sensitivities also predict the exact flow's response to a small step."""
    dyn, X, U, t_f = reference
    rng = np.random.default_rng(5)
    dX, dU, ds = 1e-3 * rng.standard_normal(X.shape), 1e-3 * rng.standard_normal(U.shape), 1e-3
    predicted = disc.x_next + (np.einsum("kij,kj->ki", disc.A, dX[:-1])
                               + np.einsum("kij,kj->ki", disc.B_minus, dU[:-1])
                               + np.einsum("kij,kj->ki", disc.B_plus, dU[1:]) + disc.Sigma * ds)
    exact = interval_flows(dyn, X + dX, U + dU, t_f + ds)
    # second-order remainder (~1e-6) plus RK4 error; a wrong sensitivity would be off by ~1e-3
    np.testing.assert_allclose(predicted, exact, rtol=0, atol=2e-5)


def test_defects_at_converged_solution_reflect_true_flow(default_solution):
    """At the solver's own converged solution its RK4 flow is within tol_defect of the exact flow,
    so the solver's 'defect <= tol_defect' test means something about the real dynamics."""
    problem, sol = default_solution
    assert sol.converged, sol.reason
    dyn = LanderDynamics(problem)
    X, U = sol.trajectory[:, :L.STATE_DIM], sol.trajectory[:, L.STATE_DIM:]
    exact = interval_flows(dyn, X, U, sol.t_f)
    rk4 = discretize(dyn, X, U, sol.t_f, SUBSTEPS).x_next
    assert np.abs(rk4 - exact).max() <= scvx.ScvxSettings().tol_defect
