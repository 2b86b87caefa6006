"""One SCvx solve of a planning problem and the checks that decide whether it is a plan.

A solve is accepted only if SCvx converged, every node constraint holds within
``constraint_tolerance``, the independent nonlinear propagation
(:func:`~difftraj_ros.vehicle.feasibility.final_error`) lands within ``propagation_tolerance``,
the propagated flight stays outside every keep-out volume between the nodes too
(:func:`~difftraj_ros.vehicle.feasibility.keep_out_intrusion`, depth at most ``constraint_tolerance``),
and the landing site it reached is on the risk map with risk at most ``risk_threshold``. The
site is read from the solution, so the same checks serve a fixed site and a free site (a
``Problem`` with ``landing_site=None`` moves the site inside its ``landing_box``).
"""

import dataclasses
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.planning.config import WARM_STALL_DEFECT, WARM_STALL_WINDOW
from difftraj_ros.scvx.solver import solve
from difftraj_ros.vehicle.feasibility import constraint_violations, final_error, keep_out_intrusion


@dataclass
class Attempt:
    """A solve and its verdict: ``rejection`` None means accepted; ``stopped``: ended by the deadline
    or a stop request, not judged. ``site (2,)`` is where the solution lands (NaN without one);
    ``region`` the sites the problem allowed, ``(x_min, x_max, y_min, y_max)`` (a fixed site:
    ``(x, x, y, y)``)."""

    solution: object
    site: np.ndarray
    risk: float
    propagation_error: float
    rejection: Optional[str]
    stopped: bool = False
    region: tuple = ()

    @property
    def accepted(self):
        return self.rejection is None

    @property
    def converged(self):
        return self.solution is not None and self.solution.converged


def site_region(problem):
    """``(x_min, x_max, y_min, y_max)`` of the landing sites ``problem`` allows."""
    if problem.landing_site is not None:
        x, y = (float(s) for s in problem.landing_site)
        return (x, x, y, y)
    return tuple(float(b) for b in problem.landing_box)


def _rejected(problem, solution, site, risk, reason, error=math.nan, stopped=False):
    return Attempt(solution, np.asarray(site, dtype=float), float(risk), error, reason, stopped, site_region(problem))


def keep_out_cut(problem, solution, tolerance):
    """Why the propagated flight of ``solution`` is refused by a keep-out volume (it enters one deeper than
    ``tolerance``, so between two nodes: the nodes were checked before), or None."""
    depth, time, index = keep_out_intrusion(problem, solution.trajectory, solution.t_f)
    if depth <= tolerance:
        return None
    interval = min(int(time / solution.t_f * (problem.K - 1)), problem.K - 2)
    return (f"the propagated flight enters keep-out {index} between nodes {interval} and {interval + 1} "
            f"(t = {time:.3g}, depth {depth:.3g})")


def solve_and_check(problem, risk_map, config, stop, guess=None, t_f_guess=None):
    """SCvx on ``problem`` from ``guess (K, 17)`` (None: cold), then the acceptance checks.

    ``config``: a :class:`~difftraj_ros.planning.config.PlannerConfig` (SCvx settings, tolerances,
    risk threshold); ``stop()``: true ends the solve (checked before every iteration). A warm solve's stall
    window is at most :data:`~difftraj_ros.planning.config.WARM_STALL_WINDOW` iterations, above a defect of
    :data:`~difftraj_ros.planning.config.WARM_STALL_DEFECT`.
    """
    nowhere = np.full(2, np.nan)
    if problem.landing_site is not None and not risk_map.contains(problem.landing_site):
        return _rejected(problem, None, problem.landing_site, math.nan, "landing site off the risk map")
    settings = config.scvx
    if guess is not None:   # a warm refinement: a short stall test answers a failing one in a few iterations
        settings = dataclasses.replace(settings, stall_window=min(settings.stall_window, WARM_STALL_WINDOW),
                                       stall_defect=max(settings.stall_defect, WARM_STALL_DEFECT))
    try:
        solution = solve(problem, initial_guess=guess, t_f_guess=t_f_guess, settings=settings, should_stop=stop)
    except (ValueError, ArithmeticError) as exc:
        return _rejected(problem, None, nowhere, math.nan, f"SCvx failed: {exc}")
    site = solution.trajectory[-1, L.R_XY].copy()
    if solution.reason == "stopped":
        return _rejected(problem, solution, site, math.nan, "stopped", stopped=True)
    if not solution.converged:
        return _rejected(problem, solution, site, math.nan, f"SCvx did not converge ({solution.reason})")
    if stop():   # the checks below take tens of milliseconds (the propagation): not after a stop
        return _rejected(problem, solution, site, math.nan, "stopped", stopped=True)
    risk = float(risk_map.lookup(site))
    if not risk_map.contains(site):   # the cheap verdicts first: the propagation takes tens of milliseconds
        return _rejected(problem, solution, site, risk, "landing site off the risk map")
    if risk > config.risk_threshold:
        return _rejected(problem, solution, site, risk, f"landing risk {risk:.3g} above {config.risk_threshold:g}")
    violations = constraint_violations(problem, solution.trajectory)
    worst = max(violations, key=violations.get)
    if violations[worst] > config.constraint_tolerance:
        return _rejected(problem, solution, site, risk, f"constraint {worst} violated by {violations[worst]:.3g}")
    try:
        error = final_error(problem, solution.trajectory, solution.t_f)
        cut = keep_out_cut(problem, solution, config.constraint_tolerance)
    except RuntimeError as exc:
        return _rejected(problem, solution, site, risk, str(exc))
    if not error <= config.propagation_tolerance:
        return _rejected(problem, solution, site, risk, f"nonlinear propagation misses by {error:.3g}", error)
    if cut is not None:
        return _rejected(problem, solution, site, risk, cut, error)
    return Attempt(solution, site, risk, error, None, region=site_region(problem))
