"""The planner's one inpainting (difftraj_ros.planning.inpainting): both ends exact, the site only where given."""

import numpy as np
import pytest

from difftraj_ros.core import layout as L
from difftraj_ros.planning.inpainting import boundary_inpainting, problem_inpainting
from difftraj_ros.vehicle.problem import Problem


@pytest.mark.parametrize("site, first", [(True, 0), (False, L.TOUCHDOWN.start)])
def test_both_ends_are_fixed_but_not_the_final_mass_and_the_site_only_where_given(site, first):
    problem = Problem(landing_site=(0.4, -0.3))
    constraints = problem_inpainting(problem, 20, site)
    entries = dict(zip(zip(constraints.nodes, constraints.channels), constraints.values))
    assert all(entries[(0, c)] == v for c, v in enumerate(problem.x0))
    final = problem.final_state()
    assert {c for node, c in entries if node == 19} == set(range(first, L.TOUCHDOWN.stop))
    assert all(entries[(19, c)] == final[c] for c in range(first, L.TOUCHDOWN.stop))
    assert (19, L.M) not in entries and len(entries) == L.STATE_DIM + L.TOUCHDOWN.stop - first


def test_a_trajectorys_own_ends_inpaint_as_a_problems(default_solution):
    problem, solution = default_solution
    trajectory = solution.trajectory
    own = boundary_inpainting(trajectory[0, :L.STATE_DIM], trajectory[-1], len(trajectory), site=True)
    assert own.max_error(trajectory[None]) == 0.0
    posed = problem_inpainting(problem, len(trajectory), site=True)
    np.testing.assert_allclose(own.values, posed.values, atol=1e-6)   # the solution lands where it was asked
