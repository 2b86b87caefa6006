"""``difftraj evaluate samples``: the planner's composed samples judged one by one, beside the no-model baseline.

For each of ``n`` fresh requests (the start state of a Table 2 draw of stream ``seed`` with the configured
vehicle's wet mass, as ``bench planner``; a random Algorithm-1 obstacle field) the default
:class:`~difftraj_ros.planning.planner.Planner` plans, then :func:`~difftraj_ros.planning.baseline.baseline_plan`
plans the same request. With ``hazard``, the map instead has one elliptical hazard centred on the baseline's
free-site divert touchdown (semi-axes 0.6–1.0, safe ground on both sides): the multimodal case the composition
exists for. Every sample of the plan (``plan.candidates``, the site-hidden samples before their mean) is held
against the plan it was refined into (accepted plans only):

- **roughness** ``Σ_k ‖r_{k+1} − 2 r_k + r_{k−1}‖²`` of its positions, over the plan's;
- **risky**: its touchdown lies on ground riskier than ``risk_threshold`` (or off the map);
- **defect**: the translational dynamics defect (:func:`~difftraj_ros.planning.defect.translational_defect`);
- **RMS to the plan**: ``√mean (z − z_plan)²`` over the nodes and channels, in each channel's IQR
  (the model's scaler unit), for one sample and for the samples' mean.

The report also gives acceptance, plan time (p50, p90, counting failures) and the median t_f ratio
against the baseline, and which candidate the plan was refined from. A figure draws the samples as they
are, beside the plan, on the first requests.
"""

import time
from pathlib import Path

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.core.risk_map import Ellipse, RiskMap, cell_centers, random_obstacle_field
from difftraj_ros.planning.baseline import baseline_plan
from difftraj_ros.planning.defect import translational_defect
from difftraj_ros.vehicle.distribution import ProblemDistribution, problem_rng
from difftraj_ros.vehicle.problem import Problem

HAZARD_SEMI_AXES = (0.6, 1.0)
FIGURE_REQUESTS = 6


def roughness(trajectories):
    """``Σ_k ‖r_{k+1} − 2 r_k + r_{k−1}‖²`` of ``trajectories (N, K, 17)``, ``(N,)``."""
    r = np.asarray(trajectories, float)[..., L.R]
    return np.sum(np.linalg.norm(r[:, 2:] - 2 * r[:, 1:-1] + r[:, :-2], axis=-1) ** 2, axis=1)


def requests(n, seed, config, hazard=False):
    """``[(state (14,), risk_map)]``: the requests of the module docstring."""
    distribution, mass = ProblemDistribution(), Problem().m_wet
    out = []
    for index in range(n):
        state = distribution.sample(problem_rng(seed, index)).x0
        state[L.M] = mass
        rng = np.random.default_rng([seed, index])
        if hazard:
            divert = baseline_plan(state, RiskMap.from_obstacles([]), config)
            site = divert.landing_site if divert.status.accepted else state[L.R_XY]
            obstacles = [Ellipse(a=rng.uniform(*HAZARD_SEMI_AXES), b=rng.uniform(*HAZARD_SEMI_AXES),
                                 h=float(site[0]), k=float(site[1]), alpha=rng.uniform(0.0, np.pi))]
        else:
            obstacles = random_obstacle_field(rng)
        out.append((state, RiskMap.from_obstacles(obstacles)))
    return out


def _sample_figures(plan, samples, risk_map, threshold, unit):
    """The per-sample figures of one accepted plan (module docstring)."""
    plan_z = np.asarray(plan.trajectory)
    sites = samples[:, -1, L.R_XY]
    risks = np.where(risk_map.contains(sites), risk_map.lookup(sites), 1.0)
    rms = np.sqrt(np.mean(((samples - plan_z) / unit) ** 2, axis=(1, 2)))
    mean_rms = float(np.sqrt(np.mean(((samples.mean(axis=0) - plan_z) / unit) ** 2)))
    return {"roughness_ratio": (roughness(samples) / max(float(roughness(plan_z[None])[0]), 1e-12)).tolist(),
            "risky": (risks > threshold).tolist(), "defect": translational_defect(samples).tolist(),
            "rms_to_plan": rms.tolist(), "mean_rms_to_plan": mean_rms}


def _plan_row(plan, elapsed):
    return {"accepted": bool(plan.status.accepted), "status": plan.status.name, "plan_s": elapsed,
            "t_f": plan.t_f if plan.status.accepted else None, "stage": plan.stage, "refinements": plan.refinements,
            "iterations": plan.scvx_iterations if plan.status.accepted else None,
            "iterations_total": plan.iterations_total, "message": plan.message[:300]}


def evaluate_samples(planner, n=16, seed=0, hazard=False):
    """Plan ``n`` requests with ``planner`` and the baseline; returns the report (JSON-serializable dict)."""
    config, unit = planner.config, planner.pipeline.scaler.unit
    rows = []
    for state, risk_map in requests(n, seed, config, hazard):
        begin = time.perf_counter()
        plan = planner.plan(state, risk_map)
        row = _plan_row(plan, time.perf_counter() - begin)
        begin = time.perf_counter()
        row["baseline"] = _plan_row(baseline_plan(state, risk_map, config), time.perf_counter() - begin)
        samples = np.asarray(plan.candidates)[:config.candidates]
        row.update(sampled=int(len(samples)), selected=int(plan.selected), samples=samples.tolist(),
                   site=None if not plan.status.accepted else np.asarray(plan.landing_site).tolist(),
                   trajectory=None if not plan.status.accepted else np.asarray(plan.trajectory).tolist(),
                   risk_map=risk_map)
        if plan.status.accepted and len(samples):
            row.update(_sample_figures(plan, samples, risk_map, config.risk_threshold, unit))
        rows.append(row)
    return {"n": n, "seed": seed, "hazard": hazard, "candidates": config.candidates, "steps": config.steps,
            "summary": summarize(rows, config.candidates), "rows": rows}


def _percentiles(values):
    values = np.asarray(values, float)
    return {"p50": float(np.median(values)), "p90": float(np.percentile(values, 90))} if values.size else None


def summarize(rows, candidates):
    """The study's figures over ``rows`` (module docstring)."""
    judged = [row for row in rows if "roughness_ratio" in row]
    pooled = {key: np.concatenate([np.asarray(row[key], float) for row in judged]) if judged else np.zeros(0)
              for key in ("roughness_ratio", "risky", "defect", "rms_to_plan")}
    both = [row for row in rows if row["accepted"] and row["baseline"]["accepted"]]
    return {
        "accepted": sum(row["accepted"] for row in rows),
        "baseline_accepted": sum(row["baseline"]["accepted"] for row in rows),
        "plan_s": _percentiles([row["plan_s"] for row in rows]),
        "baseline_plan_s": _percentiles([row["baseline"]["plan_s"] for row in rows]),
        "t_f_ratio_median": float(np.median([row["t_f"] / row["baseline"]["t_f"] for row in both])) if both else None,
        "roughness_ratio_median": float(np.median(pooled["roughness_ratio"])) if judged else None,
        "risky_share": float(np.mean(pooled["risky"])) if judged else None,
        "defect_median": float(np.median(pooled["defect"])) if judged else None,
        "rms_to_plan_median": float(np.median(pooled["rms_to_plan"])) if judged else None,
        "mean_rms_to_plan_median": float(np.median([row["mean_rms_to_plan"] for row in judged])) if judged else None,
        "iterations_median": float(np.median([row["iterations"] for row in judged])) if judged else None,
        "refinements_median": float(np.median([row["refinements"] for row in rows])),
        "refined_from_mean": sum(row["selected"] == candidates for row in judged),
        "refined_from_sample": sum(0 <= row["selected"] < candidates for row in judged),
        "judged": len(judged),
    }


def format_report(report):
    """The summary as text lines."""
    s = report["summary"]

    def pct(p):
        return "n/a" if p is None else f"p50 {p['p50']:.3f} s, p90 {p['p90']:.3f} s"

    def num(value, spec):
        return "n/a" if value is None else format(value, spec)

    kind = "a hazard on the divert's touchdown" if report["hazard"] else "random obstacle fields"
    return "\n".join([
        f"{report['n']} requests (seed {report['seed']}, {kind}), {report['candidates']} samples x "
        f"{report['steps']} steps",
        f"accepted: planner {s['accepted']}/{report['n']}, baseline {s['baseline_accepted']}/{report['n']}",
        f"plan time: planner {pct(s['plan_s'])}; baseline {pct(s['baseline_plan_s'])}",
        f"median t_f / baseline's (both accepted): {num(s['t_f_ratio_median'], '.4f')}",
        f"samples of {s['judged']} accepted plans, one by one: position roughness median "
        f"{num(s['roughness_ratio_median'], '.2f')}x the plan's (goal <= 2), on risky ground "
        f"{num(None if s['risky_share'] is None else 100 * s['risky_share'], '.1f')} % (goal <= 10 %), "
        f"defect median {num(s['defect_median'], '.3g')}",
        f"RMS to the plan (IQR units), median: a sample {num(s['rms_to_plan_median'], '.3f')}, their mean "
        f"{num(s['mean_rms_to_plan_median'], '.3f')}",
        f"refined from: a sample {s['refined_from_sample']}, the mean {s['refined_from_mean']}; SCvx iterations of "
        f"the plan median {num(s['iterations_median'], '.1f')}, solves per plan median {s['refinements_median']:.1f}",
    ])


def write_figure(report, path, threshold):
    """Top views of the first requests: the risk map, every sample as drawn (grey; red where it lands on risky
    ground), the refined plan (blue). Returns ``path``."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    shown = report["rows"][:FIGURE_REQUESTS]
    fig, axes = plt.subplots(2, (len(shown) + 1) // 2, figsize=(4.2 * ((len(shown) + 1) // 2), 8.4), squeeze=False)
    for ax, row in zip(axes.flat, shown):
        risk_map = row["risk_map"]
        extent = risk_map.extent
        ax.imshow(risk_map.risk, origin="lower", extent=extent, cmap="Greys", vmin=0, vmax=1, alpha=0.6)
        ax.contour(*cell_centers(risk_map.origin, risk_map.resolution, risk_map.risk.shape), risk_map.risk,
                   levels=[threshold], colors="orange", linewidths=0.8)
        for sample, risky in zip(np.asarray(row["samples"]), row.get("risky", [False] * len(row["samples"]))):
            ax.plot(sample[:, 0], sample[:, 1], color="red" if risky else "0.35", lw=0.8, alpha=0.8)
            ax.plot(*sample[-1, L.R_XY], "o", color="red" if risky else "0.35", ms=3)
        if row["trajectory"] is not None:
            plan = np.asarray(row["trajectory"])
            ax.plot(plan[:, 0], plan[:, 1], color="tab:blue", lw=2.0)
        source = "the mean" if row["selected"] == report["candidates"] else f"sample {row['selected']}"
        ax.set_title(f"{row['status']}, refined from {source}", fontsize=9)
        ax.set_aspect("equal")
    for ax in list(axes.flat)[len(shown):]:
        ax.axis("off")
    fig.suptitle("composed samples as drawn (grey; red: on risky ground) and the refined plan (blue)")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
