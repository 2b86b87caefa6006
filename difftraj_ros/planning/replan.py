"""Replanning from the previous plan: where on it the lander is, and what is left of it (numpy only).

A plan is ``trajectory (K, 17)`` over ``[0, t_f]``, linearly interpolated between its nodes
(:mod:`difftraj_ros.core.timeline`).

:func:`locate` finds the time ``τ`` on the plan nearest to a state,

    τ* = argmin_τ  max(‖r(τ) − r‖, ‖v(τ) − v‖),     τ on a grid of ``LOCATE_SAMPLES`` times in [0, t_f],

and the state is *near* the plan when that offset is at most ``tolerance`` (non-dimensional) and
at least ``MIN_REMAINING`` of the plan is left. Only then does the planner start from the rest of
the plan (:func:`~difftraj_ros.core.timeline.remaining`: ``[τ*, t_f]`` re-interpolated onto K uniform
nodes, ``t_f − τ*``);
otherwise it plans fresh: an unknown relation to the old plan is not trusted.
"""

from dataclasses import dataclass

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.core.timeline import interpolate

LOCATE_SAMPLES = 400   # times tried on [0, t_f]: a resolution of t_f / 400 ≈ 8e-3 for t_f ≈ 3
MIN_REMAINING = 0.1    # at least this share of the previous plan's t_f must be left to replan from it


@dataclass(frozen=True)
class Location:
    """Where a state lies on a plan: ``elapsed`` τ* (time units), ``offset`` (the max of the position
    and velocity distances at τ*), ``t_f`` of the plan, and whether it is ``near`` (module docstring)."""

    elapsed: float
    offset: float
    t_f: float
    near: bool

    def describe(self, tolerance):
        """One line for the plan's trail."""
        where = f"t = {self.elapsed:.3g} of {self.t_f:.3g}, offset {self.offset:.3g}"
        if self.near:
            return f"from the previous plan ({where})"
        if self.offset > tolerance:
            return f"fresh: state {self.offset:.3g} from the previous plan (tolerance {tolerance:g})"
        return f"fresh: the previous plan is nearly flown ({where})"


def locate(trajectory, t_f, state, tolerance):
    """The :class:`Location` of ``state (14,)`` on the plan ``trajectory (K, 17)`` of duration ``t_f``."""
    times = np.linspace(0.0, t_f, LOCATE_SAMPLES)
    path = interpolate(trajectory, t_f, times)
    state = np.asarray(state, dtype=float)
    offset = np.maximum(np.linalg.norm(path[:, L.R] - state[L.R], axis=1),
                        np.linalg.norm(path[:, L.V] - state[L.V], axis=1))
    best = int(np.argmin(offset))
    elapsed, worst = float(times[best]), float(offset[best])
    near = worst <= tolerance and t_f - elapsed >= MIN_REMAINING * t_f
    return Location(elapsed, worst, float(t_f), bool(near))
