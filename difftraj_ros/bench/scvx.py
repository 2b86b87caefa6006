"""``difftraj bench scvx``: convergence, iterations, wall time and optimality of cold SCvx solves
on Table 2 problems.

The solves are the one SCvx timing loop (:func:`~difftraj_ros.studies.scvx_timing.cold_solves`, which the
paper's timing row uses too): in this process, one after another, the first solve of a fresh process (which,
with the cvxpy backend, also compiles the sub-problem) timed and reported separately and excluded from
the per-solve times. With ``reference``, every draw with thrust-to-weight ≥ 1.5 is also solved by
:func:`~difftraj_ros.scvx.reference.reference_solve`, and the default solve's gap to it,
``100 (φ − φ_ref) / φ_ref`` %, is reported (φ = t_f or fuel).
"""

import numpy as np

from difftraj_ros.studies.scvx_timing import CAPABLE_THRUST_TO_WEIGHT

GAP_GOAL_PERCENT = 0.5     # "within 0.5 % of the reference"
GAP_FALSE_PERCENT = 1.0    # a converged solve this far above the reference is a false convergence


def _stats(rows):
    if not rows:
        return "  (none)"
    conv = [r for r in rows if r["converged"]]
    iters = np.array([r["iterations"] for r in conv] or [np.nan])
    wall = np.array([r["solve_time_s"] for r in rows])
    per_iteration = np.array([r["solve_time_s"] / r["iterations"] for r in rows if r["iterations"]])
    disc = np.array([r["time_discretize_s"] / r["iterations"] for r in rows if r["iterations"]])
    socp = np.array([r["time_solve_s"] / r["iterations"] for r in rows if r["iterations"]])
    wall_conv = np.array([r["solve_time_s"] for r in conv] or [np.nan])
    infeasible_conv = sum(not r["feasible"] for r in conv)
    return "\n".join([
        f"  converged      {len(conv)}/{len(rows)} = {100.0 * len(conv) / len(rows):.1f} %"
        f" ({infeasible_conv} of them fail the feasibility checks)",
        f"  iterations     median {np.median(iters):.0f}, p90 {np.percentile(iters, 90):.0f} (converged)",
        f"  wall per solve median {np.median(wall):.3f} s, p90 {np.percentile(wall, 90):.3f} s (all); "
        f"median {np.median(wall_conv):.3f} s (converged)",
        f"  per iteration  median {1e3 * np.median(per_iteration):.1f} ms: discretize {1e3 * np.median(disc):.1f} ms, "
        f"convex solve {1e3 * np.median(socp):.1f} ms",
    ])


def gap_stats(rows):
    """Gap (%) of each default solve with a feasible reference: median, p90, max, share within
    :data:`GAP_GOAL_PERCENT`, and the count of ``converged`` solves above :data:`GAP_FALSE_PERCENT`."""
    with_ref = [r for r in rows if r.get("reference") is not None]
    if not with_ref:
        return None
    gaps = np.array([100.0 * (r["objective"] - r["reference"]) / r["reference"] for r in with_ref])
    converged = np.array([r["converged"] for r in with_ref])
    return {"count": len(gaps), "median": float(np.median(gaps)), "p90": float(np.percentile(gaps, 90)),
            "max": float(gaps.max()), "within_goal": float(np.mean(gaps <= GAP_GOAL_PERCENT)),
            "converged_above_false": int(np.sum(converged & (gaps > GAP_FALSE_PERCENT))),
            "reference_iterations_median": float(np.median([r["reference_iterations"] for r in with_ref]))}


def format_report(report):
    rows = report["rows"]
    capable = [r for r in rows if r["thrust_to_weight"] >= CAPABLE_THRUST_TO_WEIGHT]
    reasons = {}
    for r in rows:
        if not r["converged"]:
            key = r["reason"].split(":")[0]
            reasons[key] = reasons.get(key, 0) + 1
    lines = [
        f"SCvx cold solves, {report['n']} Table 2 problems (seed {report['seed']}, backend {report['backend']}); "
        f"first solve in this process {report['first_solve_s']:.3f} s",
        "all draws:", _stats(rows),
        f"draws with T_max/(m_wet g) >= {CAPABLE_THRUST_TO_WEIGHT}:", _stats(capable),
        f"failures by reason: {reasons or 'none'}",
    ]
    gaps = gap_stats(capable)
    if gaps:
        lines.append(
            f"gap to the reference ({gaps['count']} draws with T/W >= {CAPABLE_THRUST_TO_WEIGHT}, reference median "
            f"{gaps['reference_iterations_median']:.0f} iterations): median {gaps['median']:+.3f} %, "
            f"p90 {gaps['p90']:+.3f} %, max {gaps['max']:+.3f} %; within {GAP_GOAL_PERCENT} %: "
            f"{100 * gaps['within_goal']:.1f} %; converged but > {GAP_FALSE_PERCENT} % above: "
            f"{gaps['converged_above_false']}")
    return "\n".join(lines)
