"""The composition selection's scoring and landing regions (difftraj_ros.planning.selections.composition)."""

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.planning.selections.composition import landing_regions, passage_classes, sample_penalty


def test_regions_group_sites_around_the_best_of_each():
    sites = np.array([[0.0, 0.0], [0.4, 0.0], [3.0, 0.0], [3.2, 0.5], [0.0, 0.9]])
    order = [2, 0, 1, 4, 3]   # best first
    assert landing_regions(sites, order, radius=1.0) == [[2, 3], [0, 1, 4]]
    assert landing_regions(sites, order, radius=0.0) == [[2], [0], [1], [4], [3]]
    assert landing_regions(sites, [], radius=1.0) == []


def test_candidates_passing_a_volume_on_different_sides_are_different_regions():
    """Same landing ground, two ways round: the left and right candidates lead regions of their own."""
    sites = np.array([[0.0, 0.0], [0.1, 0.0], [0.2, 0.0], [0.0, 0.1]])
    classes = [("left",), ("right",), ("left",), ("over",)]
    assert landing_regions(sites, [0, 1, 2, 3], radius=1.0) == [[0, 1, 2, 3]]
    assert landing_regions(sites, [0, 1, 2, 3], radius=1.0, classes=classes) == [[0, 2], [1], [3]]


def test_passage_classes_name_the_side_of_each_volume(default_solution):
    from difftraj_ros.scvx.detours import detour_guess
    from difftraj_ros.vehicle.problem import KeepOut
    problem, solution = default_solution
    middle = solution.trajectory[len(solution.trajectory) // 2, L.R]
    tower = KeepOut((float(middle[0]), float(middle[1]), 0.0), (0.3, 0.3, 2 * float(middle[2]) + 1.0))
    problem = problem.replace(keep_outs=(tower,))
    left, _ = detour_guess(problem, tower, "left")
    right, _ = detour_guess(problem, tower, "right")
    assert passage_classes(problem, [left, right]) == [("left",), ("right",)]
    assert passage_classes(problem.replace(keep_outs=()), [left]) == [()]


def test_the_penalty_is_the_defect_plus_the_glideslope_excess(default_solution):
    """An SCvx optimum is dynamically consistent and inside its cone: almost no penalty; moving its site
    far past the cone adds the excess; a shaken copy is penalized by its defect."""
    _, solution = default_solution
    optimum = solution.trajectory
    gravity = (0.0, 0.0, -1.0)
    assert sample_penalty(optimum[None], 30.0, gravity)[0] < 0.02   # the trapezoid rule: not exactly 0
    shaken = optimum.copy()
    shaken[5:15, L.V] += 0.3
    assert sample_penalty(shaken[None], None, gravity)[0] > 0.05
    far = optimum.copy()
    far[-1, 0] += 40.0   # the site far out: the start lies outside its cone
    tan = np.tan(np.radians(30.0))
    excess = tan * np.linalg.norm(far[:-1, L.R_XY] - far[-1, L.R_XY], axis=1) - far[:-1, L.R_Z]
    defect_only = sample_penalty(far[None], None, gravity)[0]
    np.testing.assert_allclose(sample_penalty(far[None], 30.0, gravity)[0], defect_only + excess.max())
