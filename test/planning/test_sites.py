"""Landing targets (difftraj_ros.planning.sites): admissible anchors nearest first, boxes of admissible cells."""

import numpy as np
import pytest

from difftraj_ros.core.risk_map import RESOLUTION_RANGE, Ellipse, RiskMap
from difftraj_ros.planning.config import PlannerConfig
from difftraj_ros.planning.sites import LANDING_CELLS, admissible_cells, landing_view, safe_box, targets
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
def test_a_safe_box_holds_the_nearest_admissible_cell_and_is_all_admissible(problem, risk_map, site):
    target = safe_box(risk_map, problem, THRESHOLD, site, 1.0)
    cells, ok = admissible_cells(risk_map, problem, THRESHOLD)
    nearest = np.min(np.where(ok, np.hypot(*(cells - np.array(site)).transpose(2, 0, 1)), np.inf))
    assert target.distance == pytest.approx(nearest)
    x_min, x_max, y_min, y_max = target.box
    assert x_min <= target.anchor[0] <= x_max and y_min <= target.anchor[1] <= y_max
    assert x_max - x_min <= 1.0 + 1e-9 and y_max - y_min <= 1.0 + 1e-9
    grid = np.stack(np.meshgrid(np.linspace(x_min, x_max, 9), np.linspace(y_min, y_max, 9)), axis=-1)
    assert risk_map.lookup(grid.reshape(-1, 2)).max() <= THRESHOLD


def test_a_safe_box_in_open_terrain_has_the_full_width_and_none_without_admissible_cells(problem, risk_map):
    x_min, x_max, y_min, y_max = safe_box(risk_map, problem, THRESHOLD, (2.0, 2.0), 1.0).box
    assert x_max - x_min == pytest.approx(1.0, abs=risk_map.resolution)
    assert y_max - y_min == pytest.approx(x_max - x_min)
    assert safe_box(RiskMap(np.ones((80, 80)), (-4.0, -4.0), 0.1), problem, THRESHOLD, (0.0, 0.0), 1.0) is None


def test_a_safe_box_on_the_rim_of_a_small_safe_area_grows_inwards(problem):
    """A 0.5 m safe disc: a site just outside its rim gets a box that reaches the disc's centre, not the one or
    two cells a square centred on the rim holds."""
    centers = -4.0 + 0.1 * (np.arange(80) + 0.5)
    x, y = np.meshgrid(centers, centers)
    center = np.array([1.05, -0.95])
    disc = RiskMap(np.where(np.hypot(x - center[0], y - center[1]) <= 0.25, 0.0, 1.0), (-4.0, -4.0), 0.1)
    target = safe_box(disc, problem, THRESHOLD, center + [0.4, 0.0], 1.0)
    x_min, x_max, y_min, y_max = target.box
    assert x_min <= center[0] <= x_max and y_min <= center[1] <= y_max
    grid = np.stack(np.meshgrid(np.linspace(x_min, x_max, 9), np.linspace(y_min, y_max, 9)), axis=-1)
    assert disc.lookup(grid.reshape(-1, 2)).max() <= THRESHOLD


def _largest_block(ok, i, j, di, dj, n):
    """Brute force: the largest m <= n whose (m+1)² block from (i, j) in directions (di, dj) is all ok."""
    H, W = ok.shape
    best = 0
    for m in range(1, n + 1):
        rows, cols = i + di * np.arange(m + 1), j + dj * np.arange(m + 1)
        if rows.min() < 0 or cols.min() < 0 or rows.max() >= H or cols.max() >= W or not ok[np.ix_(rows, cols)].all():
            break
        best = m
    return best


@pytest.mark.parametrize("seed", range(6))
def test_a_target_box_is_the_largest_block_of_admissible_cells_from_its_anchor(problem, seed):
    rng = np.random.default_rng(seed)
    risk_map = RiskMap((rng.random((20, 20)) < 0.15).astype(float), (-1.0, -1.0), 0.1)
    cells, ok = admissible_cells(risk_map, problem, THRESHOLD)
    preferred = rng.uniform(-1.0, 1.0, 2)
    for target in targets(risk_map, problem, THRESHOLD, preferred, 0.8, 5, 0.3):
        i, j = np.argwhere(np.all(cells == target.anchor, axis=-1))[0]
        di, dj = (1 if target.anchor[1] >= preferred[1] else -1), (1 if target.anchor[0] >= preferred[0] else -1)
        m = _largest_block(ok, i, j, di, dj, 8)
        assert target.box[1] - target.box[0] == pytest.approx(m * 0.1)
        assert target.box[3] - target.box[2] == pytest.approx(m * 0.1)


def _random_map(rng):
    """A map of random shape (at most 65,536 cells), resolution (log-uniform over the physical range) and
    origin (placed so that it overlaps the landing box [-4, 4]² or not), with random obstacles."""
    height, width = (int(n) for n in rng.integers(1, 257, 2))
    if height * width > 65536:
        width = 65536 // height
    resolution = float(10 ** rng.uniform(*np.log10(RESOLUTION_RANGE)))
    corner = rng.uniform(-6.0, 6.0, 2) - rng.uniform(0.0, 1.0, 2) * np.array([width, height]) * resolution
    risk = (rng.random((height, width)) < rng.uniform(0.0, 0.5)).astype(float)
    return RiskMap(risk, corner, resolution)


@pytest.mark.parametrize("seed", range(40))
def test_site_selection_on_any_map_in_the_physical_range_gives_admissible_boxes(problem, seed):
    """Any shape, resolution and origin: the work is bounded by the map's cells (a width of 3 m on cells
    of 1 µm is 3e6 cells: the loops would not end before this test times out), and every box is admissible."""
    risk_map = landing_view(_random_map(np.random.default_rng(seed)), problem.box)
    preferred = np.random.default_rng(seed).uniform(-4.0, 4.0, 2)
    chosen = targets(risk_map, problem, THRESHOLD, preferred, 3.0, 5, 0.5)
    centred = safe_box(risk_map, problem, THRESHOLD, preferred, 3.0)
    assert (centred is None) == (not chosen)
    for target in chosen + ([centred] if centred else []):
        x_min, x_max, y_min, y_max = target.box
        grid = np.stack(np.meshgrid(np.linspace(x_min, x_max, 5), np.linspace(y_min, y_max, 5)), axis=-1)
        assert risk_map.lookup(grid.reshape(-1, 2)).max() <= THRESHOLD
        assert problem.box.contains(grid).all()


def test_a_map_coarser_than_the_landing_box_is_resampled_over_it_and_a_fine_one_is_kept(problem):
    coarse = RiskMap(np.linspace(0.0, 1.0, 81 * 81).reshape(81, 81), (-4.0, -4.0), 1e9)   # no centre in the box
    view = landing_view(coarse, problem.box)
    assert view.risk.shape == (LANDING_CELLS, LANDING_CELLS)
    assert view.extent == pytest.approx(tuple(problem.box))
    xs, ys = view.cell_centers()
    centres = np.stack(np.meshgrid(xs, ys), axis=-1)
    np.testing.assert_allclose(view.risk, coarse.lookup(centres))
    np.testing.assert_allclose(view.lookup(centres * 0.99), coarse.lookup(centres * 0.99), atol=1e-12)
    assert targets(view, problem, 1.0, (0.0, 0.0), 0.3, 1, 0.0)
    fine = RiskMap(np.zeros((80, 80)), (-4.0, -4.0), 0.1)
    assert landing_view(fine, problem.box) is fine
    far = RiskMap(np.zeros((8, 8)), (100.0, 100.0), 0.1)
    assert landing_view(far, problem.box) is far
