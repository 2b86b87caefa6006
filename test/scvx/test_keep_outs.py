"""Keep-out volumes in SCvx (difftraj_ros.scvx.keep_outs and the solver): the constrained points, the
linearization, and a descent around a tower from a straight line that crosses it."""

import numpy as np
import pytest

from difftraj_ros.core import layout as L
from difftraj_ros.scvx import keep_outs as KO
from difftraj_ros.scvx import solver as scvx
from difftraj_ros.vehicle import feasibility as F
from difftraj_ros.vehicle.problem import KeepOut, Problem

# A tower beside the straight line from the default start (2, 2, 4) to the origin: the line crosses it.
TOWER = KeepOut((1.1, 0.9, 0.0), (0.4, 0.4, 3.0))


def test_midpoints_are_exact_for_a_cubic_flight():
    """The Hermite midpoint ``(r_k + r_{k+1}) / 2 + Δt (v_k − v_{k+1}) / 8`` of a cubic r(t) is r at mid-interval."""
    K, t_f = 6, 2.5
    t = np.linspace(0.0, t_f, K)
    coefficients = np.array([[0.3, -1.0, 0.5], [1.0, 0.2, -0.7], [-0.4, 0.1, 0.9], [0.05, 0.3, -0.2]])
    r = lambda s: np.stack([s ** 0, s, s ** 2, s ** 3], axis=-1) @ coefficients  # noqa: E731
    v = lambda s: np.stack([0 * s, s ** 0, 2 * s, 3 * s ** 2], axis=-1) @ coefficients  # noqa: E731
    X = np.zeros((K, L.STATE_DIM))
    X[:, L.R], X[:, L.V] = r(t), v(t)
    points = KO.constrained_points(X, t_f)
    np.testing.assert_allclose(points[:K], r(t), atol=1e-12)
    np.testing.assert_allclose(points[K:], r(0.5 * (t[:-1] + t[1:])), atol=1e-12)


def test_the_linearization_is_a_tangent_below_the_level(rng):
    """``g`` is convex: its linearization equals it at the reference and never exceeds it elsewhere, so a
    point meeting the linearized constraint without buffer lies outside the volume."""
    X_ref = np.zeros((5, L.STATE_DIM))
    X_ref[:, L.R] = rng.normal(size=(5, 3))
    X_ref[:, L.V] = rng.normal(size=(5, 3))
    sigma = 1.7
    lin = KO.linearize((TOWER,), X_ref, sigma)
    W_r, W_v = KO.point_weights(5)

    def model(X):   # g(p̄) + ∇g(p̄)ᵀ(p − p̄) = G_r · W_r r + G_v · W_v v − h + 1
        return np.sum(lin.G_r[0] * (W_r @ X[:, L.R]) + lin.G_v[0] * (W_v @ X[:, L.V]), axis=1) - lin.h[0] + 1.0

    np.testing.assert_allclose(model(X_ref), TOWER.level(KO.constrained_points(X_ref, sigma)), atol=1e-12)
    for _ in range(20):
        X = X_ref + rng.normal(scale=0.5, size=X_ref.shape)
        assert np.all(model(X) <= TOWER.level(KO.constrained_points(X, sigma)) + 1e-12)


def test_intrusion_is_zero_outside_and_the_depth_inside():
    X = np.zeros((3, L.STATE_DIM))
    X[:, L.R] = [[1.1, 0.9, 1.5], [3.0, 3.0, 1.0], [5.0, 5.0, 0.0]]   # the first at the level 0.5
    inside = KO.intrusion((TOWER,), X, 1.0)
    assert inside.shape == (1, 5)
    assert inside[0, 0] == pytest.approx(0.5) and np.all(inside[0, 1:3] == 0.0)


@pytest.fixture(scope="module")
def tower_solution():
    problem = Problem(keep_outs=(TOWER,))
    return problem, scvx.solve(problem)


def test_a_descent_around_a_tower_from_a_straight_line_that_crosses_it(tower_solution):
    """The straight-line guess passes through the tower; SCvx converges to a descent whose nodes and
    densely propagated flight stay outside it, later than the same descent without the tower."""
    problem, solution = tower_solution
    guess, _ = scvx.straight_line_guess(problem)
    assert TOWER.level(guess[:, L.R]).min() < 0.8   # nodes a quarter of the way inside
    assert solution.converged, solution.reason
    assert TOWER.level(solution.trajectory[:, L.R]).min() >= 1.0
    assert F.keep_out_intrusion(problem, solution.trajectory, solution.t_f)[0] == 0.0
    assert F.final_error(problem, solution.trajectory, solution.t_f) <= 1e-3
    assert max(F.constraint_violations(problem, solution.trajectory).values()) <= 1e-4
    free = scvx.solve(Problem())
    assert solution.t_f > free.t_f
    assert all("keep_out" in h for h in solution.history) and solution.history[-1]["keep_out"] == 0.0


def test_the_cvxpy_backend_finds_the_same_descent(tower_solution):
    problem, solution = tower_solution
    other = scvx.solve(problem, settings=scvx.ScvxSettings(backend="cvxpy"))
    assert other.converged, other.reason
    assert other.t_f == pytest.approx(solution.t_f, rel=1e-3)


def test_keep_outs_are_part_of_the_subproblem_structure():
    assert scvx.Structure.of(Problem(keep_outs=(TOWER,))) != scvx.Structure.of(Problem())
    two = Problem(keep_outs=(TOWER, KeepOut((-1.0, 3.0, 0.0), (0.5, 0.5, 0.5))))
    assert scvx.Structure.of(two).keep_outs == 2
