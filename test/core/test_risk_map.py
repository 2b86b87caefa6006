"""Risk maps: Algorithm 1 against hand-computed values, bilinear lookup, files and bad inputs."""

import json
import math

import numpy as np
import pytest
import torch

from difftraj_ros.composition.energies import risk_lookup
from difftraj_ros.core.risk_map import (
    RESOLUTION_RANGE,
    Ellipse,
    RiskMap,
    load_obstacles,
    load_risk_map,
    random_obstacle_field,
)
from difftraj_ros.core.validation import ConfigError


def hand_risk(x, y, a, b, h, k, alpha, sigma):
    """Algorithm 1's per-obstacle risk at one point, written out with math."""
    x_rot = (x - h) * math.cos(alpha) + (y - k) * math.sin(alpha)
    y_rot = -(x - h) * math.sin(alpha) + (y - k) * math.cos(alpha)
    ellipse_eq = (x_rot / a) ** 2 + (y_rot / b) ** 2
    if ellipse_eq <= 1:
        return 1.0
    return math.exp(-(math.sqrt(ellipse_eq) - 1) ** 2 / (2 * sigma**2))


@pytest.fixture
def random_map():
    """A 5×7 map of random values, origin (−1, 2), 0.25 m cells."""
    return RiskMap(np.random.default_rng(3).uniform(size=(5, 7)), (-1.0, 2.0), 0.25)


# --- Algorithm 1 -------------------------------------------------------------------------------

def test_table3_grid_is_80_cells_centered_symmetrically():
    risk_map = RiskMap.from_obstacles([])
    xs, ys = risk_map.cell_centers()
    assert risk_map.risk.shape == (80, 80)
    assert risk_map.origin.tolist() == [-4.0, -4.0] and risk_map.resolution == 0.1
    np.testing.assert_allclose(xs[[0, -1]], [-3.95, 3.95])
    np.testing.assert_allclose(ys, xs)


def test_no_obstacles_give_an_all_zero_map():
    assert not RiskMap.from_obstacles([]).risk.any()


def test_circle_matches_algorithm_1():
    # One row of cells centered at x = 0.5, 1.5, 2.5 (y = 0.5); unit circle at (1, 0.5): the
    # first two centers are inside, the third lies 0.5 outside → exp(−0.5²/(2·0.5²)) = exp(−0.5).
    circle = Ellipse(a=1.0, b=1.0, h=1.0, k=0.5, alpha=0.0)
    risk_map = RiskMap.from_obstacles([circle], x_range=(0, 3), y_range=(0, 1), resolution=1.0, sigma=0.5)
    np.testing.assert_allclose(risk_map.risk, [[1.0, 1.0, math.exp(-0.5)]], rtol=1e-12)
    # σ = 0.25 at the same distance: exp(−0.5²/(2·0.25²)) = exp(−2).
    narrow = RiskMap.from_obstacles([circle], x_range=(0, 3), y_range=(0, 1), resolution=1.0, sigma=0.25)
    assert narrow.risk[0, 2] == pytest.approx(math.exp(-2.0), rel=1e-12)


def test_rotated_ellipse_matches_algorithm_1():
    # a = 2 along 45°, b = 0.5, centered at 0; cell centers at −1, 0, 1 in x and y.
    # (1, 1) and (−1, −1) lie on the long axis (inside); (1, −1) and (−1, 1) on the short axis
    # at √2 = 2.83·b: ellipse_eq = 8; the axis-aligned neighbours have ellipse_eq = 2.125.
    ellipse = Ellipse(a=2.0, b=0.5, h=0.0, k=0.0, alpha=math.radians(45.0))
    risk_map = RiskMap.from_obstacles([ellipse], x_range=(-1.5, 1.5), y_range=(-1.5, 1.5), resolution=1.0, sigma=0.5)
    side = math.exp(-(math.sqrt(2.125) - 1) ** 2 / 0.5)
    across = math.exp(-(math.sqrt(8.0) - 1) ** 2 / 0.5)
    expected = [[1.0, side, across],    # y = −1: x = −1, 0, 1
                [side, 1.0, side],      # y = 0
                [across, side, 1.0]]    # y = 1
    np.testing.assert_allclose(risk_map.risk, expected, rtol=1e-12)


def test_arbitrary_ellipse_matches_hand_formula_at_every_cell():
    params = {"a": 0.7, "b": 0.3, "h": 0.2, "k": -0.4, "alpha": math.radians(-110.0)}
    risk_map = RiskMap.from_obstacles([Ellipse(**params)], x_range=(-1, 1), y_range=(-1.5, 1), resolution=0.25,
                                      sigma=0.4)
    xs, ys = risk_map.cell_centers()
    expected = np.array([[hand_risk(x, y, sigma=0.4, **params) for x in xs] for y in ys])
    assert risk_map.risk.shape == (10, 8)
    assert expected.max() == 1.0
    np.testing.assert_allclose(risk_map.risk, expected, rtol=1e-12)


def test_overlapping_obstacles_add_then_normalize():
    # Unit circles at x = 1 and x = 3, cell centers at 0.5 … 3.5: each cell gets 1 from the
    # near circle and exp(−0.5) or exp(−4.5) from the far one; the maximum is 1 + exp(−0.5).
    circles = [Ellipse(1.0, 1.0, 1.0, 0.5, 0.0), Ellipse(1.0, 1.0, 3.0, 0.5, 0.0)]
    risk_map = RiskMap.from_obstacles(circles, x_range=(0, 4), y_range=(0, 1), resolution=1.0, sigma=0.5)
    near, far = 1 + math.exp(-0.5), 1 + math.exp(-4.5)
    np.testing.assert_allclose(risk_map.risk, [[far / near, 1.0, 1.0, far / near]], rtol=1e-12)


# --- lookup ------------------------------------------------------------------------------------

def test_lookup_is_exact_at_cell_centers(random_map):
    xs, ys = random_map.cell_centers()
    centers = np.stack(np.meshgrid(xs, ys), axis=-1)
    np.testing.assert_allclose(random_map.lookup(centers), random_map.risk, rtol=0, atol=1e-15)


def test_lookup_is_linear_between_neighbouring_centers(random_map):
    xs, ys = random_map.cell_centers()
    r = random_map.risk
    for t in (0.0, 0.2, 0.5, 0.9):
        along_x = random_map.lookup([xs[3] + t * 0.25, ys[2]])
        along_y = random_map.lookup([xs[3], ys[2] + t * 0.25])
        assert along_x == pytest.approx((1 - t) * r[2, 3] + t * r[2, 4], abs=1e-14)
        assert along_y == pytest.approx((1 - t) * r[2, 3] + t * r[3, 3], abs=1e-14)
    middle = random_map.lookup([xs[3] + 0.125, ys[2] + 0.125])
    assert middle == pytest.approx(r[2:4, 3:5].mean(), abs=1e-14)


def test_lookup_clamps_only_within_the_border_cells(random_map):
    xs, ys = random_map.cell_centers()
    half = 0.49 * random_map.resolution   # the outer half of a border cell: still mapped
    assert random_map.lookup([xs[0] - half, ys[1]]) == pytest.approx(random_map.risk[1, 0])
    assert random_map.lookup([xs[-1] + half, ys[-1] + half]) == pytest.approx(random_map.risk[-1, -1])


def test_terrain_outside_the_map_is_unknown_never_the_edge_value(random_map):
    xs, ys = random_map.cell_centers()
    outside = [[xs[0] - 10.0, ys[1]], [xs[-1] + 1000.0, ys[0]], [xs[3], ys[-1] + np.inf], [1e300, -1e300]]
    assert not random_map.contains(outside).any()
    np.testing.assert_array_equal(random_map.lookup(outside), 1.0)
    lenient = RiskMap(random_map.risk, random_map.origin, random_map.resolution, unknown_risk=0.3)
    np.testing.assert_array_equal(lenient.lookup(outside), 0.3)
    np.testing.assert_array_equal(risk_lookup(lenient, torch.tensor(outside[:2], dtype=torch.float64)), 0.3)
    with pytest.raises(ConfigError, match="unknown_risk"):
        RiskMap(random_map.risk, random_map.origin, random_map.resolution, unknown_risk=1.5)


def test_unknown_occupancy_cells_take_the_unknown_risk():
    grid = RiskMap.from_occupancy_grid(2, 1, 1.0, 0.0, 0.0, [-1, 40], unknown_risk=0.7)
    np.testing.assert_allclose(grid.risk, [[0.7, 0.4]])
    assert grid.unknown_risk == 0.7 and grid.lookup([5.0, 0.5]) == 0.7


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_torch_lookup_equals_numpy_lookup(random_map, dtype):
    points = np.random.default_rng(4).uniform([-1.5, 1.5], [1.2, 3.6], size=(6, 9, 2))  # some outside
    values = risk_lookup(random_map, torch.tensor(points, dtype=dtype))
    assert values.shape == (6, 9) and values.dtype == dtype
    tolerance = 1e-6 if dtype == torch.float32 else 1e-14
    np.testing.assert_allclose(values.numpy(), random_map.lookup(points), rtol=0, atol=tolerance)


def test_torch_lookup_gradient_matches_finite_differences(random_map):
    # Interior points off the cell-center lines, where the interpolant is smooth.
    points = torch.tensor([[-0.6, 2.3], [0.1, 2.85], [0.55, 3.05]], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda p: risk_lookup(random_map, p), (points,), eps=1e-6, atol=1e-8)


def test_torch_lookup_propagates_nan(random_map):
    values = risk_lookup(random_map, torch.tensor([[math.nan, 2.5], [0.0, 2.5]]))
    assert math.isnan(values[0]) and math.isfinite(values[1])


def test_lookup_rejects_bad_points(random_map):
    with pytest.raises(ValueError, match=r"\(\.\.\., 2\)"):
        random_map.lookup([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="NaN"):
        random_map.lookup([math.nan, 2.5])
    with pytest.raises(TypeError, match="floating"):
        risk_lookup(random_map, torch.tensor([[0, 2]]))


# --- files and OccupancyGrid -------------------------------------------------------------------

def test_npz_round_trip(random_map, tmp_path):
    path = tmp_path / "map.npz"
    random_map.save(path)
    loaded = load_risk_map(path)
    np.testing.assert_array_equal(loaded.risk, random_map.risk)
    np.testing.assert_array_equal(loaded.origin, random_map.origin)
    assert loaded.resolution == random_map.resolution


def test_occupancy_grid_round_trip(random_map):
    grid = random_map.to_occupancy_grid()
    assert (grid["width"], grid["height"]) == (7, 5)
    assert (grid["origin_x"], grid["origin_y"], grid["resolution"]) == (-1.0, 2.0, 0.25)
    assert all(isinstance(value, int) and 0 <= value <= 100 for value in grid["data"])
    assert grid["data"][2 * 7 + 4] == round(100 * random_map.risk[2, 4])  # row-major, row = y index
    back = RiskMap.from_occupancy_grid(**grid)
    assert np.abs(back.risk - random_map.risk).max() <= 0.005
    np.testing.assert_array_equal(back.origin, random_map.origin)


def test_occupancy_grid_unknown_cells_are_maximal_risk():
    back = RiskMap.from_occupancy_grid(3, 2, 0.5, 0.0, 0.0, [0, -1, 50, 100, 25, -1])
    np.testing.assert_allclose(back.risk, [[0.0, 1.0, 0.5], [1.0, 0.25, 1.0]])


def test_obstacle_json_round_trip(tmp_path):
    obstacles = random_obstacle_field(11)
    path = tmp_path / "field.json"
    path.write_text(json.dumps([obstacle.to_mapping() for obstacle in obstacles]))
    assert set(json.loads(path.read_text())[0]) == {"a", "b", "h", "k", "alpha_deg"}
    loaded = load_obstacles(path)
    assert len(loaded) == len(obstacles)
    for got, want in zip(loaded, obstacles):
        for name in ("a", "b", "h", "k", "alpha"):
            assert getattr(got, name) == pytest.approx(getattr(want, name), rel=1e-14, abs=1e-15)
    np.testing.assert_allclose(load_risk_map(path).risk, RiskMap.from_obstacles(obstacles).risk, atol=1e-12)


def test_random_obstacle_field_is_seeded_and_within_ranges():
    assert random_obstacle_field(5) == random_obstacle_field(np.random.default_rng(5))
    fields = [random_obstacle_field(seed) for seed in range(30)]
    assert {len(field) for field in fields} <= set(range(2, 7)) and len({len(field) for field in fields}) > 1
    for obstacle in (obstacle for field in fields for obstacle in field):
        assert 0.3 <= obstacle.a <= 1.5 and 0.3 <= obstacle.b <= 1.5
        assert -4 <= obstacle.h <= 4 and -4 <= obstacle.k <= 4 and 0 <= obstacle.alpha < math.pi


# --- bad inputs --------------------------------------------------------------------------------

@pytest.mark.parametrize("risk, origin, resolution, message", [
    ([[0.1, math.nan]], (0, 0), 0.1, "non-finite"),
    ([[0.1, math.inf]], (0, 0), 0.1, "non-finite"),
    ([[0.1, 1.5]], (0, 0), 0.1, r"\[0, 1\]"),
    ([[-0.1, 0.5]], (0, 0), 0.1, r"\[0, 1\]"),
    (np.zeros((0, 4)), (0, 0), 0.1, "zero-size"),
    ([0.1, 0.2], (0, 0), 0.1, r"\(H, W\)"),
    ([[0.1]], (0, 0, 0), 0.1, "origin"),
    ([[0.1]], (0, 0), 0.0, "resolution"),
    ([[0.1]], (0, 0), -1.0, "resolution"),
    (np.zeros((256, 256)), (0, 0), 1e-9, r"resolution: 1e-09 m is outside the physical range"),
    (np.zeros((80, 80)), (0, 0), 1.4e-45, "outside the physical range"),
    (np.zeros((2, 2)), (0, 0), 1e10, "outside the physical range"),
    ([[0.1]], (-2e12, 0), 1.0, r"origin: .* reaches past ±1e\+12 m"),
    (np.zeros((3, 2000)), (0, 0), 1e9, "reaches past"),
])
def test_bad_risk_maps_are_rejected(risk, origin, resolution, message):
    with pytest.raises(ConfigError, match=message):
        RiskMap(risk, origin, resolution)


@pytest.mark.parametrize("resolution", RESOLUTION_RANGE)
def test_the_ends_of_the_physical_range_are_maps(resolution):
    assert RiskMap(np.zeros((81, 81)), (-40.5 * resolution, -40.5 * resolution), resolution).contains([0.0, 0.0])


def test_bad_grids_and_obstacles_are_rejected():
    with pytest.raises(ConfigError, match="zero-size"):
        RiskMap.from_obstacles([], x_range=(0, 0.04), resolution=0.1)
    with pytest.raises(ConfigError, match="sigma"):
        RiskMap.from_obstacles([], sigma=0.0)
    with pytest.raises(ConfigError, match="^a:"):
        Ellipse(a=0.0, b=1.0, h=0.0, k=0.0, alpha=0.0)
    with pytest.raises(ConfigError, match="^h:"):
        Ellipse(a=1.0, b=1.0, h=math.nan, k=0.0, alpha=0.0)


@pytest.mark.parametrize("width, height, data, message", [
    (0, 1, [], "zero-size"),
    (2, 1, [0, 101], "-1..100"),
    (2, 1, [0, -2], "-1..100"),
    (2, 1, [0, 50.5], "integers"),
    (2, 2, [0, 1, 2], "width·height = 4"),
])
def test_bad_occupancy_grids_are_rejected(width, height, data, message):
    with pytest.raises(ConfigError, match=message):
        RiskMap.from_occupancy_grid(width, height, 0.1, 0.0, 0.0, data)


@pytest.mark.parametrize("content, message", [
    ('{"a": 1}', "JSON list"),
    ('[{"a": 1, "b": 1, "h": 0, "k": 0}]', r"\[0\]: missing required key 'alpha_deg'"),
    ('[{"a": 1, "b": 1, "h": 0, "k": 0, "alpha_deg": 0, "c": 1}]', "unknown key 'c'"),
    ('[{"a": 1, "b": 1, "h": 0, "k": 0, "alpha_deg": 0}, {"a": -1, "b": 1, "h": 0, "k": 0, "alpha_deg": 0}]',
     r"\[1\]: a: must lie in"),
    ('[{"a": 1,', "malformed JSON"),
])
def test_bad_obstacle_files_are_rejected(tmp_path, content, message):
    path = tmp_path / "field.json"
    path.write_text(content)
    with pytest.raises(ConfigError, match=message):
        load_risk_map(path)


def test_bad_risk_map_files_are_rejected(tmp_path):
    no_origin = tmp_path / "no_origin.npz"
    np.savez(no_origin, risk=np.zeros((2, 2)), resolution=0.1)
    with pytest.raises(ConfigError, match=r"no_origin.npz: missing array\(s\) \['origin'\]"):
        load_risk_map(no_origin)
    nan_map = tmp_path / "nan.npz"
    np.savez(nan_map, risk=np.full((2, 2), math.nan), origin=[0.0, 0.0], resolution=0.1)
    with pytest.raises(ConfigError, match="nan.npz: risk: 4 non-finite"):
        load_risk_map(nan_map)
    not_npz = tmp_path / "garbage.npz"
    not_npz.write_text("not an archive")
    with pytest.raises(ConfigError, match="garbage.npz: cannot read"):
        load_risk_map(not_npz)
    with pytest.raises(ConfigError, match="expected .npz"):
        load_risk_map(tmp_path / "map.png")
