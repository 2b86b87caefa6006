"""``difftraj evaluate glideslope|risk|inpainting``: composed sampling against the plain model.

All trajectories are ``(N, K, 17)`` arrays in the physical (non-dimensional) layout of
:mod:`difftraj_ros.core.layout`; positions and risk-map coordinates share the same units. Plain and
composed samples of one comparison are drawn with the same seed, so they start from the same
noise and differ only by the composition.

- glideslope (the paper's "Flexible Constraint Enforcement"): segment ``k`` (node ``k < K − 1``)
  violates the glideslope when it lies outside the cone with apex at the sample's own landing
  node, ``tan γ ‖(r_k − r_{K−1})_xy‖ > (r_k − r_{K−1})_z``. Reported: the share of all
  ``n (K − 1)`` segments violating it and the share of trajectories with any violation.
  The paper: 950 segments of 50 trajectories at 30°, 4.5 % composed vs almost 10 % plain.
- landing risk ("Multi-Landing Site Selection"): the share of trajectories whose landing point
  (node ``K − 1``, x–y) has risk ``R > threshold`` (10 %) on seeded random risk maps. Map ``i``
  is ``random_obstacle_field(default_rng(seed + i))``; its plain and composed sets are both
  sampled with seed ``seed + i``, so every map gets its own paired plain set (the plain samples
  do not depend on the map). The paper: under 7 % composed vs 11 % plain.
- inpainting ("State and Control Conditioning"): the worst error on the constrained entries
  (the returned trajectories meet them exactly; the sampler's own ``x_0`` before the final
  overwrite is reported too, which is float32 round-off through the scaler) and the split of
  samples passing left and right of a waypoint (:func:`left_of_waypoint`).
- cost: time per sample of each composition against the plain model, with and without MCMC.

A conditioned model is sampled as the planner samples it (``planner_view``): sample
``j`` conditioned on the initial state and vehicle of Table 2 draw ``j`` of stream 3 (for the
inpainting study: on the inpainted initial state with the default vehicle), the landing site
hidden, so that the composition chooses the site.

Goals (reported, not asserted): composed glideslope violations ``≤ 1 %`` of segments, composed
high-risk landings ``≤ 2 %`` of trajectories, both strictly below the plain model's.
A non-finite (diverged) sample counts as violating and as a high-risk landing.
Plots live in :mod:`difftraj_ros.studies.figures`; nothing here needs ROS. The four evaluations
share one module (~450 lines) because they share the risk fields, timing and report helpers.
"""

import json
import time
from pathlib import Path

import numpy as np
import torch

from difftraj_ros.composition import energies
from difftraj_ros.composition.composed import ComposedSampler, CompositionConfig
from difftraj_ros.composition.inpainting import Inpainting
from difftraj_ros.core.risk_map import RiskMap, random_obstacle_field
from difftraj_ros.data.conditions import state_condition, table2_conditions
from difftraj_ros.studies import figures
from difftraj_ros.studies.reporting import format_number, json_safe

GLIDESLOPE_DEG = 30.0
GLIDESLOPE_GOAL = 0.01      # composed share of violating segments
RISK_THRESHOLD = 0.1
RISK_GOAL = 0.02            # composed share of trajectories landing where R > threshold
PAPER_GLIDESLOPE = {"composed": 0.045, "plain": 0.10, "segments": 950, "trajectories": 50,
                    "note": "4.5 % composed vs almost 10 % plain, glideslope 30°"}
PAPER_RISK = {"composed": 0.07, "plain": 0.11,
              "note": "under 7 % composed vs 11 % plain land where risk > 10 %"}
FIGURE_MAPS = 4             # risk maps drawn as heatmaps

# Inpainted initial state (node 0, the 14 state channels): r, v, q = identity, ω = 0, m;
# inside the training distribution (Table 2).
DEFAULT_INITIAL_STATE = (1.5, -1.0, 3.0, -0.3, -0.4, -0.8, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 4.0)
WAYPOINT_NODE = 10
AFTER_WAYPOINT_NODE = 15    # the node whose side of the start → waypoint line is counted
MCMC_VARIANTS = ("ula", "mala", "hmc")


# --- glideslope ---------------------------------------------------------------------------------

def planner_view(pipeline, conditions):
    """Sampling options ``{condition, use_site: False}`` for a conditioned pipeline, ``{}`` otherwise: the
    planner's view (start state and vehicle, the landing site hidden, so the composition chooses it);
    an unconditioned model samples its prior."""
    return {"condition": conditions, "use_site": False} if pipeline.conditioned else {}


def glideslope_violations(trajectories, glideslope_deg):
    """``(N, K, 17) -> (N, K − 1)`` bool: :func:`energies.glideslope_violated` in float64."""
    z = torch.as_tensor(np.asarray(trajectories, float))
    return energies.glideslope_violated(z, glideslope_deg).numpy()


def glideslope_summary(trajectories, glideslope_deg, seconds):
    """Violation counts and shares of one set; ``seconds``: the wall time that sampled it."""
    violated = glideslope_violations(trajectories, glideslope_deg)
    return {"segments": int(violated.size), "violating_segments": int(violated.sum()),
            "segment_share": float(violated.mean()), "trajectory_share": float(violated.any(axis=1).mean()),
            "per_node_share": violated.mean(axis=0).tolist(), "time_per_sample_s": seconds / len(trajectories)}


def evaluate_glideslope(pipeline, config=None, n=50, glideslope_deg=GLIDESLOPE_DEG, seed=0, sampler="ddim",
                        steps=None, mcmc=None, out_dir=None):
    """``n`` plain and ``n`` glideslope-composed samples (same seed), their violation shares.

    ``config``: a :class:`CompositionConfig` (default: built-in); ``mcmc`` overrides its kind
    for the composed set. ``steps`` None is the sampler's default. With ``out_dir``, writes
    ``report.json``, ``glideslope_side_view.png`` and ``glideslope_per_node.png`` there.
    Returns the report, a JSON-serializable dict (see :func:`format_glideslope_report`).
    """
    composed_sampler = ComposedSampler(pipeline, config, glideslope_deg=glideslope_deg, mcmc=mcmc)
    pair = _sample_pair(pipeline, composed_sampler, n, seed=seed, sampler=sampler, steps=steps,
                        **planner_view(pipeline, table2_conditions(n)))
    (plain, plain_s), (composed, composed_s) = pair["plain"], pair["composed"]
    report = {"evaluation": "glideslope", "glideslope_deg": float(glideslope_deg), "n": int(n), "seed": int(seed),
              "sampler": sampler, "steps": steps, "mcmc": composed_sampler.kind,
              "plain": glideslope_summary(plain, glideslope_deg, plain_s),
              "composed": glideslope_summary(composed, glideslope_deg, composed_s)}
    report = _with_goal(report, "segment_share", GLIDESLOPE_GOAL, PAPER_GLIDESLOPE)
    if out_dir is not None:
        out_dir = Path(out_dir)
        paths = [figures.plot_glideslope_side_view(plain, composed, glideslope_deg,
                                                   out_dir / "glideslope_side_view.png"),
                 figures.plot_glideslope_per_node(report["plain"]["per_node_share"],
                                                  report["composed"]["per_node_share"], glideslope_deg,
                                                  out_dir / "glideslope_per_node.png")]
        _write_report(report, paths, out_dir)
    return report


# --- landing risk -------------------------------------------------------------------------------

def landing_risk(trajectories, risk_map):
    """Risk ``R(x, y)`` at the landing node ``K − 1`` of each trajectory, ``(N, K, 17) -> (N,)``.

    Bilinear :meth:`RiskMap.lookup` (clamped outside the map); NaN where the landing point is not
    finite.
    """
    landing = np.asarray(trajectories, float)[:, -1, :2]
    finite = np.all(np.isfinite(landing), axis=1)
    risk = np.full(len(landing), np.nan)
    risk[finite] = risk_map.lookup(landing[finite])
    return risk


def high_risk(risk, threshold=RISK_THRESHOLD):
    """``(N,)`` bool: ``risk > threshold``, or NaN (a diverged sample)."""
    return ~(np.asarray(risk, float) <= threshold)


def _with_goal(report, share_key, goal, paper):
    """``report`` plus its goal verdict, the paper's figures and an empty figure list, JSON-safe."""
    return json_safe({**report, "goal": _goal(report, share_key, goal), "paper": paper, "figures": []})


def _share(row, variant):
    """The high-risk landing share of ``variant`` (plain or composed) in one per-map row."""
    return row[variant]["high_risk_share"]


def risk_summary(risk, threshold, seconds):
    """High-risk count and share and mean finite landing risk of ``risk (N,)``, sampled in ``seconds``."""
    risk = np.asarray(risk, float)
    finite = risk[np.isfinite(risk)]
    flagged = high_risk(risk, threshold)
    return {"n": int(risk.size), "high_risk": int(flagged.sum()), "high_risk_share": float(flagged.mean()),
            "mean_risk": float(finite.mean()) if finite.size else None, "time_per_sample_s": seconds / risk.size}


def risk_field(seed):
    """The seeded random risk map ``RiskMap.from_obstacles(random_obstacle_field(default_rng(seed)))``
    and its obstacle count."""
    obstacles = random_obstacle_field(np.random.default_rng(seed))
    return RiskMap.from_obstacles(obstacles), len(obstacles)


def evaluate_risk(pipeline, config=None, maps=20, n_per_map=50, seed=0, threshold=RISK_THRESHOLD, sampler="ddim",
                  steps=None, mcmc=None, out_dir=None):
    """High-risk landing shares of plain and risk-composed samples over ``maps`` random risk maps.

    Map ``i`` is :func:`risk_field` ``(seed + i)``; its plain and composed sets are ``n_per_map``
    samples each with seed ``seed + i``. ``threshold``: the risk above which a landing counts as
    high-risk (the composition's own ``risk.threshold`` τ is a different quantity, from
    ``config``). With ``out_dir``, writes ``report.json``, ``risk_maps.png`` (the first
    ``FIGURE_MAPS`` maps with their landing points) and ``risk_per_map.png``. Returns the report
    (see :func:`format_risk_report`).
    """
    if maps < 1:
        raise ValueError(f"maps must be >= 1, got {maps}")
    rows, risks, seconds, drawn = [], {"plain": [], "composed": []}, {"plain": 0.0, "composed": 0.0}, []
    for i in range(maps):
        risk_map, obstacles = risk_field(seed + i)
        composed_sampler = ComposedSampler(pipeline, config, risk_map=risk_map, mcmc=mcmc)
        pair = _sample_pair(pipeline, composed_sampler, n_per_map, seed=seed + i, sampler=sampler, steps=steps,
                            **planner_view(pipeline, table2_conditions(n_per_map)))
        row, landings = {"map": i, "seed": seed + i, "obstacles": obstacles}, {}
        for name, (z, s) in pair.items():
            risk = landing_risk(z, risk_map)
            risks[name].append(risk)
            seconds[name] += s
            row[name] = risk_summary(risk, threshold, s)
            landings[name] = (z[:, -1, :2], high_risk(risk, threshold))
        rows.append(row)
        if i < FIGURE_MAPS:
            drawn.append((risk_map, landings))
    report = {"evaluation": "risk", "maps": int(maps), "n_per_map": int(n_per_map), "seed": int(seed),
              "threshold": float(threshold), "sampler": sampler, "steps": steps, "mcmc": composed_sampler.kind,
              **{name: risk_summary(np.concatenate(risks[name]), threshold, seconds[name]) for name in risks},
              "maps_composed_better": sum(_share(r, "composed") < _share(r, "plain") for r in rows),
              "maps_composed_worse": sum(_share(r, "composed") > _share(r, "plain") for r in rows),
              "per_map": rows}
    report = _with_goal(report, "high_risk_share", RISK_GOAL, PAPER_RISK)
    if out_dir is not None:
        out_dir = Path(out_dir)
        paths = [figures.plot_risk_landings(drawn, threshold, out_dir / "risk_maps.png"),
                 figures.plot_risk_per_map([r["plain"]["high_risk_share"] for r in rows],
                                           [r["composed"]["high_risk_share"] for r in rows], threshold,
                                           out_dir / "risk_per_map.png")]
        _write_report(report, paths, out_dir)
    return report


# --- inpainting ---------------------------------------------------------------------------------

def left_of_waypoint(trajectories, waypoint, after_node=AFTER_WAYPOINT_NODE):
    """``(N,)`` bool: after the waypoint the trajectory heads to the left of the start → waypoint line.

    Seen from above (z up), in x–y: ``cross_z(w − r_0, r_after − w) > 0`` with ``w`` the waypoint
    ``(2,)``, ``r_0`` the trajectory's node-0 and ``r_after`` its node-``after_node`` position.
    Everything else (a negative cross product, exactly 0, or NaN) is right.
    """
    z = np.asarray(trajectories, float)
    waypoint = np.asarray(waypoint, float)
    towards = waypoint - z[:, 0, :2]
    onwards = z[:, after_node, :2] - waypoint
    return towards[:, 0] * onwards[:, 1] - towards[:, 1] * onwards[:, 0] > 0


def side_split(trajectories, waypoint, after_node=AFTER_WAYPOINT_NODE):
    """``left``, ``right`` (counts, summing to N) and ``left_share`` of :func:`left_of_waypoint`."""
    left = left_of_waypoint(trajectories, waypoint, after_node)
    return {"left": int(left.sum()), "right": int(left.size - left.sum()), "left_share": float(left.mean())}


def waypoint_constraints(node, xy, horizon):
    """``r_x``, ``r_y`` of ``node`` fixed to ``xy (2,)``: an :class:`Inpainting`."""
    return Inpainting.from_entries([{"node": int(node), "channel": "r_x", "value": float(xy[0])},
                                    {"node": int(node), "channel": "r_y", "value": float(xy[1])}], horizon)


def evaluate_inpainting(pipeline, n=100, seed=0, sampler="ddim", steps=None, waypoint=None, out_dir=None,
                        initial_state=DEFAULT_INITIAL_STATE, waypoint_node=WAYPOINT_NODE,
                        after_node=AFTER_WAYPOINT_NODE):
    """Inpaint the initial state and a waypoint; constraint error and left/right split.

    ``initial_state (14,)``: node 0's state channels (default ``DEFAULT_INITIAL_STATE``).
    ``waypoint``: ``(r_x, r_y)`` at ``waypoint_node``; default the median node-``waypoint_node``
    x–y of ``n`` samples inpainted with the initial state only (same seed; the median is robust
    to a diverged sample), which are also split left/right as a reference. With ``out_dir``,
    writes ``report.json`` and ``inpainting_top_view.png``. Returns the report (see
    :func:`format_inpainting_report`).
    """
    start = Inpainting.initial_state(initial_state, pipeline.horizon)
    options = {"sampler": sampler, "steps": steps, "seed": seed,
               **planner_view(pipeline, state_condition(initial_state))}
    start_only, start_only_s = _timed(ComposedSampler(pipeline, inpainting=start).sample, n, **options)
    source = "given"
    if waypoint is None:
        waypoint = np.nanmedian(start_only[:, waypoint_node, :2], axis=0)
        source = "median of initial-state-only samples"
    waypoint = np.asarray(waypoint, float)
    constraints = start.merged(waypoint_constraints(waypoint_node, waypoint, pipeline.horizon))
    final_batches = []

    def capture_final(t, x):
        if t == -1:
            final_batches.append(pipeline.to_physical(x))

    samples, samples_s = _timed(ComposedSampler(pipeline, inpainting=constraints).sample, n,
                                callback=capture_final, **options)
    report = {"evaluation": "inpainting", "n": int(n), "seed": int(seed), "sampler": sampler, "steps": steps,
              "initial_state": [float(v) for v in initial_state],
              "waypoint": {"node": int(waypoint_node), "r_x": float(waypoint[0]), "r_y": float(waypoint[1]),
                           "source": source},
              "after_node": int(after_node), "constrained_entries": len(constraints.nodes),
              "max_error": constraints.max_error(samples),
              "max_error_before_overwrite": constraints.max_error(np.concatenate(final_batches)),
              "split": side_split(samples, waypoint, after_node),
              "split_initial_state_only": side_split(start_only, waypoint, after_node),
              "time_per_sample_s": {"initial_state_only": start_only_s / n, "with_waypoint": samples_s / n},
              "figures": []}
    report = json_safe(report)
    if out_dir is not None:
        out_dir = Path(out_dir)
        left = left_of_waypoint(samples, waypoint, after_node)
        paths = [figures.plot_inpainting_top_view(samples, left, np.asarray(initial_state)[:2], waypoint,
                                                  out_dir / "inpainting_top_view.png", background=start_only)]
        _write_report(report, paths, out_dir)
    return report


# --- cost ---------------------------------------------------------------------------------------

def cost_variants(pipeline, config=None, seed=0, glideslope_deg=GLIDESLOPE_DEG):
    """``[(name, ComposedSampler)]``: plain, glideslope, risk (map :func:`risk_field` ``(seed)``),
    inpainting (``DEFAULT_INITIAL_STATE``) and glideslope with each MCMC kind of ``MCMC_VARIANTS``."""
    risk_map, _ = risk_field(seed)
    start = Inpainting.initial_state(DEFAULT_INITIAL_STATE, pipeline.horizon)
    variants = [("plain", ComposedSampler(pipeline, config, mcmc="none")),
                ("glideslope", ComposedSampler(pipeline, config, glideslope_deg=glideslope_deg, mcmc="none")),
                ("risk", ComposedSampler(pipeline, config, risk_map=risk_map, mcmc="none")),
                ("inpainting", ComposedSampler(pipeline, config, inpainting=start, mcmc="none"))]
    variants += [(f"glideslope + {kind}", ComposedSampler(pipeline, config, glideslope_deg=glideslope_deg, mcmc=kind))
                 for kind in MCMC_VARIANTS]
    return variants


def evaluate_cost(pipeline, config=None, n=100, seed=0, steps=None, sampler="ddim", out_dir=None):
    """Wall time per sample of each of :func:`cost_variants`, ``n`` samples each.

    One plain sample is drawn first so that one-off start-up (CUDA context, kernels) is not
    charged to the first row. ``relative_to_plain``: time per sample over the plain model's.
    With ``out_dir``, writes ``report.json``. Returns the report (see :func:`format_cost_report`).
    """
    config = config or CompositionConfig()
    ComposedSampler(pipeline, config).sample(1, sampler=sampler, steps=steps, seed=seed)
    view = planner_view(pipeline, state_condition(DEFAULT_INITIAL_STATE))
    rows = []
    for name, composed_sampler in cost_variants(pipeline, config, seed):
        _, seconds = _timed(composed_sampler.sample, n, sampler=sampler, steps=steps, seed=seed, **view)
        rows.append({"variant": name, "mcmc": composed_sampler.kind, "seconds": seconds,
                     "time_per_sample_s": seconds / n})
    plain = rows[0]["time_per_sample_s"]
    for row in rows:
        row["relative_to_plain"] = row["time_per_sample_s"] / plain
    report = json_safe({
        "evaluation": "cost", "n": int(n), "seed": int(seed), "sampler": sampler, "steps": steps,
        "device": str(pipeline.device), "mcmc_steps": config.mcmc.steps,
        "mcmc_t_min_fraction": config.mcmc.t_min_fraction, "rows": rows, "figures": []})
    if out_dir is not None:
        _write_report(report, [], Path(out_dir))
    return report


# --- shared -------------------------------------------------------------------------------------

def _timed(sample, n, **options):
    """``(sample(n, **options), wall seconds)``."""
    start = time.perf_counter()
    result = sample(n, **options)
    return result, time.perf_counter() - start


def _sample_pair(pipeline, composed_sampler, n, **options):
    """``{"plain": (z, seconds), "composed": (z, seconds)}``: ``n`` samples of each, same ``options``."""
    return {"plain": _timed(ComposedSampler(pipeline).sample, n, **options),
            "composed": _timed(composed_sampler.sample, n, **options)}


def _goal(report, key, goal):
    """``composed_max``, ``met`` (composed ≤ goal) and ``better_than_plain`` (strictly) for share ``key``."""
    composed, plain = report["composed"][key], report["plain"][key]
    return {"composed_max": goal, "met": composed <= goal, "better_than_plain": composed < plain}


def _write_report(report, paths, out_dir):
    """Record the figure names in ``report`` and write it as ``out_dir/report.json``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    report["figures"] = [Path(path).name for path in paths]
    with open(out_dir / "report.json", "w") as f:
        json.dump(report, f, indent=2, allow_nan=False)


# --- text reports -------------------------------------------------------------------------------

def format_glideslope_report(report):
    """The glideslope report as a text table: plain, composed and the paper's numbers."""
    plain, composed, paper = report["plain"], report["composed"], report["paper"]
    lines = [f"glideslope {report['glideslope_deg']:g}°: {report['n']} plain and {report['n']} composed samples "
             f"({_run(report)})",
             "",
             f"{'':<34} {'plain':>10} {'composed':>10}",
             f"{'violating segments':<34} {_count(plain, 'violating_segments', 'segments'):>10} "
             f"{_count(composed, 'violating_segments', 'segments'):>10}",
             _row("share of segments", plain["segment_share"], composed["segment_share"], _percent),
             _row("trajectories with any violation", plain["trajectory_share"], composed["trajectory_share"],
                  _percent),
             _row("time per sample", plain["time_per_sample_s"], composed["time_per_sample_s"], _seconds),
             _row("paper (50 trajectories, 30°)", paper["plain"], paper["composed"], _percent),
             "",
             _goal_line(report["goal"], "of segments")]
    return "\n".join(lines)


def format_risk_report(report):
    """The risk report as a text table: one row per map, then the pooled shares and the paper's."""
    threshold = report["threshold"]
    lines = [f"landing risk > {100 * threshold:g} %: {report['maps']} random maps x {report['n_per_map']} plain "
             f"and composed samples ({_run(report)})",
             "",
             f"{'map':>4} {'seed':>5} {'obst.':>5} {'plain high':>11} {'composed high':>14} "
             f"{'plain mean R':>13} {'composed mean R':>16}"]
    for row in report["per_map"]:
        lines.append(f"{row['map']:>4} {row['seed']:>5} {row['obstacles']:>5} "
                     f"{_percent(_share(row, 'plain')):>11} {_percent(_share(row, 'composed')):>14} "
                     f"{format_number(row['plain']['mean_risk'], '.3f'):>13} "
                     f"{format_number(row['composed']['mean_risk'], '.3f'):>16}")
    plain, composed, paper = report["plain"], report["composed"], report["paper"]
    lines += ["",
              f"{'':<34} {'plain':>10} {'composed':>10}",
              f"{'high-risk landings':<34} {_count(plain, 'high_risk', 'n'):>10} "
              f"{_count(composed, 'high_risk', 'n'):>10}",
              _row("share of trajectories", plain["high_risk_share"], composed["high_risk_share"], _percent),
              _row("mean landing risk", plain["mean_risk"], composed["mean_risk"], lambda v: format_number(v, ".3f")),
              _row("time per sample", plain["time_per_sample_s"], composed["time_per_sample_s"], _seconds),
              _row("paper (composed: under)", paper["plain"], paper["composed"], _percent),
              f"maps where composed is better / worse: {report['maps_composed_better']} / "
              f"{report['maps_composed_worse']} of {report['maps']}",
              "",
              _goal_line(report["goal"], "of trajectories")]
    return "\n".join(lines)


def format_inpainting_report(report):
    """The inpainting report: constraint errors and the left/right split at the waypoint."""
    waypoint, split, reference = report["waypoint"], report["split"], report["split_initial_state_only"]
    times = report["time_per_sample_s"]
    return "\n".join([
        f"inpainting: {report['n']} samples ({report['sampler']}, {_steps(report)} steps, seed {report['seed']}), "
        f"{report['constrained_entries']} constrained entries",
        f"initial state (node 0): {', '.join(f'{v:g}' for v in report['initial_state'])}",
        f"waypoint: node {waypoint['node']}, (r_x, r_y) = ({waypoint['r_x']:.3f}, {waypoint['r_y']:.3f}) "
        f"({waypoint['source']})",
        f"worst error on constrained entries: {format_number(report['max_error'], '.3g')} "
        f"(sampler's x_0 before the overwrite: {format_number(report['max_error_before_overwrite'], '.3g')})",
        f"side of the start → waypoint line at node {report['after_node']}: "
        f"left {split['left']}, right {split['right']} ({_percent(split['left_share'])} left); "
        f"initial state only: left {reference['left']}, right {reference['right']}",
        f"time per sample: {_seconds(times['with_waypoint'])} "
        f"(initial state only: {_seconds(times['initial_state_only'])})",
    ])


def format_cost_report(report):
    """The cost report as a text table, one row per variant."""
    lines = [f"cost: {report['n']} samples per variant ({report['sampler']}, {_steps(report)} steps, "
             f"{report['device']}; MCMC {report['mcmc_steps']} steps per level for t ≥ "
             f"{report['mcmc_t_min_fraction']:g} T)",
             "",
             f"{'variant':<20} {'per sample':>12} {'total':>10} {'x plain':>8}"]
    for row in report["rows"]:
        lines.append(f"{row['variant']:<20} {_seconds(row['time_per_sample_s']):>12} {_seconds(row['seconds']):>10} "
                     f"{format_number(row['relative_to_plain'], '.2f'):>8}")
    return "\n".join(lines)


def _run(report):
    return f"{report['sampler']}, {_steps(report)} steps, seed {report['seed']}, mcmc {report['mcmc']}"


def _steps(report):
    return "default" if report["steps"] is None else str(report["steps"])


def _row(label, plain, composed, text):
    return f"{label:<34} {text(plain):>10} {text(composed):>10}"


def _count(summary, count, total):
    return f"{summary[count]}/{summary[total]}"


def _goal_line(goal, unit):
    return (f"goal: composed ≤ {_percent(goal['composed_max'])} {unit}: {'met' if goal['met'] else 'NOT met'}; "
            f"strictly better than plain: {'yes' if goal['better_than_plain'] else 'NO'}")


def _percent(value):
    return "n/a" if value is None else f"{100 * value:.1f}%"


def _seconds(value):
    return "n/a" if value is None else f"{value:.3g} s"
