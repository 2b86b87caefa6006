"""Detour starts and passage classes (difftraj_ros.scvx.detours)."""

import numpy as np
import pytest

from difftraj_ros.core import layout as L
from difftraj_ros.scvx import detours
from difftraj_ros.scvx.solver import straight_line_guess
from difftraj_ros.vehicle.problem import KeepOut, Problem

TOWER = KeepOut((1.1, 0.9, 0.0), (0.4, 0.4, 3.0))   # the straight line from (2, 2, 4) to the origin crosses it
PROBLEM = Problem(keep_outs=(TOWER,))


@pytest.mark.parametrize("side", ["left", "right"])
def test_a_detour_clears_the_volume_on_its_side_and_keeps_the_ends(side):
    guess, t_f = detours.detour_guess(PROBLEM, TOWER, side)
    straight, t_f_straight = straight_line_guess(PROBLEM)
    assert t_f == t_f_straight
    assert TOWER.level(guess[:, L.R]).min() > 1.0 > TOWER.level(straight[:, L.R]).min()
    np.testing.assert_allclose(guess[[0, -1]], straight[[0, -1]], atol=1e-12)
    assert detours.passage_class(PROBLEM, TOWER, guess) == side


def test_the_straight_line_through_a_tower_passes_through_it_and_over_a_low_dome():
    straight, _ = straight_line_guess(PROBLEM)
    assert detours.passage_class(PROBLEM, TOWER, straight) == "through"
    dome = KeepOut((1.0, 1.0, 0.0), (0.5, 0.5, 0.5))   # the line is at z = 2 above its center
    assert detours.passage_class(PROBLEM, dome, straight) == "over"


def test_left_is_left_looking_along_the_path():
    """From (2, 2) towards the origin, left is the direction (1, −1) / √2."""
    straight, _ = straight_line_guess(PROBLEM)
    np.testing.assert_allclose(detours.lateral_direction(PROBLEM, straight), [0.5 ** 0.5, -(0.5 ** 0.5), 0.0])


def test_with_t_f_the_class_follows_the_midpoints_too():
    """Nodes on both sides of a thin tower, the flight between them bent round it: the chord cuts the
    tower, the Hermite midpoint (velocities along the bend) lies beside it."""
    tower = KeepOut((0.0, 0.0, 0.0), (0.2, 0.2, 5.0))
    problem = Problem(r0=(-1.0, 0.0, 2.0), landing_site=(1.0, 0.0), keep_outs=(tower,))
    trajectory = np.zeros((3, L.CHANNELS))
    trajectory[:, L.R] = [[-1.0, 0.0, 2.0], [0.3, 0.0, 1.0], [1.0, 0.0, 0.0]]
    trajectory[:, L.V] = [[0.0, 2.0, 0.0], [0.0, -2.0, 0.0], [0.0, 0.0, 0.0]]
    assert detours.passage_class(problem, tower, trajectory) == "through"
    assert detours.passage_class(problem, tower, trajectory, t_f=2.0) == "left"
