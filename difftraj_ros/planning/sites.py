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

from dataclasses import dataclass

import numpy as np

from difftraj_ros.planning.ranking import reachable_cells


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


def admissible_cells(risk_map, problem, threshold):
    """``(cells (H, W, 2), ok (H, W) bool)``: cell centers and which are admissible (module docstring)."""
    cells, ok = reachable_cells(risk_map, problem)
    return cells, ok & (risk_map.risk <= threshold)


def _corner_box(ok, cells, i, j, di, dj, n):
    """The largest ``m ≤ n`` such that the (m+1)² cells from ``(i, j)`` in directions ``(di, dj)`` are all
    ok (and on the map), and that box ``(x_min, x_max, y_min, y_max)``."""
    H, W = ok.shape
    for m in range(n, 0, -1):
        rows = np.arange(i, i + di * m + di, di)
        cols = np.arange(j, j + dj * m + dj, dj)
        if rows.min() >= 0 and rows.max() < H and cols.min() >= 0 and cols.max() < W and ok[np.ix_(rows, cols)].all():
            corner = cells[i + di * m, j + dj * m]
            x, y = sorted((cells[i, j, 0], corner[0])), sorted((cells[i, j, 1], corner[1]))
            return (float(x[0]), float(x[1]), float(y[0]), float(y[1]))
    x, y = cells[i, j]
    return (float(x), float(x), float(y), float(y))


def targets(risk_map, problem, threshold, preferred, width, count, spacing):
    """Up to ``count`` :class:`Target` s whose anchors are the admissible cells nearest to
    ``preferred (2,)``, at least ``spacing`` apart (m); boxes up to ``width`` (m; 0: fixed sites)."""
    cells, ok = admissible_cells(risk_map, problem, threshold)
    preferred = np.asarray(preferred, dtype=float)
    distance = np.where(ok, np.hypot(cells[..., 0] - preferred[0], cells[..., 1] - preferred[1]), np.inf)
    n = int(round(width / risk_map.resolution))
    chosen = []
    for flat in np.argsort(distance, axis=None, kind="stable"):
        if not np.isfinite(distance.flat[flat]) or len(chosen) == count:
            break
        i, j = np.unravel_index(flat, ok.shape)
        anchor = cells[i, j]
        if any(np.linalg.norm(anchor - other.anchor) < spacing for other in chosen):
            continue
        away = np.where(anchor >= preferred, 1, -1)   # (x, y) directions away from the preferred point
        box = _corner_box(ok, cells, i, j, int(away[1]), int(away[0]), n)
        chosen.append(Target(anchor.copy(), box, float(distance.flat[flat])))
    return chosen


def safe_box(risk_map, problem, threshold, site, width):
    """The :class:`Target` around ``site (2,)``: its anchor the admissible cell nearest to it, its box the
    largest square of cells centred on the anchor, up to ``width`` (m) wide, whose every cell is admissible
    (a fixed site when even the first ring is not). None when no cell is admissible. The refinement of a
    candidate landing at ``site`` moves it freely inside (module docstring: any point of such a box is
    admissible)."""
    cells, ok = admissible_cells(risk_map, problem, threshold)
    site = np.asarray(site, dtype=float)
    distance = np.where(ok, np.hypot(cells[..., 0] - site[0], cells[..., 1] - site[1]), np.inf)
    flat = int(np.argmin(distance))
    if not np.isfinite(distance.flat[flat]):
        return None
    i, j = np.unravel_index(flat, ok.shape)
    H, W = ok.shape
    half = 0
    for m in range(1, int(round(width / (2 * risk_map.resolution))) + 1):
        if i - m < 0 or j - m < 0 or i + m >= H or j + m >= W or not ok[i - m:i + m + 1, j - m:j + m + 1].all():
            break
        half = m
    lo, hi = cells[i - half, j - half], cells[i + half, j + half]
    box = (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))
    return Target(cells[i, j].copy(), box, float(distance.flat[flat]))
