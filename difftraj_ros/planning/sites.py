"""Landing targets on a risk map: admissible cells and the safe boxes a refinement may land in.

A cell is *admissible* for a problem when its risk is at most the threshold, it lies in the landing
box, and (with a glideslope) the start is inside its cone (:func:`~difftraj_ros.planning.ranking.reachable`).

A :class:`Target` is an admissible cell, the *anchor*, with a box that has the anchor's center as
one corner and extends up to ``width`` away from the preferred point (the free-site optimum: the
cheapest divert) on both axes, shrunk until every cell center in it is admissible. Any point of the
box then lies in the convex hull of admissible cell centers, so its bilinear risk is admissible too,
and SCvx may move the site freely inside it (a free-site ``Problem`` with that ``landing_box``): the
refined site is at least as cheap as the anchor, which is the baseline's fixed site, and a free site
converges where a fixed one may cycle. Targets are ordered by the anchor's distance from the
preferred point. Positions in m (non-dimensional), ``(x, y)``.
"""

import math
from dataclasses import dataclass

import numpy as np

from difftraj_ros.core.risk_map import RESOLUTION_RANGE, RiskMap, cell_centers
from difftraj_ros.planning.ranking import reachable_cells

LANDING_CELLS = 80   # cells across the landing box when a map has no cell centre in it (Table 3's 80)


@dataclass(frozen=True)
class Target:
    """An admissible ``anchor (2,)`` cell center, the safe ``box`` (``x_min, x_max, y_min, y_max``) with
    the anchor as a corner, and the anchor's ``distance`` from the preferred point."""

    anchor: np.ndarray
    box: tuple
    distance: float

    @property
    def fixed(self):
        """True when the box is the anchor alone (then the site is fixed there)."""
        return self.box[0] == self.box[1] and self.box[2] == self.box[3]


def landing_view(risk_map, box):
    """The map sites are selected on, for the landing ``box`` (a :class:`~difftraj_ros.core.geometry.LandingBox`):
    ``risk_map`` itself when a cell centre lies in the box. Otherwise, where it overlaps the box, its bilinear
    risk sampled on :data:`LANDING_CELLS` cells across the overlap (a map whose cells are larger than the box,
    one cell of 1e9 m, offers no cell centre to land on; inside one cell the resampling is exact, bilinear
    interpolation reproduces a bilinear function). A map off the box is returned as it is."""
    xs, ys = risk_map.cell_centers()
    if np.any((xs >= box.x_min) & (xs <= box.x_max)) and np.any((ys >= box.y_min) & (ys <= box.y_max)):
        return risk_map
    x_min, x_max, y_min, y_max = risk_map.extent
    low = np.array([max(x_min, box.x_min), max(y_min, box.y_min)])
    size = np.array([min(x_max, box.x_max), min(y_max, box.y_max)]) - low
    if np.any(size <= 0.0):
        return risk_map
    resolution = max(float(size.max()) / LANDING_CELLS, RESOLUTION_RANGE[0])
    shape = tuple(max(1, math.ceil(extent / resolution - 1e-9)) for extent in size[::-1])
    xs, ys = cell_centers(low, resolution, shape)
    risk = risk_map.lookup(np.stack(np.meshgrid(xs, ys), axis=-1))
    return RiskMap(risk, low, resolution, risk_map.unknown_risk)


def admissible_cells(risk_map, problem, threshold):
    """``(cells (H, W, 2), ok (H, W) bool)``: cell centers and which are admissible (module docstring)."""
    cells, ok = reachable_cells(risk_map, problem)
    return cells, ok & (risk_map.risk <= threshold)


def _corner_box(ok, cells, i, j, di, dj, n):
    """The largest ``m ≤ n`` such that the (m+1)² cells from ``(i, j)`` in directions ``(di, dj)`` are all
    ok (and on the map), and that box ``(x_min, x_max, y_min, y_max)``. Grown one row and column at a
    time (a block is ok only if every smaller one is), so the work is bounded by the map's cells."""
    H, W = ok.shape
    m = 0
    while m < n:
        row, col = i + di * (m + 1), j + dj * (m + 1)
        if not (0 <= row < H and 0 <= col < W):
            break
        rows, cols = slice(min(i, row), max(i, row) + 1), slice(min(j, col), max(j, col) + 1)
        if not (ok[row, cols].all() and ok[rows, col].all()):
            break
        m += 1
    corner = cells[i + di * m, j + dj * m]
    x, y = sorted((cells[i, j, 0], corner[0])), sorted((cells[i, j, 1], corner[1]))
    return (float(x[0]), float(x[1]), float(y[0]), float(y[1]))


def _cells_within(width, risk_map):
    """``width`` (m) in whole cells, at most the map's longer side (the loops over it stay bounded by the map)."""
    return int(min(round(width / risk_map.resolution), max(risk_map.risk.shape)))


def targets(risk_map, problem, threshold, preferred, width, count, spacing):
    """Up to ``count`` :class:`Target` s whose anchors are the admissible cells nearest to
    ``preferred (2,)``, at least ``spacing`` apart (m); boxes up to ``width`` (m; 0: fixed sites)."""
    cells, ok = admissible_cells(risk_map, problem, threshold)
    preferred = np.asarray(preferred, dtype=float)
    distance = np.where(ok, np.hypot(cells[..., 0] - preferred[0], cells[..., 1] - preferred[1]), np.inf)
    n = _cells_within(width, risk_map)
    chosen = []
    while len(chosen) < count:   # the nearest cell left, then every cell within `spacing` of it is out
        i, j = np.unravel_index(int(np.argmin(distance)), ok.shape)
        if not np.isfinite(distance[i, j]):
            break
        anchor = cells[i, j].copy()
        away = np.where(anchor >= preferred, 1, -1)   # (x, y) directions away from the preferred point
        chosen.append(Target(anchor, _corner_box(ok, cells, i, j, int(away[1]), int(away[0]), n),
                             float(distance[i, j])))
        distance[np.hypot(cells[..., 0] - anchor[0], cells[..., 1] - anchor[1]) < spacing] = np.inf
        distance[i, j] = np.inf
    return chosen


def safe_box(risk_map, problem, threshold, site, width):
    """The :class:`Target` around ``site (2,)``: its anchor the admissible cell nearest to it, its box the
    largest square of cells centred on the anchor, up to ``width`` (m) wide, whose every cell is admissible
    (a fixed site when even the first ring is not), then grown side by side (:func:`_grown`) while every cell
    stays admissible and neither side passes ``width``. None when no cell is admissible. The refinement of a
    candidate landing at ``site`` moves it freely inside (module docstring: any point of such a box is
    admissible).

    Why grown: a sample steered onto the rim of a small safe area has a square of one or two cells, and the
    cheapest site of the area may lie a few cells inwards (a 0.5 m safe disc around the free-site optimum:
    the planner's t_f was 1.037 of SCvx's to the optimum, about 4 % per 0.1 m off it)."""
    cells, ok = admissible_cells(risk_map, problem, threshold)
    site = np.asarray(site, dtype=float)
    distance = np.where(ok, np.hypot(cells[..., 0] - site[0], cells[..., 1] - site[1]), np.inf)
    flat = int(np.argmin(distance))
    if not np.isfinite(distance.flat[flat]):
        return None
    i, j = np.unravel_index(flat, ok.shape)
    H, W = ok.shape
    half = 0
    for m in range(1, _cells_within(width / 2, risk_map) + 1):
        if i - m < 0 or j - m < 0 or i + m >= H or j + m >= W or not ok[i - m:i + m + 1, j - m:j + m + 1].all():
            break
        half = m
    rows, cols = _grown(ok, [i - half, i + half], [j - half, j + half], 2 * _cells_within(width / 2, risk_map))
    lo, hi = cells[rows[0], cols[0]], cells[rows[1], cols[1]]
    box = (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))
    return Target(cells[i, j].copy(), box, float(distance.flat[flat]))


def _grown(ok, rows, cols, span):
    """The cell rectangle ``rows = [first, last]``, ``cols = [first, last]`` of ``ok (H, W)`` (every cell
    admissible) grown one row or column at a time on any side whose new cells are all admissible, until no
    side can grow or both spans reach ``span`` cells. At most ``2 (H + W)`` growth steps."""
    H, W = ok.shape
    grown = True
    while grown:
        grown = False
        if rows[1] - rows[0] < span:
            if rows[0] > 0 and ok[rows[0] - 1, cols[0]:cols[1] + 1].all():
                rows[0], grown = rows[0] - 1, True
            if rows[1] - rows[0] < span and rows[1] + 1 < H and ok[rows[1] + 1, cols[0]:cols[1] + 1].all():
                rows[1], grown = rows[1] + 1, True
        if cols[1] - cols[0] < span:
            if cols[0] > 0 and ok[rows[0]:rows[1] + 1, cols[0] - 1].all():
                cols[0], grown = cols[0] - 1, True
            if cols[1] - cols[0] < span and cols[1] + 1 < W and ok[rows[0]:rows[1] + 1, cols[1] + 1].all():
                cols[1], grown = cols[1] + 1, True
    return rows, cols
