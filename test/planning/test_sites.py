"""Landing targets (difftraj_ros.planning.sites): admissible anchors nearest first, boxes of admissible cells."""

import numpy as np
import pytest

from difftraj_ros.core.risk_map import Ellipse, RiskMap
from difftraj_ros.planning.config import PlannerConfig
from difftraj_ros.planning.sites import admissible_cells, safe_box, targets
from difftraj_ros.vehicle.problem import Problem

THRESHOLD = 0.05


@pytest.fixture(scope="module")
def problem():
    return PlannerConfig().problem_for(Problem().x0, (0.0, 0.0))


@pytest.fixture(scope="module")
def risk_map():
    return RiskMap.from_obstacles([Ellipse(1.0, 0.6, -1.0, 0.5, 0.4), Ellipse(0.5, 0.5, 1.0, -1.0, 0.0)])


@pytest.mark.parametrize("width", [0.0, 0.3, 0.6])
def test_every_point_of_a_target_box_has_admissible_risk(problem, risk_map, width):
    chosen = targets(risk_map, problem, THRESHOLD, (-1.0, 0.5), width, 4, 1.0)
    assert len(chosen) == 4
    for target in chosen:
        x_min, x_max, y_min, y_max = target.box
        assert x_min <= target.anchor[0] <= x_max and y_min <= target.anchor[1] <= y_max
        assert x_max - x_min <= width + 1e-9 and y_max - y_min <= width + 1e-9
        grid = np.stack(np.meshgrid(np.linspace(x_min, x_max, 7), np.linspace(y_min, y_max, 7)), axis=-1)
        assert risk_map.lookup(grid.reshape(-1, 2)).max() <= THRESHOLD
        assert target.fixed == (width == 0.0) or not target.fixed


def test_anchors_are_the_nearest_admissible_cells_spaced_apart(problem, risk_map):
    preferred = np.array([-1.0, 0.5])   # the center of an obstacle
    chosen = targets(risk_map, problem, THRESHOLD, preferred, 0.3, 3, 1.0)
    cells, ok = admissible_cells(risk_map, problem, THRESHOLD)
    nearest = np.min(np.where(ok, np.hypot(*(cells - preferred).transpose(2, 0, 1)), np.inf))
    assert chosen[0].distance == pytest.approx(nearest)
    assert [t.distance for t in chosen] == sorted(t.distance for t in chosen)
    anchors = np.array([t.anchor for t in chosen])
    assert min(np.linalg.norm(a - b) for i, a in enumerate(anchors) for b in anchors[i + 1:]) >= 1.0
    # each box extends away from the preferred point: its point nearest to it is the anchor
    for target in chosen:
        x_min, x_max, y_min, y_max = target.box
        closest = np.clip(preferred, [x_min, y_min], [x_max, y_max])
        assert np.allclose(closest, target.anchor)


def test_no_admissible_cell_gives_no_target(problem):
    blocked = RiskMap(np.ones((80, 80)), (-4.0, -4.0), 0.1)
    assert targets(blocked, problem, THRESHOLD, (0.0, 0.0), 0.3, 3, 1.0) == []


@pytest.mark.parametrize("site", [(-1.0, 0.5), (2.0, 2.0), (0.9, -0.6)])
def test_a_safe_box_is_centred_on_the_nearest_admissible_cell_and_all_admissible(problem, risk_map, site):
    target = safe_box(risk_map, problem, THRESHOLD, site, 1.0)
    cells, ok = admissible_cells(risk_map, problem, THRESHOLD)
    nearest = np.min(np.where(ok, np.hypot(*(cells - np.array(site)).transpose(2, 0, 1)), np.inf))
    assert target.distance == pytest.approx(nearest)
    x_min, x_max, y_min, y_max = target.box
    np.testing.assert_allclose([(x_min + x_max) / 2, (y_min + y_max) / 2], target.anchor)
    assert x_max - x_min <= 1.0 + 1e-9 and y_max - y_min <= 1.0 + 1e-9
    grid = np.stack(np.meshgrid(np.linspace(x_min, x_max, 9), np.linspace(y_min, y_max, 9)), axis=-1)
    assert risk_map.lookup(grid.reshape(-1, 2)).max() <= THRESHOLD


def test_a_safe_box_in_open_terrain_has_the_full_width_and_none_without_admissible_cells(problem, risk_map):
    x_min, x_max, y_min, y_max = safe_box(risk_map, problem, THRESHOLD, (2.0, 2.0), 1.0).box
    assert x_max - x_min == pytest.approx(1.0, abs=risk_map.resolution)
    assert y_max - y_min == pytest.approx(x_max - x_min)
    assert safe_box(RiskMap(np.ones((80, 80)), (-4.0, -4.0), 0.1), problem, THRESHOLD, (0.0, 0.0), 1.0) is None
