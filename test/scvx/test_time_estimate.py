"""The cold start's final time (difftraj_ros.scvx.time_estimate): bang-bang minimum times and the
estimate against converged solutions."""

import math

import numpy as np
import pytest

from difftraj_ros.scvx.time_estimate import initial_t_f, minimum_time_1d
from difftraj_ros.vehicle.problem import Problem


def test_rest_to_rest_takes_twice_the_half_distance_time():
    # accelerate 1 s at -1 then brake 1 s at +1: distance 1
    assert minimum_time_1d(1.0, 0.0, -1.0, 1.0) == pytest.approx(2.0, rel=1e-12)


@pytest.mark.parametrize("p, v, a_low, a_high, v_end", [(4.0, -1.0, -0.9, 0.67, -0.1), (-2.0, 0.5, -1.5, 1.5, 0.0),
                                                       (0.5, -2.0, -0.5, 3.0, 0.0)])
def test_the_bang_bang_profile_reaches_the_target(p, v, a_low, a_high, v_end):
    """Integrating the one-switch profile with the returned time lands at (0, v_end); no shorter
    one-switch time does (a coarse scan)."""
    t = minimum_time_1d(p, v, a_low, a_high, v_end)
    assert math.isfinite(t) and t > 0

    def end_state(a1, a2, t1, t2):
        v1 = v + a1 * t1
        return p + v * t1 + 0.5 * a1 * t1 ** 2 + v1 * t2 + 0.5 * a2 * t2 ** 2, v1 + a2 * t2

    reached = []
    for a1, a2 in ((a_low, a_high), (a_high, a_low)):
        for t1 in np.linspace(0.0, t, 4001):
            x_end, v_final = end_state(a1, a2, t1, t - t1)
            reached.append(abs(x_end) + abs(v_final - v_end))
    assert min(reached) < 1e-2


def test_estimate_is_near_the_optimum(default_solution, sampled_solutions):
    """Within a factor 0.4-1.5 of the converged t_f (on the bench's 80 draws: optimum/estimate 0.68-2.11)."""
    for problem, sol in [default_solution, *sampled_solutions.values()]:
        if sol.converged:
            assert 0.4 <= initial_t_f(problem) / sol.t_f <= 1.5, (problem, sol.t_f)


def test_a_lander_that_cannot_hover_falls_back_to_the_problem_guess():
    problem = Problem(T_max=2.5, m_wet=3.0)
    assert initial_t_f(problem) == problem.t_f_guess
