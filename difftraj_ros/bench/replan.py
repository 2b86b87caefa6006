"""``difftraj bench replan``: replanning from the previous plan against planning fresh (no ROS).

For each of ``n`` requests (a Table 2 initial state with the configured vehicle's wet mass over a
random Algorithm-1 risk map, as ``bench planner``):

1. plan fresh (:meth:`~difftraj_ros.planning.planner.Planner.plan`); a request whose first plan is
   not accepted has nothing to replan from and is counted apart;
2. fly the plan for ``Δt = u · t_f``, ``u ~ U[elapsed]`` (default 0.1–0.3), by the nonlinear model
   with the plan's FOH thrust (:func:`~difftraj_ros.vehicle.feasibility.state_at`), then perturb
   the position and the velocity by ``N(0, perturbation²)`` per axis (navigation error, gusts);
3. replan from there twice on the same map, **previous** (``previous=`` the first plan) and
   **fresh** (without it), in alternating order, on the same warm planner.

Reported per variant: acceptance, wall time of ``plan`` (p50/p90), SCvx iterations over all solves
of the plan, refinements, mean landing risk, how many replans started from the previous plan; and
over the requests both accepted the previous variant's t_f over the fresh one's (median, max).
"""

import time

import numpy as np
from tqdm import tqdm

from difftraj_ros.core import layout as L
from difftraj_ros.core.risk_map import RiskMap, random_obstacle_field
from difftraj_ros.vehicle.distribution import ProblemDistribution, problem_rng
from difftraj_ros.vehicle.feasibility import state_at
from difftraj_ros.vehicle.problem import Problem

VARIANTS = ("previous", "fresh")


def bench_replan(n=30, seed=0, elapsed=(0.1, 0.3), perturbation=0.01, parameters=None, pipeline=None):
    """Run the benchmark (module docstring); ``parameters``: planner-node parameter overrides
    (``model_path``, ``torch_threads`` included); ``pipeline``: a loaded model (default: ``model_path``'s,
    or the node's default model, ``checkpoint.default_model``).
    Returns ``{"rows": [...], ...}``: one row per request with ``first``, ``previous`` and ``fresh`` plans."""
    import torch

    from difftraj_ros.diffusion.checkpoint import planner_model
    from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
    from difftraj_ros.planning.planner import Planner
    from difftraj_ros.ros.parameters import from_parameters

    settings, config = from_parameters(parameters or {})
    torch.set_num_threads(settings.torch_threads)
    if pipeline is None:
        model = settings.model_path or planner_model(config.composition.mcmc.kind != "none")   # as the node
        pipeline = TrajectoryPipeline.from_file(model, device="cpu")
    planner = Planner(pipeline, config)
    planner.warm_up()
    distribution, mass = ProblemDistribution(), Problem().m_wet
    rows = []
    for index in tqdm(range(n), desc="bench replan", unit="request"):
        state = distribution.sample(problem_rng(seed, index)).x0
        state[L.M] = mass
        risk_map = RiskMap.from_obstacles(random_obstacle_field(np.random.default_rng([seed, index])))
        first, first_s = _timed(planner.plan, state, risk_map)
        row = {"index": index, "first": _row(first, first_s)}
        rows.append(row)
        if not first.status.accepted:
            continue
        rng = np.random.default_rng([seed, index, 1])
        fraction = float(rng.uniform(*elapsed))
        flown = state_at(config.problem_for(state, (0.0, 0.0), planner.horizon), first.trajectory, first.t_f,
                         fraction * first.t_f)
        flown[L.R] += perturbation * rng.standard_normal(3)
        flown[L.V] += perturbation * rng.standard_normal(3)
        row.update(elapsed_fraction=fraction, state=flown.tolist())
        order = VARIANTS if index % 2 == 0 else VARIANTS[::-1]
        for variant in order:
            plan, seconds = _timed(planner.plan, flown, risk_map, previous=first if variant == "previous" else None)
            row[variant] = _row(plan, seconds)
    return {"n": n, "seed": seed, "elapsed": list(elapsed), "perturbation": perturbation,
            "parameters": parameters or {}, "rows": rows}


def _timed(plan, *args, **kwargs):
    start = time.perf_counter()
    result = plan(*args, **kwargs)
    return result, time.perf_counter() - start


def _row(plan, seconds):
    return {"status": plan.status.name, "accepted": plan.status.accepted, "stage": plan.stage,
            "replan": plan.replan, "message": plan.message, "plan_s": seconds, "refinements": plan.refinements,
            "iterations": plan.iterations_total, "t_f": plan.t_f, "landing_risk": plan.landing_risk}


def summary(report):
    """``{variant: {...}}`` over the replanned requests, and the t_f ratio over those both accepted."""
    rows = [r for r in report["rows"] if "previous" in r]
    out = {"requests": len(report["rows"]), "replanned": len(rows)}
    for variant in VARIANTS:
        picked = [r[variant] for r in rows]
        accepted = [p for p in picked if p["accepted"]]
        times = np.array([p["plan_s"] for p in picked] or [np.nan])
        iterations = np.array([p["iterations"] for p in picked] or [np.nan])
        out[variant] = {
            "accepted": len(accepted), "n": len(picked),
            "plan_s_p50": float(np.percentile(times, 50)), "plan_s_p90": float(np.percentile(times, 90)),
            "iterations_median": float(np.median(iterations)), "iterations_p90": float(np.percentile(iterations, 90)),
            "refinements_mean": float(np.mean([p["refinements"] for p in picked] or [np.nan])),
            "landing_risk_mean": float(np.mean([p["landing_risk"] for p in accepted] or [np.nan])),
            "from_previous": sum(p["replan"].startswith("from the previous plan") for p in picked),
            "stage_replan": sum(p["stage"] == "replan" for p in picked)}
    both = [r for r in rows if r["previous"]["accepted"] and r["fresh"]["accepted"]]
    ratios = np.array([r["previous"]["t_f"] / r["fresh"]["t_f"] for r in both] or [np.nan])
    out["t_f_ratio_median"], out["t_f_ratio_max"] = float(np.median(ratios)), float(np.max(ratios))
    out["t_f_ratio_min"], out["both_accepted"] = float(np.min(ratios)), len(both)
    return out


def format_report(report):
    s = summary(report)
    lines = [f"replan bench: {s['requests']} requests (seed {report['seed']}), {s['replanned']} with an accepted "
             f"first plan, flown {report['elapsed'][0]:g}-{report['elapsed'][1]:g} of t_f, perturbation "
             f"{report['perturbation']:g}",
             "  variant   accepted | plan p50 | plan p90 | SCvx it. median (p90) | refinements | risk mean | "
             "from previous (stage replan)"]
    for variant in VARIANTS:
        v = s[variant]
        lines.append(f"  {variant:8s}  {v['accepted']:3d}/{v['n']:<3d} | {v['plan_s_p50']:.3f} s  | "
                     f"{v['plan_s_p90']:.3f} s  | {v['iterations_median']:5.1f} ({v['iterations_p90']:.1f})"
                     f"          | {v['refinements_mean']:.2f}        | {v['landing_risk_mean']:.4f}    | "
                     f"{v['from_previous']} ({v['stage_replan']})")
    lines.append(f"  t_f previous / fresh over {s['both_accepted']} both accepted: median {s['t_f_ratio_median']:.5f}, "
                 f"min {s['t_f_ratio_min']:.5f}, max {s['t_f_ratio_max']:.5f}")
    return "\n".join(lines)
