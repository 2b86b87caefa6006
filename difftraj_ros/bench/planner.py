"""``difftraj bench planner``: the planner node's latency, acceptance and log size, beside the no-model baseline.

A real :class:`~planner_node.PlannerNode` and a feeder node share one executor. For each of
``n`` plans the feeder publishes a random Algorithm-1 risk map (:func:`risk_map.random_obstacle_field`)
and a lander state — the initial position, velocity, attitude and rate of a Table 2 draw, with
the configured vehicle's wet mass (3.0 by default: Table 2's masses and thrusts describe other
vehicles) — and the planner plans once. Latency runs from the state's arrival in the planner's
callback to the return of its publish-and-log step, split into sampling / ranking / refining.
With ``reference``, each accepted plan's t_f is compared with :func:`~difftraj_ros.scvx.reference.reference_solve`
of the same problem (state, vehicle and the landing site the plan chose). With ``baseline``, the
planner without a model (:func:`~difftraj_ros.planning.baseline.baseline_plan`) plans the same
request in the same process right after, with the node's configuration; its row goes to
``rows[].baseline``. The comparison is core to core: ``plan_s`` is the planner's own time
(sampling + ranking + refining, as the baseline's ``plan_s``), ``latency_s`` adds the node's
message handling and logging.

:func:`bench_interruptions` (the Planner alone) and :func:`bench_action_cancel` (the node's
``planner/plan_landing`` action) measure how promptly a plan stops on a deadline or a cancel.
"""

import time
from pathlib import Path

import numpy as np
import rclpy
from action_msgs.msg import GoalStatus
from difftraj_msgs.msg import LanderState
from nav_msgs.msg import OccupancyGrid
from rclpy.node import Node
from rclpy.parameter import Parameter
from tqdm import tqdm

from difftraj_ros.core import layout as L
from difftraj_ros.core.risk_map import RiskMap, random_obstacle_field
from difftraj_ros.planning.baseline import baseline_plan
from difftraj_ros.planning.config import renamed
from difftraj_ros.ros import conversions as messages
from difftraj_ros.ros import inputs
from difftraj_ros.ros.interfaces import LANDER_STATE, MAP_QOS, RISK_MAP
from difftraj_ros.ros.planner_node import PlannerNode
from difftraj_ros.ros.runner import in_process_graph
from difftraj_ros.scvx.reference import reference_solve
from difftraj_ros.vehicle.distribution import ProblemDistribution, problem_rng
from difftraj_ros.vehicle.problem import Problem


def bench_planner(n=50, seed=0, out_dir="out/bench_planner", parameters=None, reference=False, baseline=False):
    """Plan ``n`` times; returns ``{"rows": [...], "log_bytes": ..., "parameters": ...}``. Each row holds its
    request, ``state`` (14,) and ``obstacles`` (the map's field as the JSON obstacle list the risk-map
    publisher's ``obstacles_file`` and :func:`~difftraj_ros.core.risk_map.load_risk_map` read), so a row's
    request can be replayed.

    With ``reference``, accepted rows add ``reference_t_f`` and ``t_f_gap_pct`` (100 (t_f / t_f,ref − 1),
    NaN when the reference finds no feasible solution). With ``baseline``, every row adds ``baseline``:
    the same fields for :func:`~difftraj_ros.planning.baseline.baseline_plan` on the same request."""
    distribution, mass = ProblemDistribution(), Problem().m_wet
    rows = []
    with in_process_graph() as (context, executor):
        overrides = {"mcap_dir": str(out_dir), "replan_rate_hz": 0.0, **renamed(parameters or {})}
        planner = PlannerNode(context=context,
                              parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
        executor.add_node(planner)
        feeder = Node("bench_feeder", context=context)
        executor.add_node(feeder)
        state_pub = feeder.create_publisher(LanderState, LANDER_STATE, 10)
        map_pub = feeder.create_publisher(OccupancyGrid, RISK_MAP, MAP_QOS)
        for index in tqdm(range(n), desc="bench planner", unit="plan"):
            problem = distribution.sample(problem_rng(seed, index))
            state = problem.x0
            state[L.M] = mass
            obstacles = random_obstacle_field(np.random.default_rng([seed, index]))
            risk_map = RiskMap.from_obstacles(obstacles)
            stamp = feeder.get_clock().now().to_msg()
            map_msg = messages.risk_map_to_msg(risk_map, stamp, "map")
            state_msg = messages.state_to_msg(state, stamp, "map")
            map_pub.publish(map_msg)
            deadline = time.monotonic() + 10.0
            while not _received(planner.inputs, state_msg, map_msg):
                if time.monotonic() > deadline:
                    raise TimeoutError("the planner did not receive the benchmark's inputs")
                state_pub.publish(state_msg)   # volatile: repeated until the subscription has matched
                executor.spin_once(timeout_sec=0.02)
            plan = planner.plan_now()
            latency = (planner.get_clock().now().nanoseconds - planner.inputs.latest(inputs.STATE).arrival_ns) * 1e-9
            rows.append({"index": index, "latency_s": latency, **_row(plan), "state": state.tolist(),
                         "obstacles": [obstacle.to_mapping() for obstacle in obstacles]})
            if reference and plan.status.accepted:
                rows[-1].update(_reference_gap(planner.planner, state, plan))
            if baseline:
                start = time.perf_counter()
                plain = baseline_plan(state, risk_map, planner.planner.config)
                rows[-1]["baseline"] = {"latency_s": time.perf_counter() - start, **_row(plain)}
        log_path = planner.log.path if planner.log else None
        planner.close_log()
        log_bytes = Path(log_path).stat().st_size if log_path else 0
    return {"n": n, "seed": seed, "parameters": overrides, "log": str(log_path), "log_bytes": log_bytes,
            "rows": rows}


def _received(cache, state_msg, map_msg):
    """Whether the planner's input cache holds these two messages (float32 resolution: the map by its header)."""
    state, risk_map = cache.latest(inputs.STATE), cache.latest(inputs.RISK_MAP)
    return (state is not None and state.msg == state_msg and risk_map is not None
            and risk_map.msg.header == map_msg.header)


def _row(plan):
    """The figures of one :class:`~difftraj_ros.planning.planner.Plan`."""
    return {"status": plan.status.name, "accepted": plan.status.accepted, "message": plan.message,
            "stage": plan.stage, "plan_s": plan.time_sampling + plan.time_ranking + plan.time_refining,
            "time_sampling": plan.time_sampling, "time_ranking": plan.time_ranking,
            "time_refining": plan.time_refining, "refinements": plan.refinements,
            "scvx_iterations": plan.scvx_iterations, "iterations_total": plan.iterations_total,
            "sampled": int(len(plan.candidates)), "landing_risk": plan.landing_risk, "t_f": plan.t_f,
            "fuel": plan.fuel}


def _reference_gap(planner, state, plan):
    """The reference optimum of the plan's problem and the plan's t_f gap to it (%)."""
    problem = planner.config.problem_for(state, tuple(plan.landing_site), planner.horizon)
    best = reference_solve(problem, settings=planner.config.scvx)
    t_ref = best.t_f if best.converged else float("nan")
    return {"reference_t_f": t_ref, "t_f_gap_pct": 100.0 * (plan.t_f / t_ref - 1.0)}


def format_report(report):
    rows = report["rows"]
    latency = np.array([r["latency_s"] for r in rows])
    split = {key: np.array([r[key] for r in rows]) for key in ("time_sampling", "time_ranking", "time_refining")}
    statuses = _counts(r["status"] for r in rows)
    accepted = [r for r in rows if r["accepted"]]
    risks = np.array([r["landing_risk"] for r in accepted] or [np.nan])
    iterations = np.array([r["scvx_iterations"] for r in accepted] or [np.nan])
    p = lambda a, q: float(np.percentile(a, q))  # noqa: E731
    return "\n".join([
        f"planner node, {len(rows)} plans (Table 2 states, random risk maps, seed {report['seed']})",
        f"  latency        p50 {p(latency, 50):.3f} s, p90 {p(latency, 90):.3f} s, max {latency.max():.3f} s"
        " (state arrival -> trajectory published and logged)",
        "  split (p50)    " + ", ".join(f"{k[5:]} {p(v, 50):.3f} s" for k, v in split.items())
        + "; p90 " + ", ".join(f"{k[5:]} {p(v, 90):.3f} s" for k, v in split.items()),
        f"  accepted       {len(accepted)}/{len(rows)} = {100.0 * len(accepted) / len(rows):.1f} %; "
        f"by status {statuses}",
        f"  accepted plans landing risk max {np.nanmax(risks):.3f}; SCvx iterations median "
        f"{np.nanmedian(iterations):.0f}, refinements per plan mean {np.mean([r['refinements'] for r in rows]):.2f}",
        f"  candidates     drawn in {sum(r.get('sampled', 0) > 0 for r in rows)}/{len(rows)} plans (sampled or "
        f"retrieved); by stage "
        f"{_counts(r['stage'] or '-' for r in rows)}; from a candidate: SCvx iterations median "
        f"{_median(r['scvx_iterations'] for r in accepted if r['stage'] == 'candidate')}",
        f"  MCAP log       {report['log_bytes'] / len(rows) / 1024:.0f} KiB per plan ({report['log']})",
    ] + _gap_lines(accepted) + _baseline_lines(rows))


def _counts(values):
    counts = {}
    for value in values:
        counts[value] = counts.get(value, 0) + 1
    return counts


def _median(values):
    values = list(values)
    return f"{np.median(values):.0f}" if values else "-"


def side_by_side(rows):
    """``{"planner": {...}, "baseline": {...}}``: acceptance, p50/p90 ``plan_s``, mean landing risk and
    median t_f and fuel of the accepted plans, for rows with a ``baseline``; plus the median over
    requests both accepted of the planner's t_f (fuel) over the baseline's."""
    rows = [r for r in rows if "baseline" in r]
    summary = {}
    for name, pick in (("planner", lambda r: r), ("baseline", lambda r: r["baseline"])):
        picked = [pick(r) for r in rows]
        accepted = [p for p in picked if p["accepted"]]
        times = np.array([p["plan_s"] for p in picked])
        summary[name] = {"accepted": len(accepted), "n": len(picked), "plan_s_p50": float(np.percentile(times, 50)),
                         "plan_s_p90": float(np.percentile(times, 90)),
                         "landing_risk_mean": float(np.mean([p["landing_risk"] for p in accepted] or [np.nan])),
                         "t_f_median": float(np.median([p["t_f"] for p in accepted] or [np.nan])),
                         "fuel_median": float(np.median([p["fuel"] for p in accepted] or [np.nan]))}
    both = [r for r in rows if r["accepted"] and r["baseline"]["accepted"]]
    for key in ("t_f", "fuel"):
        summary[f"{key}_ratio_median"] = float(np.median([r[key] / r["baseline"][key] for r in both] or [np.nan]))
    return summary


def _baseline_lines(rows):
    if not any("baseline" in r for r in rows):
        return []
    summary = side_by_side(rows)
    lines = ["  side by side   accepted | plan p50 | plan p90 | mean landing risk | median t_f | median fuel"]
    for name in ("planner", "baseline"):
        s = summary[name]
        lines.append(f"    {name:9s}    {s['accepted']:3d}/{s['n']:<3d} | {s['plan_s_p50']:.3f} s  | "
                     f"{s['plan_s_p90']:.3f} s  | {s['landing_risk_mean']:.4f}            | "
                     f"{s['t_f_median']:.3f}      | {s['fuel_median']:.4f}")
    lines.append(f"    planner / baseline (both accepted): median t_f ratio {summary['t_f_ratio_median']:.4f}, "
                 f"median fuel ratio {summary['fuel_ratio_median']:.4f}")
    return lines


def _gap_lines(accepted):
    gaps = np.array([r["t_f_gap_pct"] for r in accepted if "t_f_gap_pct" in r])
    if gaps.size == 0:
        return []
    known = gaps[np.isfinite(gaps)]
    if known.size == 0:
        return [f"  t_f vs reference: no feasible reference for the {gaps.size} accepted plans"]
    return [f"  t_f vs reference (same site) median {np.median(known):+.2f} %, max {known.max():+.2f} %; "
            f"within 1 %: {np.sum(known <= 1.0)}/{gaps.size} (no feasible reference: {gaps.size - known.size})"]


def bench_interruptions(n=10, seed=0, deadlines_s=(0.5, 1.0, 2.0), parameters=None):
    """How promptly a plan stops: cancel latency and deadline overrun of :meth:`Planner.plan` (no ROS).

    For each of ``n`` Table 2 states on random maps: one plan whose ``should_stop`` turns true at a
    uniformly random moment of its first second (latency: from then to the return, s; plans that ended
    before that moment are not counted), and one plan per
    deadline in ``deadlines_s`` (overrun: wall time minus the deadline, s; ≤ 0 when it finished in
    time). ``parameters``: planner-node parameters (``torch_threads`` included). Returns
    ``{"cancel_latency_s": [...], "overrun_s": {deadline: [...]}}``.
    """
    import torch

    from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
    from difftraj_ros.planning.planner import Planner, PlanStatus
    from difftraj_ros.ros.parameters import from_parameters

    settings, config = from_parameters(parameters or {})
    torch.set_num_threads(settings.torch_threads)
    planner = Planner(TrajectoryPipeline.from_file(), config)
    planner.warm_up()
    rng = np.random.default_rng(seed)
    distribution, mass = ProblemDistribution(), Problem().m_wet
    latencies, overruns = [], {d: [] for d in deadlines_s}
    for index in tqdm(range(n), desc="bench interruptions", unit="state"):
        state = distribution.sample(problem_rng(seed, index)).x0
        state[L.M] = mass
        risk_map = RiskMap.from_obstacles(random_obstacle_field(np.random.default_rng([seed, index])))
        stop_at = time.perf_counter() + rng.uniform(0.0, 1.0)
        plan = planner.plan(state, risk_map, deadline_s=60.0, should_stop=lambda: time.perf_counter() >= stop_at)
        if plan.status == PlanStatus.CANCELED:
            latencies.append(time.perf_counter() - stop_at)
        for deadline in deadlines_s:
            start = time.perf_counter()
            planner.plan(state, risk_map, deadline_s=deadline)
            overruns[deadline].append(time.perf_counter() - start - deadline)
    return {"cancel_latency_s": latencies, "overrun_s": overruns}


def format_cancel_latencies(what, latencies):
    """One line: median and max of cancel latencies (s)."""
    if not latencies:
        return f"{what}: no plan was still running when canceled"
    return (f"{what}: cancel latency median {1e3 * np.median(latencies):.0f} ms, max {1e3 * max(latencies):.0f} ms "
            f"({len(latencies)} canceled)")


def format_interruptions(report):
    lines = [format_cancel_latencies("Planner.plan", report["cancel_latency_s"])]
    for deadline, overruns in report["overrun_s"].items():
        lines.append(f"deadline {deadline:g} s: overrun median {1e3 * np.median(overruns):+.0f} ms, "
                     f"max {1e3 * max(overruns):+.0f} ms")
    return "\n".join(lines)


def bench_action_cancel(n=10, seed=0, parameters=None):
    """Cancel latency of the ``planner/plan_landing`` action, s: ``n`` goals from the default state on
    a random map, each canceled at a uniformly random moment of its first second; latency from the
    cancel request to the canceled result at the client (goals that finished first are not counted).
    The planner runs on a :class:`MultiThreadedExecutor`, as in the ``planner`` console script."""
    from difftraj_msgs.action import PlanLanding
    from rclpy.action import ActionClient
    from rclpy.executors import MultiThreadedExecutor

    from difftraj_ros.ros.interfaces import PLAN_ACTION

    context = rclpy.Context()
    rclpy.init(context=context)
    overrides = {"mcap_dir": "", "replan_rate_hz": 0.0, **renamed(parameters or {})}
    planner = PlannerNode(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
    client_node = Node("bench_action_client", context=context)
    executor = MultiThreadedExecutor(num_threads=3, context=context)
    executor.add_node(planner)
    executor.add_node(client_node)

    def spin_until(condition, timeout_s=120.0):
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                raise TimeoutError("bench action cancel: no answer from the planner")
            executor.spin_once(timeout_sec=0.005)

    try:
        map_pub = client_node.create_publisher(OccupancyGrid, RISK_MAP, MAP_QOS)
        risk_map = RiskMap.from_obstacles(random_obstacle_field(np.random.default_rng(seed)))
        map_pub.publish(messages.risk_map_to_msg(risk_map, client_node.get_clock().now().to_msg(), "map"))
        spin_until(lambda: planner.inputs.holds(inputs.RISK_MAP))
        client = ActionClient(client_node, PlanLanding, PLAN_ACTION)
        if not client.wait_for_server(timeout_sec=10.0):
            raise TimeoutError("bench action cancel: no plan_landing server")
        rng, latencies = np.random.default_rng(seed), []
        for _ in range(n):
            state = messages.state_to_msg(Problem().x0, client_node.get_clock().now().to_msg(), "map")
            sent = client.send_goal_async(PlanLanding.Goal(state=state, use_state=True))
            spin_until(sent.done)
            result = sent.result().get_result_async()
            cancel_at = time.monotonic() + rng.uniform(0.0, 1.0)
            spin_until(lambda: result.done() or time.monotonic() >= cancel_at)
            if result.done():
                continue
            start = time.monotonic()
            sent.result().cancel_goal_async()
            spin_until(result.done)
            if result.result().status == GoalStatus.STATUS_CANCELED:
                latencies.append(time.monotonic() - start)
        return latencies
    finally:
        executor.shutdown()
        for node in (planner, client_node):
            node.destroy_node()
        context.try_shutdown()
