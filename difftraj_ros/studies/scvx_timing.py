"""The one SCvx timing loop: cold solves of Table 2 draws, one after another in this process.

The first solve of a fresh process (which, with the cvxpy backend, also compiles the sub-problem) is timed
separately and not counted among the per-solve times. ``difftraj bench scvx``
(:mod:`~difftraj_ros.bench.scvx`) reports these rows with the reference gaps; the paper's timing row
(:func:`~difftraj_ros.studies.paper.timing`) sums their wall times.
"""

import time

from tqdm import tqdm

from difftraj_ros.scvx.reference import feasible, objective, reference_solve
from difftraj_ros.scvx.solver import solve
from difftraj_ros.vehicle.distribution import problem_rng

CAPABLE_THRUST_TO_WEIGHT = 1.5   # draws solved by the reference too (weaker ones are often infeasible)


def cold_solves(n, seed, distribution, settings, reference=True, progress=True):
    """Solve draws ``0 … n−1`` of ``distribution`` (stream ``seed``) cold with ``settings`` (``ScvxSettings``);
    ``{"n", "seed", "backend", "first_solve_s", "rows"}``, a row per solve: its thrust-to-weight, convergence,
    reason, iterations, t_f, objective, feasibility and wall times (s); with ``reference``, draws with
    thrust-to-weight ≥ :data:`CAPABLE_THRUST_TO_WEIGHT` add the reference optimum's ``reference`` objective
    (None: infeasible) and ``reference_iterations``."""
    start = time.perf_counter()
    solve(distribution.sample(problem_rng(seed, n)), settings=settings)  # first solve: imports, compiles
    first_s = time.perf_counter() - start
    rows = []
    for index in tqdm(range(n), desc="scvx", unit="solve", disable=not progress):
        problem = distribution.sample(problem_rng(seed, index))
        solution = solve(problem, settings=settings)
        row = {"index": index, "thrust_to_weight": problem.thrust_to_weight,
               "converged": solution.converged, "reason": solution.reason,
               "iterations": solution.iterations, "t_f": solution.t_f, "objective": objective(problem, solution),
               "feasible": feasible(problem, solution),
               "solve_time_s": solution.solve_time_s, "time_discretize_s": solution.time_discretize_s,
               "time_solve_s": solution.time_solve_s}
        if reference and problem.thrust_to_weight >= CAPABLE_THRUST_TO_WEIGHT:
            best = reference_solve(problem, settings=settings)
            row.update(reference=objective(problem, best) if best.converged else None,
                       reference_iterations=best.iterations)
        rows.append(row)
    return {"n": n, "seed": seed, "backend": settings.backend, "first_solve_s": first_s, "rows": rows}
