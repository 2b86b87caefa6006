"""Landing-box and glideslope geometry shared by the solver checks, the planner and the studies.

Positions are non-dimensional, inertial frame, z up (:mod:`difftraj_ros.core.layout`). The
glideslope cone with apex at the landing point ``r_K`` holds the trajectory where
``tan(γ) ‖r_xy − r_K,xy‖ ≤ r_z − r_K,z`` (γ from the horizontal, as the paper's Eq. glideslope).
"""

from typing import NamedTuple

import numpy as np


class LandingBox(NamedTuple):
    """Admissible landing sites ``x_min ≤ x ≤ x_max``, ``y_min ≤ y ≤ y_max``."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float

    def contains(self, xy):
        """``(..., 2) -> (...)`` bool: inside or on the edge (NaN is outside)."""
        xy = np.asarray(xy, dtype=float)
        x, y = xy[..., 0], xy[..., 1]
        return (x >= self.x_min) & (x <= self.x_max) & (y >= self.y_min) & (y <= self.y_max)

    def clip(self, xy):
        """``(..., 2)`` moved to the nearest point of the box."""
        return np.clip(np.asarray(xy, dtype=float), [self.x_min, self.y_min], [self.x_max, self.y_max])

    def excess(self, xy):
        """``(..., 2) -> (...)``: distance outside the box along the worse axis (0 inside)."""
        xy = np.asarray(xy, dtype=float)
        return np.abs(xy - self.clip(xy)).max(axis=-1)


def glideslope_excess(points, apex, tan_glideslope):
    """``tan(γ) ‖p_xy − a_xy‖ − (p_z − a_z)`` for ``points (..., 3)`` and ``apex (..., 3)``:
    positive where a point lies outside the cone with its apex at ``apex``."""
    relative = np.asarray(points, dtype=float) - np.asarray(apex, dtype=float)
    return tan_glideslope * np.linalg.norm(relative[..., 0:2], axis=-1) - relative[..., 2]
