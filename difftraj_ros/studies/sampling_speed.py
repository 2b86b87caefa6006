"""Sampling time and quality for the planner's use: energy teacher vs distilled ε student.

The planner's sampling, by construction (:func:`~difftraj_ros.planning.sampling.planner_sampler`): the model
conditioned on the state and vehicle with the site hidden, node 0 inpainted to the state and the last node
to touchdown, the glideslope by projection (``projection``) or negation, the risk map by negation. Requests are those of
``bench planner``: Table 2 initial states with the planner's vehicle (wet mass ``Problem().m_wet``)
over a random 4-obstacle Algorithm-1 map each.

- :func:`sampling_grid`: per model and candidates × steps, the median warm wall time of one
  ``sample`` call, the share of glideslope-violating segments, the share of candidates the
  ranking admits, and the best admissible candidate's landing risk.
- :func:`planner_rows`: whole plans (``Planner.plan``) per model and setting: acceptance, latency,
  sampling time, refinements, SCvx iterations, landing risk, t_f.
- :func:`matched_statistics`: per-channel statistics of student samples against teacher samples on
  the same held-out conditions and seeds (``evaluation.channel_statistics``), with a second
  teacher seed as the noise floor.

``python -m difftraj_ros.studies.sampling_speed --student difftraj_ros/models/eps_student.pt``
writes ``report.json`` and the steps × candidates figure ``report.png`` (one torch thread; state the
machine's load beside every figure).
"""

import argparse
import dataclasses
import json
import math
import os
import time
from pathlib import Path

import numpy as np
import torch

from difftraj_ros.composition.composed import ComposedSampler
from difftraj_ros.composition.energies import glideslope_violated
from difftraj_ros.core import layout as L
from difftraj_ros.core.risk_map import RiskMap, random_obstacle_field
from difftraj_ros.data.conditions import table2_conditions
from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
from difftraj_ros.planning.config import PlannerConfig
from difftraj_ros.planning.planner import Planner
from difftraj_ros.planning.ranking import INADMISSIBLE, candidate_costs
from difftraj_ros.planning.refinement import site_risks
from difftraj_ros.planning.sampling import planner_sampler
from difftraj_ros.studies import figures
from difftraj_ros.studies.evaluation import channel_statistics
from difftraj_ros.vehicle.distribution import ProblemDistribution, problem_rng
from difftraj_ros.vehicle.problem import Problem


def planner_requests(n, seed=0):
    """``[(state (14,), RiskMap)]``: the requests of ``bench planner`` (module docstring)."""
    distribution, requests = ProblemDistribution(), []
    for index in range(n):
        state = distribution.sample(problem_rng(seed, index)).x0
        state[L.M] = Problem().m_wet
        requests.append((state, RiskMap.from_obstacles(random_obstacle_field(np.random.default_rng([seed, index])))))
    return requests


def sampling_grid(models, requests, candidates=(8, 16, 32, 64), steps=(2, 3, 5, 10), sampler="ddim", config=None):
    """One row per ``(model, candidates, steps)`` for ``models`` ``{name: pipeline}``, timed
    alternately on each request (so a changing machine load hits every model alike): median / p90
    wall ms of a warm ``sample`` call of the planner's sampler with ``config`` (a ``PlannerConfig``; None:
    the default), glideslope-violating segment share, admitted share (the ranking's admissibility), mean
    landing risk of the best admitted candidate."""
    config = config or PlannerConfig()
    rows = []
    for count in candidates:
        for step_count in steps:
            cells = {name: {"times": [], "violated": [], "admitted": [], "best": []} for name in models}
            for index, (state, risk_map) in enumerate(requests):
                for name, pipeline in models.items():
                    problem = config.problem_for(state, (0.0, 0.0), pipeline.horizon)
                    composed, options = planner_sampler(pipeline, config, problem, site_given=False,
                                                        risk_map=risk_map)
                    if index == 0:   # warm: one-off allocations are not charged to the first request
                        composed.sample(count, sampler=sampler, steps=step_count, seed=index, **options)
                    start = time.perf_counter()
                    z = composed.sample(count, sampler=sampler, steps=step_count, seed=index, **options)
                    cell = cells[name]
                    cell["times"].append(time.perf_counter() - start)
                    cell["violated"].append(
                        float(glideslope_violated(torch.as_tensor(z), config.glideslope_deg).double().mean()))
                    risks, mapped = site_risks(risk_map, z)
                    scores = candidate_costs(z, risks, config, mapped=mapped)
                    cell["admitted"].append(float(np.mean(scores < INADMISSIBLE)))
                    if scores.min() < INADMISSIBLE:
                        cell["best"].append(float(risks[np.argmin(scores)]))
            for name, cell in cells.items():
                rows.append({"model": name, "candidates": count, "steps": step_count, "sampler": sampler,
                             "projection": config.projection, "p50_ms": 1e3 * float(np.median(cell["times"])),
                             "p90_ms": 1e3 * float(np.percentile(cell["times"], 90)),
                             "glideslope_violating_share": float(np.mean(cell["violated"])),
                             "admitted_share": float(np.mean(cell["admitted"])),
                             "best_risk_mean": float(np.mean(cell["best"])) if cell["best"] else math.nan,
                             "load": os.getloadavg()[0]})
    return rows


def planner_rows(pipeline, requests, candidates, steps, sampler="ddim"):
    """``Planner.plan`` on every request with ``candidates`` × ``steps``: a summary dict."""
    planner = Planner(pipeline, dataclasses.replace(PlannerConfig(), candidates=candidates, steps=steps,
                                                    sampler=sampler))
    planner.warm_up()
    plans, latencies = [], []
    for state, risk_map in requests:
        start = time.perf_counter()
        plans.append(planner.plan(state, risk_map))
        latencies.append(time.perf_counter() - start)
    accepted = [p for p in plans if p.status.accepted]

    def median(values):
        return float(np.median(values)) if len(values) else math.nan

    return {"candidates": candidates, "steps": steps, "sampler": sampler, "n": len(plans),
            "accepted": len(accepted), "p50_s": median(latencies), "p90_s": float(np.percentile(latencies, 90)),
            "sampling_p50_ms": 1e3 * median([p.time_sampling for p in plans]),
            "refinements_mean": float(np.mean([p.refinements for p in plans])),
            "from_candidate": sum(p.selected >= 0 for p in accepted),
            "scvx_iterations_median": median([p.scvx_iterations for p in accepted]),
            "landing_risk_mean": float(np.mean([p.landing_risk for p in accepted])) if accepted else math.nan,
            "t_f": [p.t_f if p.status.accepted else math.nan for p in plans]}


def matched_statistics(teacher, student, n=500, steps=(20, 5), seed=1):
    """Per channel worst ``|Δmean| / IQR`` and std ratio range, student vs teacher and teacher vs
    teacher (another seed), on the first ``n`` held-out Table 2 conditions (stream ``seed``)."""
    conditions = table2_conditions(n, seed=seed)
    out = {}
    for step_count in steps:
        reference = ComposedSampler(teacher).sample(n, steps=step_count, seed=0, condition=conditions)
        pairs = {"student": ComposedSampler(student).sample(n, steps=step_count, seed=0, condition=conditions),
                 "teacher_other_seed": ComposedSampler(teacher).sample(n, steps=step_count, seed=7,
                                                                       condition=conditions)}
        out[step_count] = {}
        for name, samples in pairs.items():
            rows = channel_statistics(samples, reference, teacher.scaler.unit)
            paired = np.nanmax(np.abs(samples - reference) / teacher.scaler.unit, axis=(1, 2))
            out[step_count][name] = {
                "worst_mean_diff_iqr": max(row["mean_diff_iqr"] for row in rows),
                "std_ratio_range": [min(r["std_ratio_min"] for r in rows if r["std_ratio_min"] is not None),
                                    max(r["std_ratio_max"] for r in rows if r["std_ratio_max"] is not None)],
                "per_channel_mean_diff_iqr": {L.CHANNEL_NAMES[row["index"]]: row["mean_diff_iqr"] for row in rows},
                "paired_worst_iqr_median": float(np.median(paired)),
                "finite_share": float(np.mean(np.all(np.isfinite(samples), axis=(1, 2))))}
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--teacher", help="energy model file (default: the bundled model)")
    parser.add_argument("--student", required=True, help="distilled eps model file")
    parser.add_argument("--requests", type=int, default=10, help="planner requests for the sampling grid")
    parser.add_argument("--plans", type=int, default=20, help="planner requests for whole plans (0: skip)")
    parser.add_argument("--plan-settings", default="64x10:teacher,64x10:student,16x3:student,32x5:student",
                        help="CANDIDATESxSTEPS:MODEL,... for whole plans")
    parser.add_argument("--matched", type=int, default=500, help="samples for the matched statistics (0: skip)")
    parser.add_argument("--skip-grid", action="store_true")
    parser.add_argument("--out", default="out/sampling_speed/report.json")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    models = {"teacher": TrajectoryPipeline.from_file(args.teacher, device="cpu"),
              "student": TrajectoryPipeline.from_file(args.student, device="cpu")}
    report = {"load_before": os.getloadavg(), "threads": torch.get_num_threads()}
    if not args.skip_grid:
        requests = planner_requests(args.requests, seed=0)
        report["grid"] = sampling_grid(models, requests, config=PlannerConfig(projection=False))
        report["grid_projection"] = sampling_grid(models, requests)
        report["grid_dpmpp2m"] = sampling_grid(models, requests, candidates=(16, 64), steps=(3, 5, 10),
                                               sampler="dpmpp2m")
        report["load_after_grid"] = os.getloadavg()
        figures.plot_sampling_grid({"negation": report["grid"], "projection (the planner's)":
                                    report["grid_projection"]}, Path(args.out).with_suffix(".png"))
    if args.plans:
        requests = planner_requests(args.plans, seed=11)
        report["plans"] = []
        for setting in args.plan_settings.split(","):
            size, name = setting.split(":")
            count, step_count = (int(v) for v in size.split("x"))
            report["plans"].append(dict(planner_rows(models[name], requests, count, step_count), model=name))
            print(json.dumps({k: v for k, v in report["plans"][-1].items() if k != "t_f"}), flush=True)
        report["load_after_plans"] = os.getloadavg()
    if args.matched:
        report["matched"] = matched_statistics(models["teacher"], models["student"], n=args.matched)
        report["load_after_matched"] = os.getloadavg()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=1, default=float))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
