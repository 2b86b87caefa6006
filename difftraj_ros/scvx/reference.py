"""The reference optimum of a problem: SCvx run long and tight, restarted from its own answer.

:func:`reference_solve` runs :func:`~difftraj_ros.scvx.solver.solve` with :data:`REFERENCE_SETTINGS`
(a smaller trust penalty, so nothing holds a step back, escalated only if still cycling after 100
iterations; a 500x tighter stationarity tolerance, defects at most 1e-5 with 4 RK4 substeps; every
sub-problem at Clarabel's tight tolerances; up to 300 iterations), then ``restarts`` more times from
its own last answer, and keeps the best run that is independently feasible (:func:`feasible`: DOP853
propagation and node constraints). It is what the default solve is measured against
(``difftraj bench scvx``, ``difftraj solve --reference``): a local optimum too, but the best this
solver reaches without a time budget.
"""

import dataclasses

from difftraj_ros.scvx.solver import ScvxSettings, solve
from difftraj_ros.vehicle import feasibility as F

REFERENCE_SETTINGS = dict(trust_penalty=0.01, trust_penalty_fuel=0.1, tol_step=1e-4, tol_defect=1e-5,
                          rk4_substeps=4, max_iterations=300, escalate_after=100, inexact_tolerance=0.0)
PROPAGATION_TOLERANCE = 1e-3   # max |r, v| miss at touchdown of the DOP853 propagation
CONSTRAINT_TOLERANCE = 1e-4    # largest node constraint violation


def objective(problem, solution):
    """The problem's objective of a solution: ``t_f`` or the fuel burnt ``m_wet − m_K``."""
    return solution.t_f if problem.objective == "time" else solution.fuel


def feasible(problem, solution):
    """Converged, and passes the independent checks of :mod:`~difftraj_ros.vehicle.feasibility`."""
    if not solution.converged:
        return False
    if F.final_error(problem, solution.trajectory, solution.t_f) > PROPAGATION_TOLERANCE:
        return False
    return max(F.constraint_violations(problem, solution.trajectory).values()) <= CONSTRAINT_TOLERANCE


def reference_solve(problem, restarts=2, settings=None):
    """The best feasible of ``1 + restarts`` tight solves (each from the previous answer).

    ``settings`` (default :class:`ScvxSettings`) is updated with :data:`REFERENCE_SETTINGS`.
    Returns the :class:`~difftraj_ros.scvx.solver.Solution` of the best run, its ``iterations``
    summed over all runs and ``solve_time_s`` the total; when no run is feasible, the last run
    with ``converged`` false and the reason saying so.
    """
    tight = dataclasses.replace(settings or ScvxSettings(), **REFERENCE_SETTINGS)
    runs = [solve(problem, settings=tight)]
    for _ in range(restarts):
        last = runs[-1]
        runs.append(solve(problem, initial_guess=last.trajectory, t_f_guess=last.t_f, settings=tight))
    good = [run for run in runs if feasible(problem, run)]
    total = dict(iterations=sum(r.iterations for r in runs), solve_time_s=sum(r.solve_time_s for r in runs))
    if not good:
        return dataclasses.replace(runs[-1], converged=False, reason=f"reference: none of {len(runs)} runs feasible",
                                   **total)
    best = min(good, key=lambda run: objective(problem, run))
    return dataclasses.replace(best, reason=f"converged (reference: best of {len(runs)} runs, {len(good)} feasible)",
                               **total)
