"""Ranking planner candidates and the small state computations around it (numpy only).

Candidates are ``(N, K, 17)`` trajectories in the layout of :mod:`difftraj_ros.core.layout`.
"""

import math

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.core.geometry import glideslope_excess
from difftraj_ros.core.quaternion import to_euler_deg
from difftraj_ros.diffusion.conditioning import CONDITION_NAMES
from difftraj_ros.planning.config import CONE_MARGIN
from difftraj_ros.scvx.solver import estimate_t_f
from difftraj_ros.vehicle.problem import Problem

INADMISSIBLE = 1e6   # added to the score of a candidate that must not be refined


def candidate_costs(candidates, risks, config, mapped=None):
    """Ranking cost ``(N,)`` of ``candidates (N, K, 17)`` with site risks ``(N,)``: lower is better.

    The risk is a constraint and the objective the cost, in the objective's own units: the predicted
    final time (:func:`~difftraj_ros.scvx.solver.estimate_t_f`) for ``objective: time``, the fuel
    ``m_0 − m_K`` for ``fuel``. Inadmissible candidates add :data:`INADMISSIBLE` (:func:`_admissible`).
    """
    if config.vehicle.get("objective", Problem.objective) == "fuel":
        cost = candidates[:, 0, L.M] - candidates[:, -1, L.M]
    else:
        cost = np.array([estimate_t_f(candidate) for candidate in candidates])
    return _admissible(candidates, cost, risks, config, mapped)


def _admissible(candidates, score, risks, config, mapped):
    """``score`` where the candidate's site is admissible, else :data:`INADMISSIBLE` added: risk above
    ``config.risk_threshold``, outside the landing box, off the risk map (``mapped (N,)`` bool, None: all
    mapped), non-finite, or (with a glideslope) so far that the start is outside the site's cone — SCvx
    would be infeasible at node 0."""
    site = candidates[:, -1, L.R_XY]
    admissible = config.landing_box.contains(site) & (risks <= config.risk_threshold) & np.isfinite(score)
    if mapped is not None:
        admissible &= mapped
    if config.glideslope_deg is not None:
        admissible &= reachable(candidates[:, 0, L.R], site, config.glideslope_deg)
    finite = np.nan_to_num(score, nan=INADMISSIBLE, posinf=INADMISSIBLE, neginf=INADMISSIBLE)
    return np.where(admissible, score, INADMISSIBLE + np.abs(finite))


def reachable(start, site, glideslope_deg):
    """``(N,)`` bool: ``start (N, 3)`` lies within :data:`CONE_MARGIN` of the height of the
    glideslope cone at ``site (N, 2)`` (apex on the ground), so the cone holds at node 0."""
    start = np.asarray(start, dtype=float)
    apex = np.concatenate([np.asarray(site, dtype=float), np.zeros(np.shape(site)[:-1] + (1,))], axis=-1)
    lowered = start * np.array([1.0, 1.0, CONE_MARGIN])
    return glideslope_excess(lowered, apex, math.tan(math.radians(glideslope_deg))) <= 0.0


def reachable_cells(risk_map, problem):
    """``(cells (H, W, 2), ok (H, W) bool)``: the map's cell centers (m) and which of them lie in the
    landing box and (if the problem has a glideslope) are reachable under it from ``problem.r0``."""
    xs, ys = risk_map.cell_centers()
    cells = np.stack(np.meshgrid(xs, ys), axis=-1)
    ok = problem.box.contains(cells)
    if problem.glideslope_deg is not None:
        ok &= reachable(np.broadcast_to(problem.r0, cells.shape[:-1] + (3,)), cells, problem.glideslope_deg)
    return cells, ok


STATE_QUANTITIES = ("r_x0", "r_y0", "r_z0", "v_x0", "v_y0", "v_z0", "pitch0_deg", "roll0_deg", "w_x0_deg_s",
                    "w_y0_deg_s", "m_wet")


def state_quantities(state):
    """The Table 2 quantities of ``state (14,)``: position, velocity, pitch/roll (deg),
    body rates (deg per unit time) and mass, keyed as
    :class:`~difftraj_ros.vehicle.distribution.ProblemDistribution`."""
    roll, pitch, _ = to_euler_deg(state[L.Q])
    w_x, w_y = np.degrees(state[L.W_XY])
    values = dict(zip(STATE_QUANTITIES[:6], (float(s) for s in np.concatenate([state[L.R], state[L.V]]))))
    values.update(pitch0_deg=pitch, roll0_deg=roll, w_x0_deg_s=float(w_x), w_y0_deg_s=float(w_y),
                  m_wet=float(state[L.M]))
    return values


def training_ranges(distribution, margin):
    """``{name: (low, high)}`` of the state quantities in ``distribution``, each widened by
    ``margin`` times its width on both sides."""
    out = {}
    for name in STATE_QUANTITIES:
        low, high = getattr(distribution, name)
        pad = margin * (high - low)
        out[name] = (low - pad, high + pad)
    return out


def condition_quantities(state):
    """The state entries of a model's condition (:data:`~difftraj_ros.diffusion.conditioning.CONDITION_NAMES`:
    ``r_x0 … w_z0, m_wet``) of ``state (14,)``."""
    return dict(zip(CONDITION_NAMES[:L.STATE_DIM], (float(x) for x in state)))


def model_ranges(condition_scaler, margin):
    """``{name: (low, high)}`` of the state entries of a model's training conditions (its ``ConditionScaler``'s
    ``low``/``high``), each widened by ``margin`` times its width; None when the model records no range (then
    the planner uses Table 2's, :func:`training_ranges`). Entries constant in training (ω_z0) get no range."""
    if condition_scaler is None or condition_scaler.low is None:
        return None
    out = {}
    for name, low, high in zip(CONDITION_NAMES[:L.STATE_DIM], condition_scaler.low, condition_scaler.high):
        if high > low:
            pad = margin * (high - low)
            out[name] = (float(low - pad), float(high + pad))
    return out
