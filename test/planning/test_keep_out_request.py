"""Keep-outs in a plan request (difftraj_ros.planning.keep_out_request)."""

import numpy as np

from difftraj_ros.core.risk_map import RiskMap
from difftraj_ros.planning.keep_out_request import keep_out_problems, mask_footprints
from difftraj_ros.vehicle.problem import KeepOut, Problem

MAP = RiskMap(np.zeros((80, 80)), (-4.0, -4.0), 0.1)
ROCK = KeepOut((1.0, -1.0, 0.0), (0.5, 0.5, 0.5))
FLOATING = KeepOut((0.0, 0.0, 2.0), (0.5, 0.5, 0.5))   # does not reach the ground


def test_a_state_inside_a_volume_is_named():
    state = Problem(r0=(1.0, -1.0, 0.2)).x0
    (problem,) = keep_out_problems(state, (FLOATING, ROCK))
    assert "inside keep-out 1" in problem
    assert keep_out_problems(Problem().x0, (ROCK,)) == []


def test_the_footprint_of_a_ground_volume_becomes_unsafe_and_nothing_else():
    masked = mask_footprints(MAP, (ROCK, FLOATING))
    assert masked.lookup(np.array([1.0, -1.0])) == 1.0 and masked.lookup(np.array([1.45, -1.0])) == 1.0
    assert masked.lookup(np.array([1.7, -1.0])) == 0.0 and masked.lookup(np.array([0.0, 0.0])) == 0.0
    xs, ys = MAP.cell_centers()
    x, y = np.meshgrid(xs, ys)
    assert np.all(masked.risk[ROCK.level(np.stack([x, y, 0 * x], axis=-1)) <= 1.0] == 1.0)
    assert mask_footprints(MAP, (FLOATING,)) is MAP and mask_footprints(MAP, ()) is MAP


def test_the_template_problem_takes_the_volumes_and_leaves_a_covered_placeholder_site():
    from difftraj_ros.planning.keep_out_request import with_keep_outs
    template = Problem()
    assert with_keep_outs(template, ()) is template
    assert with_keep_outs(template, (ROCK,)) == template.replace(keep_outs=(ROCK,))
    over_origin = KeepOut((0.0, 0.0, 0.0), (0.7, 0.7, 0.7))
    moved = with_keep_outs(template, (over_origin,))
    assert moved.keep_outs == (over_origin,) and over_origin.level((*moved.landing_site, 0.0)) > 1.0
