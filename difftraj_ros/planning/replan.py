"""Replanning from the previous plan: where on it the lander is, and what is left of it (numpy only).

A plan is ``trajectory (K, 17)`` over ``[0, t_f]`` (nodes uniform in time, layout of
:mod:`difftraj_ros.core.layout`). Between nodes the states are taken linearly interpolated (the
thrust is first-order hold, so this is exact for ``T``; for ``r`` the error is at most
``Δt² max‖a‖ / 8`` ≈ 3e-3 for Table 2 plans, K = 20, t_f ≈ 3).

:func:`locate` finds the time ``τ`` on the plan nearest to a state,

    τ* = argmin_τ  max(‖r(τ) − r‖, ‖v(τ) − v‖),     τ on a grid of ``LOCATE_SAMPLES`` times in [0, t_f],

and the state is *near* the plan when that offset is at most ``tolerance`` (non-dimensional) and
at least ``MIN_REMAINING`` of the plan is left. Only then does the planner start from the rest of
the plan (:func:`remaining`: ``[τ*, t_f]`` re-interpolated onto K uniform nodes, ``t_f − τ*``);
otherwise it plans fresh: an unknown relation to the old plan is not trusted.
"""

from dataclasses import dataclass

import numpy as np

from difftraj_ros.core import layout as L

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


def interpolate(trajectory, t_f, times):
    """``(len(times), 17)``: the plan's channels linearly interpolated at ``times`` (clipped to
    ``[0, t_f]``), quaternions renormalized."""
    trajectory = np.asarray(trajectory, dtype=float)
    nodes = np.linspace(0.0, t_f, trajectory.shape[0])
    times = np.clip(np.asarray(times, dtype=float), 0.0, t_f)
    out = np.stack([np.interp(times, nodes, trajectory[:, c]) for c in range(trajectory.shape[1])], axis=-1)
    out[:, L.Q] /= np.linalg.norm(out[:, L.Q], axis=1, keepdims=True)
    return out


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


def remaining(trajectory, t_f, elapsed, horizon=None):
    """``(guess (K, 17), t_f − elapsed)``: the plan from ``elapsed`` on, on ``horizon`` (default: the
    plan's K) uniform nodes; node 0 is the plan's state at ``elapsed`` (SCvx replaces it by the
    measured state, ``solver.project_guess``)."""
    horizon = np.shape(trajectory)[0] if horizon is None else int(horizon)
    left = float(t_f) - float(elapsed)
    return interpolate(trajectory, t_f, np.linspace(elapsed, t_f, horizon)), left
