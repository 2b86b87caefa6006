"""Free-site records: the cheapest landing from a state, its in-flight tails and a nearby fixed site.

The planner's model must learn *where* a state lands best, not the uniform prior of Table 2's sites.
Record ``i`` of a free-site dataset (:func:`solve_free_site_index`) draws a Table 2 problem with
``problem_rng(seed, i)``, frees its landing site inside the landing box, imposes the glideslope the
planner imposes, and solves:

1. the **divert**: SCvx cold, the landing site free (the free-site optimum of the start state);
2. **tails** (Bellman): the rest of an optimal minimum-time trajectory is optimal from each of its
   states, so the divert from ``τ = u t_f`` on (``u ~ U(tail_fractions)``), re-gridded onto K nodes
   (:func:`~difftraj_ros.core.timeline.remaining`), is re-solved warm with the site free from that
   in-flight state: a few SCvx iterations buy the optimum of a state a replanning node sees;
3. **near sites**: the same start with the site fixed ``d ~ U(near_site_offsets)`` from the divert's
   site in a random direction (clipped to the box), solved warm from the divert: the site-given
   condition near where the model says it lands (the planner's targets when that site is risky).

Each solve is a sub-record with its own ``problem``; the divert's fields are the record's own, as in a
fixed-site dataset, so :func:`~difftraj_ros.data.dataset.load` reads the diverts.
"""

import time
from dataclasses import dataclass
from typing import Tuple

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.core.timeline import remaining
from difftraj_ros.core.validation import as_int, as_range, as_scalar
from difftraj_ros.scvx.solver import solve
from difftraj_ros.vehicle.distribution import problem_rng


@dataclass(frozen=True)
class FreeSiteSettings:
    """What a free-site record solves besides the divert (module docstring); ``glideslope_deg``: the
    planner's cone (config/planner.yaml), imposed on every solve (None: none)."""

    glideslope_deg: float = 30.0
    tails: int = 3
    tail_fractions: Tuple[float, float] = (0.1, 0.7)
    near_sites: int = 3
    near_site_offsets: Tuple[float, float] = (0.3, 1.5)

    def __post_init__(self):
        if self.glideslope_deg is not None:
            as_scalar("glideslope_deg", self.glideslope_deg, 0.0, 90.0, high_open=True)
        as_int("tails", self.tails, 0, 8)
        as_int("near_sites", self.near_sites, 0, 8)
        object.__setattr__(self, "tail_fractions", as_range("tail_fractions", self.tail_fractions, 0.0, 0.9))
        object.__setattr__(self, "near_site_offsets", as_range("near_site_offsets", self.near_site_offsets, 0.0, 8.0))


def _solved(problem, solution, start):
    """The fields of one solve (the record layout of :mod:`~difftraj_ros.data.dataset`)."""
    return {"problem": problem.to_dict(), "converged": bool(solution.converged), "reason": solution.reason,
            "iterations": int(solution.iterations), "t_f": float(solution.t_f),
            "trajectory": solution.trajectory.tolist(), "solve_time_s": time.perf_counter() - start}


def _failed(problem, exc, start):
    return {"problem": problem.to_dict() if problem is not None else None, "converged": False,
            "reason": f"error: {type(exc).__name__}: {exc}", "iterations": 0, "t_f": None, "trajectory": None,
            "solve_time_s": time.perf_counter() - start}


def _attempt(make_problem, settings, guess=None, t_f_guess=None):
    """One solve as a sub-record; never raises (a bad draw is a failed sub-record)."""
    start, problem = time.perf_counter(), None
    try:
        problem = make_problem()
        return _solved(problem, solve(problem, guess, t_f_guess, settings=settings), start), problem
    except Exception as exc:  # noqa: BLE001 — one bad sample must not stop the run
        return _failed(problem, exc, start), problem


def tail_problem(divert, trajectory, t_f, elapsed):
    """``(problem, guess (K, 17), t_f guess)``: the divert ``Problem`` from its state at ``elapsed`` on."""
    guess, left = remaining(trajectory, t_f, elapsed, divert.K)
    x = guess[0]
    problem = divert.replace(r0=tuple(x[L.R]), v0=tuple(x[L.V]), q0=tuple(x[L.Q]), w0=tuple(x[L.W]),
                             m_wet=float(x[L.M]))
    return problem, guess, left


def solve_free_site_index(seed, index, distribution, settings, free_site):
    """Record ``index`` of free-site stream ``seed``: the divert's fields, ``tails`` and ``near_sites``
    (lists of sub-records: ``problem``, ``converged``, ``reason``, ``iterations``, ``t_f``, ``trajectory``,
    ``solve_time_s``; a tail adds ``elapsed``, a near site ``offset``)."""
    rng = problem_rng(seed, index)
    record = {"index": int(index), "seed": int(seed), "tails": [], "near_sites": []}

    def draw():
        drawn = distribution.sample(rng)
        return drawn.replace(landing_site=None, glideslope_deg=free_site.glideslope_deg)

    divert, problem = _attempt(draw, settings)
    record.update(divert, thrust_to_weight=problem.thrust_to_weight if problem is not None else None)
    if not divert["converged"]:
        return record
    trajectory, t_f = np.array(divert["trajectory"]), divert["t_f"]
    for _ in range(free_site.tails):
        elapsed = float(rng.uniform(*free_site.tail_fractions)) * t_f
        tail, guess, left = tail_problem(problem, trajectory, t_f, elapsed)
        solved, _ = _attempt(lambda: tail, settings, guess, left)
        record["tails"].append({"elapsed": elapsed, **solved})
    site = trajectory[-1, L.R_XY]
    x_min, x_max, y_min, y_max = problem.landing_box
    for _ in range(free_site.near_sites):
        offset, angle = float(rng.uniform(*free_site.near_site_offsets)), float(rng.uniform(0.0, 2 * np.pi))
        near = (float(np.clip(site[0] + offset * np.cos(angle), x_min, x_max)),
                float(np.clip(site[1] + offset * np.sin(angle), y_min, y_max)))
        solved, _ = _attempt(lambda: problem.replace(landing_site=near), settings, trajectory, t_f)
        record["near_sites"].append({"offset": offset, **solved})
    return record


def training_solves(records, near_sites_hidden=True):
    """``[(problem dict, trajectory (K, 17), site_given)]`` of the converged solves of free-site records:
    each divert and tail twice, site hidden (its own optimum) and site given (the site it reached, where
    the same trajectory is optimal); each near site twice too, site given and site hidden: with the site
    hidden a state's samples then scatter around its divert by the near-site offsets, which is what lets
    the planner's risk composition move them to safe ground on either side of a hazard. Without
    ``near_sites_hidden`` the near sites are shown site given only (the site-hidden solves are then the
    optima alone: the retrieval library)."""
    out = []
    for record in records:
        if not record.get("converged"):
            continue
        for solved in [record, *record.get("tails", [])]:
            if solved["converged"]:
                trajectory = np.array(solved["trajectory"], dtype=float)
                out.append((solved["problem"], trajectory, False))
                site = [float(s) for s in trajectory[-1, L.R_XY]]
                out.append(({**solved["problem"], "landing_site": site}, trajectory, True))
        for near in record.get("near_sites", []):
            if near["converged"]:
                trajectory = np.array(near["trajectory"], dtype=float)
                out.append((near["problem"], trajectory, True))
                if near_sites_hidden:
                    out.append(({**near["problem"], "landing_site": None}, trajectory, False))
    return out
