"""Keep-out volumes in a plan request: judged against the state, and their ground footprints made unsafe.

A request's volumes (:class:`~difftraj_ros.vehicle.problem.KeepOut`) reach the planner beside the risk map.
A state inside one cannot be planned from (unknown is unsafe: refuse, say which). Where a volume meets
the ground no site is admissible, so :func:`mask_footprints` raises the risk of every map cell whose
footprint may touch it to 1: every site selection then skips those cells as it skips risky ground, and
the SCvx problems the planner builds (``Problem(keep_outs=...)``) never have a landing site inside a
volume. :func:`with_keep_outs` gives the plan's template problem its volumes (moving its placeholder site,
which no selection lands at, off a volume's footprint when it lies on one).
"""

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.core.risk_map import RiskMap


def keep_out_problems(state, keep_outs):
    """Why ``state (14,)`` cannot be planned from with ``keep_outs``: one line per volume holding it."""
    position = np.asarray(state, dtype=float)[L.R]
    return [f"the state's position {np.round(position, 3).tolist()} lies inside keep-out {i} (center "
            f"{list(volume.center)}, semi-axes {list(volume.semi_axes)})"
            for i, volume in enumerate(keep_outs) if volume.level(position) <= 1.0]


def mask_footprints(risk_map, keep_outs):
    """``risk_map`` with risk 1 in every cell whose center lies within half a cell diagonal of a volume's
    section at the ground (z = 0); the map itself when no volume reaches the ground."""
    xs, ys = risk_map.cell_centers()
    x, y = np.meshgrid(xs, ys)   # (H, W), row = y
    risk = np.array(risk_map.risk)
    reach = 0.5 * np.sqrt(2.0) * risk_map.resolution
    for volume in keep_outs:
        (cx, cy, cz), (a, b, c) = volume.center, volume.semi_axes
        height = 1.0 - (cz / c) ** 2   # the ground section: ((x − cx)/a)² + ((y − cy)/b)² ≤ height
        if height <= 0.0:
            continue
        scale = np.sqrt(height)
        inside = ((x - cx) / (a * scale + reach)) ** 2 + ((y - cy) / (b * scale + reach)) ** 2 <= 1.0
        risk[inside] = 1.0
    if np.array_equal(risk, risk_map.risk):
        return risk_map
    return RiskMap(risk, risk_map.origin, risk_map.resolution, risk_map.unknown_risk)


def with_keep_outs(problem, keep_outs):
    """``problem`` (a fixed-site template) with ``keep_outs``; its site, if inside a volume's ground section,
    moved to the first of the landing box's corners and center that lies outside every volume."""
    if not keep_outs:
        return problem
    box = problem.box
    options = [tuple(problem.landing_site), ((box.x_min + box.x_max) / 2, (box.y_min + box.y_max) / 2),
               (box.x_min, box.y_min), (box.x_max, box.y_max), (box.x_min, box.y_max), (box.x_max, box.y_min)]
    outside = [site for site in options if all(volume.level((*site, 0.0)) > 1.0 for volume in keep_outs)]
    if not outside:   # the whole box's corners covered: refused by Problem, naming the volume
        return problem.replace(keep_outs=tuple(keep_outs))
    return problem.replace(landing_site=outside[0], keep_outs=tuple(keep_outs))
