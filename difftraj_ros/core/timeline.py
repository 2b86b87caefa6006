"""A trajectory over time: its channels between the nodes, and the part of it still to fly (numpy only).

A trajectory is ``(K, 17)`` over ``[0, t_f]`` with nodes uniform in time (layout of
:mod:`difftraj_ros.core.layout`). Between nodes the channels are taken linearly interpolated: exact
for the first-order-hold thrust; for ``r`` the error is at most ``Δt² max‖a‖ / 8`` (≈ 3e-3 for Table 2
trajectories, K = 20, t_f ≈ 3). The rest of an optimal minimum-time trajectory from any of its
states is optimal from that state (Bellman), so :func:`remaining` serves both replanning and the
in-flight states of the free-site dataset.
"""

import numpy as np

from difftraj_ros.core import layout as L


def interpolate(trajectory, t_f, times):
    """``(len(times), 17)``: the plan's channels linearly interpolated at ``times`` (clipped to
    ``[0, t_f]``), quaternions renormalized."""
    trajectory = np.asarray(trajectory, dtype=float)
    nodes = np.linspace(0.0, t_f, trajectory.shape[0])
    times = np.clip(np.asarray(times, dtype=float), 0.0, t_f)
    out = np.stack([np.interp(times, nodes, trajectory[:, c]) for c in range(trajectory.shape[1])], axis=-1)
    out[:, L.Q] /= np.linalg.norm(out[:, L.Q], axis=1, keepdims=True)
    return out


def remaining(trajectory, t_f, elapsed, horizon=None):
    """``(guess (K, 17), t_f − elapsed)``: the plan from ``elapsed`` on, on ``horizon`` (default: the
    plan's K) uniform nodes; node 0 is the plan's state at ``elapsed`` (SCvx replaces it by the
    measured state, ``solver.project_guess``)."""
    horizon = np.shape(trajectory)[0] if horizon is None else int(horizon)
    left = float(t_f) - float(elapsed)
    return interpolate(trajectory, t_f, np.linspace(elapsed, t_f, horizon)), left
