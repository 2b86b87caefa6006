"""Initial guesses that pass a keep-out volume on a chosen side, and the side a trajectory took.

SCvx started from the straight line (:func:`~difftraj_ros.scvx.solver.straight_line_guess`) falls into
whichever way around a volume the line suggests. A multi-start tries the others: the straight line bent
sideways, left or right of the volume, by a smooth bump that peaks where the line passes closest to the
volume's center, far enough that the bent line clears the volume by :data:`CLEARANCE` of its semi-axis
there. Left and right are seen looking along the line's horizontal direction from the start.
"""

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.scvx.keep_outs import constrained_points
from difftraj_ros.scvx.solver import straight_line_guess

SIDES = {"left": 1.0, "right": -1.0}
CLEARANCE = 1.3   # the bent line passes at this multiple of the semi-axis beside the volume
CLASSES = ("left", "right", "over", "through")


def lateral_direction(problem, trajectory):
    """The unit horizontal vector ``(3,)`` to the left of the horizontal path from the start to the touchdown
    of ``trajectory (K, ≥3)`` (x if the path is vertical)."""
    path = trajectory[-1, 0:2] - np.asarray(problem.r0[:2])
    length = float(np.linalg.norm(path))
    if length < 1e-9:
        return np.array([1.0, 0.0, 0.0])
    return np.array([-path[1] / length, path[0] / length, 0.0])


def _bump(s, peak):
    """``(value (K,), d value / ds (K,))``: from 0 at both ends (flat there) to 1 at ``peak`` in (0, 1),
    ``sin²`` on each side."""
    rise, fall = s / peak, (1.0 - s) / (1.0 - peak)
    value = np.where(s <= peak, np.sin(0.5 * np.pi * rise) ** 2, np.sin(0.5 * np.pi * fall) ** 2)
    slope = np.where(s <= peak, np.sin(np.pi * rise) * np.pi / (2 * peak),
                     -np.sin(np.pi * fall) * np.pi / (2 * (1.0 - peak)))
    return value, slope


def detour_guess(problem, volume, side, t_f=None):
    """``(trajectory (K, 17), t_f)``: the straight-line guess bent to ``side`` ("left" or "right", :data:`SIDES`)
    of ``volume`` (a :class:`~difftraj_ros.vehicle.problem.KeepOut`); velocities follow the bend."""
    guess, t_f = straight_line_guess(problem, t_f)
    K = problem.K
    s = np.linspace(0.0, 1.0, K)
    closest = int(np.argmin(volume.level(guess[:, L.R])))
    peak = float(np.clip(s[closest], 1.0 / (K - 1), 1.0 - 1.0 / (K - 1)))
    left = lateral_direction(problem, guess)
    direction = SIDES[side] * left
    reach = 1.0 / float(np.linalg.norm(direction / volume.semi_axes))   # the semi-axis along the bend
    offset = float((guess[closest, L.R] - np.asarray(volume.center)) @ direction)
    depth = max(0.0, CLEARANCE * reach - offset)
    bump, slope = _bump(s, peak)
    guess[:, L.R] += depth * bump[:, None] * direction
    guess[:, L.V] += depth * (slope / t_f)[:, None] * direction
    return guess, t_f


def passage_class(problem, volume, trajectory, t_f=None):
    """Which way ``trajectory (K, ≥3)`` passes ``volume`` (:data:`CLASSES`): where its node polyline crosses
    the vertical plane through the volume's center across the path from the start to the touchdown, "left" or
    "right" of the volume's width there (looking along the path), else "over" above the volume or "through"
    it; the node nearest that plane decides when the polyline does not cross it. With ``t_f`` the polyline
    also runs through the interval midpoints of :func:`~difftraj_ros.scvx.keep_outs.constrained_points`
    (closer to the flight than the chords between nodes)."""
    positions = trajectory[:, L.R]
    if t_f is not None:
        K, points = len(trajectory), constrained_points(trajectory[:, :L.STATE_DIM], t_f)
        positions = np.insert(points[:K], np.arange(1, K), points[K:], axis=0)
    left = lateral_direction(problem, trajectory)
    along = np.cross(left, [0.0, 0.0, 1.0])   # the horizontal path direction
    relative = positions - np.asarray(volume.center)
    distance = relative @ along
    crossings = np.nonzero(np.diff(np.sign(distance)) != 0)[0]
    if len(crossings):
        k = int(crossings[0])
        share = distance[k] / (distance[k] - distance[k + 1])
        point = relative[k] + share * (relative[k + 1] - relative[k])
    else:
        point = relative[int(np.argmin(np.abs(distance)))]
    lateral = float(point @ left)
    reach = 1.0 / float(np.linalg.norm(left / np.asarray(volume.semi_axes)))
    if abs(lateral) >= reach:
        return "left" if lateral > 0.0 else "right"
    height = point[2] / volume.semi_axes[2]
    return "over" if height ** 2 + (lateral / reach) ** 2 >= 1.0 and height > 0.0 else "through"
