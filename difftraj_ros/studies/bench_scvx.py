"""``difftraj bench scvx``: convergence and wall time of cold SCvx solves on Table 2 problems.

Solves in this process, one after another (the first solve also compiles the sub-problem; that
one-off cost is reported separately and excluded from the per-solve times).
"""

import time

import numpy as np
from tqdm import tqdm

from difftraj_ros.scvx.solver import solve
from difftraj_ros.vehicle.distribution import problem_rng

CAPABLE_THRUST_TO_WEIGHT = 1.5


def bench_scvx(n, seed, distribution, settings):
    """Solve ``n`` sampled problems cold; returns a dict of per-problem results and the compile time."""
    start = time.perf_counter()
    solve(distribution.sample(problem_rng(seed, n)), settings=settings)  # warm-up: compiles the SOCP
    compile_s = time.perf_counter() - start
    rows = []
    for index in tqdm(range(n), desc="bench scvx", unit="solve"):
        problem = distribution.sample(problem_rng(seed, index))
        solution = solve(problem, settings=settings)
        rows.append({"index": index, "thrust_to_weight": problem.thrust_to_weight,
                     "converged": solution.converged, "reason": solution.reason,
                     "iterations": solution.iterations, "t_f": solution.t_f,
                     "solve_time_s": solution.solve_time_s, "time_discretize_s": solution.time_discretize_s,
                     "time_solve_s": solution.time_solve_s})
    return {"n": n, "seed": seed, "warmup_s": compile_s, "rows": rows}


def _stats(rows):
    if not rows:
        return "  (none)"
    conv = [r for r in rows if r["converged"]]
    iters = np.array([r["iterations"] for r in conv] or [np.nan])
    wall = np.array([r["solve_time_s"] for r in rows])
    disc = np.array([r["time_discretize_s"] for r in rows])
    socp = np.array([r["time_solve_s"] for r in rows])
    wall_conv = np.array([r["solve_time_s"] for r in conv] or [np.nan])
    return "\n".join([
        f"  converged      {len(conv)}/{len(rows)} = {100.0 * len(conv) / len(rows):.1f} %",
        f"  iterations     median {np.median(iters):.0f}, p90 {np.percentile(iters, 90):.0f} (converged)",
        f"  wall per solve median {np.median(wall):.3f} s, p90 {np.percentile(wall, 90):.3f} s (all); "
        f"median {np.median(wall_conv):.3f} s (converged)",
        f"  split          discretize {np.median(disc):.3f} s, convex solves {np.median(socp):.3f} s (medians)",
    ])


def format_report(report):
    rows = report["rows"]
    capable = [r for r in rows if r["thrust_to_weight"] >= CAPABLE_THRUST_TO_WEIGHT]
    reasons = {}
    for r in rows:
        if not r["converged"]:
            key = r["reason"].split(":")[0]
            reasons[key] = reasons.get(key, 0) + 1
    return "\n".join([
        f"SCvx cold solves, {report['n']} Table 2 problems (seed {report['seed']}); "
        f"warm-up incl. compile {report['warmup_s']:.2f} s",
        "all draws:", _stats(rows),
        f"draws with T_max/(m_wet g) >= {CAPABLE_THRUST_TO_WEIGHT}:", _stats(capable),
        f"failures by reason: {reasons or 'none'}",
    ])
