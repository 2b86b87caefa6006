"""``difftraj evaluate keep-outs --planner``: the planner itself around one volume, beside SCvx from a straight
line and from three starts, with the mean-substitution control.

Requests (stream ``seed``): the start state of a Table 2 draw with the planner's vehicle and wet mass (as
:func:`~difftraj_ros.studies.samples.requests`); its touchdown is the planner's free-site divert on a safe map;
one volume of ``shape`` (:func:`~difftraj_ros.studies.keep_out_study.draw_dome`) on the path to it. The map is
risky (1) everywhere except a disc of :data:`SAFE_RADIUS` around that touchdown, so every method lands there.

Methods: ``planner``: :meth:`~difftraj_ros.planning.planner.Planner.plan` with the volume (the default
composition: site-hidden samples projected out of the volume, candidates passing it on different sides in
different regions, the two best passage classes refined); ``mean``: the same planner with its samples replaced
by copies of their mean (the control: the class choice must come from the samples); ``straight`` and
``best_of_three``: SCvx to the touchdown from the straight line, and the best of the straight line and the
left and right detours (:func:`~difftraj_ros.studies.keep_out_study.scvx_methods`). A planner plan is accepted by
the planner's own checks, which include the dense propagated keep-out test; the SCvx methods by
:func:`~difftraj_ros.studies.keep_out_study.accepted`. A request is *two-sided* when the planner's samples pass
the volume in two classes or more.
"""

import time

import numpy as np

from difftraj_ros.core import layout as L
from difftraj_ros.core.risk_map import RiskMap
from difftraj_ros.planning.baseline import baseline_plan
from difftraj_ros.planning.sampling import ensemble_mean
from difftraj_ros.scvx.detours import CLASSES, passage_class
from difftraj_ros.studies.keep_out_study import draw_dome, scvx_methods
from difftraj_ros.vehicle.distribution import ProblemDistribution, problem_rng
from difftraj_ros.vehicle.problem import Problem

SAFE_RADIUS = 1.0   # m, the safe disc around the touchdown (at 0.25 the site boxes on its rim miss the touchdown)
MAP_CELLS, MAP_RESOLUTION = 80, 0.1
PLANNER_METHODS = ("straight", "best_of_three", "planner", "mean")


def site_map(touchdown):
    """An 80 × 80 map of 0.1 m over the landing box, risk 1 except within :data:`SAFE_RADIUS` of ``touchdown``."""
    centers = -4.0 + MAP_RESOLUTION * (np.arange(MAP_CELLS) + 0.5)
    x, y = np.meshgrid(centers, centers)
    risk = np.where(np.hypot(x - touchdown[0], y - touchdown[1]) <= SAFE_RADIUS, 0.0, 1.0)
    return RiskMap(risk, (-4.0, -4.0), MAP_RESOLUTION)


def keep_out_requests(n, seed, config, shape):
    """``[(state (14,), touchdown (2,), volume, problem)]``: the requests of the module docstring; ``problem`` is
    the fixed-site SCvx problem with the volume."""
    safe = RiskMap(np.zeros((MAP_CELLS, MAP_CELLS)), (-4.0, -4.0), MAP_RESOLUTION)
    distribution, mass = ProblemDistribution(), Problem().m_wet
    out, index = [], 0
    while len(out) < n:
        rng = problem_rng(seed, index)
        index += 1
        state = distribution.sample(rng).x0
        state[L.M] = mass
        free = baseline_plan(state, safe, config)
        if not free.status.accepted:
            continue
        touchdown = np.asarray(free.landing_site, float)
        problem = config.problem_for(state, touchdown)
        volume = draw_dome(problem, touchdown, rng, shape)
        if volume is not None:
            out.append((state, touchdown, volume, problem.replace(keep_outs=(volume,))))
    return out


def _plan_row(plan, elapsed, problem, volume, candidates):
    accepted = bool(plan.status.accepted)
    samples = np.asarray(plan.candidates)[:candidates]   # the samples, without their mean
    return {"accepted": accepted, "reason": plan.message[:200] if not accepted else "accepted",
            "t_f": plan.t_f if accepted else None, "time_s": elapsed, "refinements": plan.refinements,
            "class": passage_class(problem, volume, plan.trajectory, plan.t_f) if accepted else None,
            "sample_classes": {c: sum(passage_class(problem, volume, z) == c for z in samples) for c in CLASSES}}


def _with_mean_samples(selection):
    """``selection`` (the composition) sampling copies of its samples' mean; returns the undo."""
    sampling = selection.sampling
    original = sampling.site_hidden

    def copies_of_mean(context, init=None):
        samples = original(context, init)
        return None if samples is None else np.repeat(ensemble_mean(samples)[None], len(samples), axis=0)

    sampling.site_hidden = copies_of_mean
    return lambda: setattr(sampling, "site_hidden", original)


def evaluate_request(planner, state, touchdown, volume, problem, settings):
    """One request's row: each of :data:`PLANNER_METHODS`."""
    risk_map = site_map(touchdown)
    runs, methods = scvx_methods(problem, settings)
    for method in ("planner", "mean"):
        undo = _with_mean_samples(planner.selections["composition"]) if method == "mean" else (lambda: None)
        try:
            begin = time.perf_counter()
            plan = planner.plan(state, risk_map, keep_outs=(volume,))
            methods[method] = _plan_row(plan, time.perf_counter() - begin, problem, volume, planner.config.candidates)
        finally:
            undo()
    return {"volume": volume.to_dict(), "landing_site": touchdown.tolist(), "methods": methods,
            "two_sided": sum(k > 0 for k in methods["planner"]["sample_classes"].values()) > 1,
            "classes": sorted({run["class"] for run in runs.values() if run["accepted"]})}


def evaluate_planner_keep_outs(planner, n, seed, settings, shape="dome"):
    """The study of the module docstring: ``{"n", "seed", "shape", "rows", "wall_s"}``."""
    started = time.perf_counter()
    rows = [evaluate_request(planner, *request, settings)
            for request in keep_out_requests(n, seed, planner.config, shape)]
    return {"n": n, "seed": seed, "shape": shape, "rows": rows, "wall_s": time.perf_counter() - started}


def _summary(rows, method):
    runs = [row["methods"][method] for row in rows]
    straight = [row["methods"]["straight"] for row in rows]
    ratios = [r["t_f"] / s["t_f"] for r, s in zip(runs, straight) if r["accepted"] and s["accepted"]]
    times = [r["time_s"] for r in runs]
    return (sum(r["accepted"] for r in runs), float(np.median(ratios)) if ratios else float("nan"),
            float(np.percentile(times, 50)) if times else float("nan"),
            float(np.percentile(times, 90)) if times else float("nan"))


def format_planner_report(report):
    """Per method: accepted, median t_f over the straight line's (both accepted), p50/p90 time; the same on the
    two-sided requests; the classes the planner's plans and samples took."""
    rows = report["rows"]
    two_sided = [row for row in rows if row["two_sided"]]
    lines = [f"{len(rows)} requests (seed {report['seed']}), one {report['shape']} each, the planner's vehicle; "
             f"{len(two_sided)} two-sided; {report['wall_s']:.1f} s in all",
             f"{'method':<16}{'accepted':>10}{'t_f / straight':>16}{'p50 s':>8}{'p90 s':>8}"
             f"{'two-sided: accepted':>22}{'t_f / straight':>16}"]
    for method in PLANNER_METHODS:
        accepted, ratio, p50, p90 = _summary(rows, method)
        side = _summary(two_sided, method) if two_sided else (0, float("nan"), 0.0, 0.0)
        lines.append(f"{method:<16}{accepted:>6}/{len(rows):<3} {ratio:>15.4f}{p50:>8.3f}{p90:>8.3f}"
                     f"{side[0]:>16}/{len(two_sided):<5}{side[1]:>16.4f}")
    for method in ("planner", "mean"):
        plans = {c: sum(row["methods"][method]["class"] == c for row in rows) for c in CLASSES}
        samples = {c: sum(row["methods"][method]["sample_classes"][c] for row in rows) for c in CLASSES}
        lines.append(f"{method}: plans " + ", ".join(f"{c} {k}" for c, k in plans.items())
                     + "; samples " + ", ".join(f"{c} {k}" for c, k in samples.items()))
    return "\n".join(lines)
