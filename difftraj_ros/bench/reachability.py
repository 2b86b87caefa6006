"""``difftraj bench reachability``: the 3-DoF reachability verdict against 6-DoF reference solves.

For ``n`` (state, site) pairs — Table 2 initial states with the planner's vehicle (wet mass of the
planner's default ``Problem``), sites uniform over the landing box, the planner's glideslope — the
verdict of :class:`~difftraj_ros.planning.reachability.Reachability` (generic final-time grid) is
compared with :func:`~difftraj_ros.scvx.reference.reference_solve` of the fixed-site 6-DoF problem,
one run (a verdict on feasibility, not optimality: restarts only polish a feasible answer); reachable:
it converged and the nonlinear propagation lands within the planner's tolerance.
"""

import time

import numpy as np
from tqdm import tqdm

from difftraj_ros.core import layout as L
from difftraj_ros.planning.config import PlannerConfig
from difftraj_ros.planning.reachability import Reachability
from difftraj_ros.scvx.reference import reference_solve
from difftraj_ros.vehicle.distribution import ProblemDistribution, problem_rng
from difftraj_ros.vehicle.feasibility import final_error
from difftraj_ros.vehicle.problem import Problem


def bench_reachability(n=200, seed=0, config=None):
    """``{"rows": [...]}``, one per pair: ``state``, ``site``, ``reachable`` (3-DoF), ``reference`` (6-DoF),
    ``time_s`` of the 3-DoF test (assembly included), the reference's ``reason`` and ``t_f``."""
    config = config or PlannerConfig()
    distribution, rng = ProblemDistribution(), np.random.default_rng([seed, 1])
    box, rows = config.landing_box, []
    for index in tqdm(range(n), desc="bench reachability", unit="pair"):
        state = distribution.sample(problem_rng(seed, index)).x0
        state[L.M] = Problem().m_wet
        site = rng.uniform([box.x_min, box.y_min], [box.x_max, box.y_max])
        problem = config.problem_for(state, site)
        start = time.perf_counter()
        verdict = Reachability(problem).reachable(site)
        elapsed = time.perf_counter() - start
        best = reference_solve(problem, restarts=0, settings=config.scvx)
        feasible = bool(best.converged
                        and final_error(problem, best.trajectory, best.t_f) <= config.propagation_tolerance)
        rows.append({"index": index, "state": state.tolist(), "site": site.tolist(), "reachable": bool(verdict),
                     "reference": feasible, "time_s": elapsed, "reason": best.reason, "t_f": best.t_f})
    return {"n": n, "seed": seed, "rows": rows}


def format_report(report):
    rows = report["rows"]
    agree = [r["reachable"] == r["reference"] for r in rows]
    times = np.array([r["time_s"] for r in rows]) * 1e3
    lines = [f"3-DoF reachability vs 6-DoF reference solves, {len(rows)} (state, site) pairs (seed {report['seed']})",
             f"  agreement      {sum(agree)}/{len(rows)} = {100.0 * np.mean(agree):.1f} %; reachable by 3-DoF "
             f"{sum(r['reachable'] for r in rows)}, by 6-DoF {sum(r['reference'] for r in rows)}",
             f"  time per test  median {np.median(times):.2f} ms, p90 {np.percentile(times, 90):.2f} ms "
             "(assembly of every final time included)"]
    for r in rows:
        if r["reachable"] != r["reference"]:
            lines.append(f"  disagree #{r['index']}: 3-DoF {r['reachable']}, 6-DoF {r['reference']} ({r['reason']}, "
                         f"t_f {r['t_f']:.2f}); site {np.round(r['site'], 2).tolist()}, "
                         f"r0 {np.round(r['state'][:3], 2).tolist()}, v0 {np.round(r['state'][3:6], 2).tolist()}")
    return "\n".join(lines)
