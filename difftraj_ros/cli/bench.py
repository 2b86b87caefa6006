"""``difftraj bench``: scvx, planner, replan, warm-start, reachability, flood, interruptions, action-cancel.

A benchmark is a ``run(args) → (text, record)``: ``arguments.reporting`` prints the text and writes
the record to ``--out`` as JSON.
"""

import argparse

from difftraj_ros.cli.arguments import add, distribution, parameter_overrides, reporting, scvx_settings

PARAM_HELP = "planner parameter override"


def register(sub):
    p = sub.add_parser("bench", help="benchmarks", description="Benchmarks; `bench scvx` times cold SCvx solves.")
    bench_sub = p.add_subparsers(dest="target", required=True)
    for register_bench in (_register_scvx, _register_planner, _register_replan, _register_warm_start,
                           _register_reachability, _register_flood, _register_stop_latency):
        register_bench(bench_sub)


def _register_scvx(bench_sub):
    b = bench_sub.add_parser("scvx", help="convergence and wall time of cold SCvx solves on Table 2 problems")
    add(b, "n", "number of problems (default 100)", default=100)
    add(b, "seed", "problem stream seed", default=12345)
    b.add_argument("--distribution", help="problem distribution YAML")
    b.add_argument("--settings", help="SCvx settings YAML")
    b.add_argument("--backend", help="sub-problem backend (ScvxSettings.backend), overriding --settings' one")
    b.add_argument("--reference", action=argparse.BooleanOptionalAction, default=True,
                   help="also solve each T/W >= 1.5 draw for its reference optimum and report the gap (default on)")
    add(b, "out", "write the per-problem results as JSON here")
    b.set_defaults(func=reporting(bench_scvx))


def bench_scvx(args):
    from dataclasses import replace

    from difftraj_ros.bench import scvx
    from difftraj_ros.studies.scvx_timing import cold_solves
    settings = scvx_settings(args.settings)
    if args.backend:
        settings = replace(settings, backend=args.backend)
    report = cold_solves(n=args.n, seed=args.seed, distribution=distribution(args.distribution),
                         settings=settings, reference=args.reference)
    return scvx.format_report(report), report


def _register_planner(bench_sub):
    b = bench_sub.add_parser("planner", help="latency, acceptance and log size of the planner node",
                             description="Plan N times in a real planner node on Table 2 states and random "
                                         "risk maps; reports latency p50/p90 split by stage, accepted share "
                                         "and MCAP bytes per plan.")
    add(b, "n", "number of plans (default 50)", default=50)
    add(b, "seed", "state and map stream seed", default=0)
    add(b, "param", PARAM_HELP)
    b.add_argument("--log-dir", default="out/bench_planner", help="where the planner's MCAP log goes")
    b.add_argument("--reference", action="store_true",
                   help="also solve each accepted plan's problem (same landing site) for its reference optimum "
                        "and report the t_f gap")
    b.add_argument("--baseline", action="store_true",
                   help="also plan each request with the no-model baseline (free-site SCvx, then the nearest "
                        "admissible cells) in the same process, side by side (rows[].baseline)")
    add(b, "out", "write the per-plan results as JSON here")
    b.set_defaults(func=reporting(bench_planner))


def bench_planner(args):
    from difftraj_ros.bench import planner
    report = planner.bench_planner(n=args.n, seed=args.seed, out_dir=args.log_dir,
                                   parameters=parameter_overrides(args.param), reference=args.reference,
                                   baseline=args.baseline)
    return planner.format_report(report), report


def _register_replan(bench_sub):
    b = bench_sub.add_parser("replan", help="replanning from the previous plan against planning fresh (no ROS)",
                             description="Plan N Table 2 requests, fly each plan for a share of its t_f by the "
                                         "nonlinear model (plus a perturbation), then replan from there with "
                                         "and without the previous plan: acceptance, plan time p50/p90, SCvx "
                                         "iterations, t_f against the fresh plan, landing risk.")
    add(b, "n", "number of requests (default 30)", default=30)
    add(b, "seed", "state, map and flight stream seed", default=0)
    b.add_argument("--elapsed", type=float, nargs=2, default=(0.1, 0.3), metavar=("LOW", "HIGH"),
                   help="share of the first plan's t_f flown before the replan, uniform in [LOW, HIGH] (0.1 0.3)")
    b.add_argument("--perturbation", type=float, default=0.01,
                   help="std of the position and velocity perturbation per axis after the flight (default 0.01)")
    add(b, "param", PARAM_HELP)
    add(b, "out", "write the per-request results and the summary as JSON here")
    b.set_defaults(func=reporting(bench_replan))


def bench_replan(args):
    from difftraj_ros.bench import replan
    report = replan.bench_replan(n=args.n, seed=args.seed, elapsed=tuple(args.elapsed),
                                 perturbation=args.perturbation, parameters=parameter_overrides(args.param))
    return replan.format_report(report), {**report, "summary": replan.summary(report)}


def _register_warm_start(bench_sub):
    b = bench_sub.add_parser("warm-start", help="solve --warm-start diffusion (numpy student) against cold solves",
                             description="N problems solved cold and from the numpy student's best-of-N guess "
                                         "with each --steps: convergence, iterations, guess + solve time, t_f gap; "
                                         "then the wall time of the cold and warm `difftraj solve` commands.")
    add(b, "n", "number of problems (default 50)", default=50)
    b.add_argument("--data", help="dataset folder whose first N draws to use (e.g. data/heldout; default: fresh "
                                  "Table 2 draws of --seed)")
    add(b, "seed", "Table 2 stream without --data (default 5)", default=5)
    b.add_argument("--steps", type=int, nargs="+", default=[2, 3, 5, 10], help="DDIM steps to try (2 3 5 10)")
    b.add_argument("--samples", type=int, default=8, help="samples per guess (default 8)")
    b.add_argument("--repeats", type=int, default=10, help="runs of each command for the wall time (0: skip)")
    add(b, "out", "write the rows, the summary and the walls as JSON here")
    b.set_defaults(func=reporting(bench_warm_start))


def bench_warm_start(args):
    from difftraj_ros.bench import warm_start
    report = warm_start.bench_solves(n=args.n, data=args.data, seed=args.seed, steps=tuple(args.steps),
                                     samples=args.samples)
    walls = warm_start.bench_commands(args.repeats) if args.repeats else None
    return (warm_start.format_report(report, walls),
            {**report, "summary": warm_start.summary(report), "walls": walls})


def _register_reachability(bench_sub):
    b = bench_sub.add_parser("reachability", help="3-DoF reachability verdicts against 6-DoF reference solves",
                             description="The planner's 3-DoF reachability test on N (Table 2 state, random site) "
                                         "pairs against reference 6-DoF solves: agreement, time, disagreements.")
    add(b, "n", "number of (state, site) pairs (default 200)", default=200)
    add(b, "seed", "pair stream seed", default=0)
    add(b, "out", "write the per-pair results as JSON here")
    b.set_defaults(func=reporting(bench_reachability))


def bench_reachability(args):
    from difftraj_ros.bench import reachability
    report = reachability.bench_reachability(n=args.n, seed=args.seed)
    return reachability.format_report(report), report


def _register_flood(bench_sub):
    b = bench_sub.add_parser("flood", help="planner/plan round trip, quiet and under a fast lander/state stream",
                             description="A real planner node; a second process streams LanderState (a share "
                                         "invalid) on localhost; planner/plan round trips quiet and under it.")
    b.add_argument("--rate", type=float, default=1000.0, help="lander/state messages per second (default 1000)")
    b.add_argument("--invalid", type=float, default=0.5, help="share of the stream with a NaN position (0.5)")
    b.add_argument("--plans", type=int, default=5, help="planner/plan calls per phase (default 5)")
    b.add_argument("--topic", help="publish the stream here instead (e.g. decoy/state: the publisher's own load, "
                                   "with nothing reaching the planner)")
    add(b, "out", "write the report as JSON here")
    b.set_defaults(func=reporting(bench_flood, indent=2))


def bench_flood(args):
    import json

    from difftraj_ros.bench import flood
    report = flood.run(args.rate, args.invalid, args.plans, topic=args.topic)
    return json.dumps({k: v for k, v in report.items() if k != "plans_rows"}, indent=2), report


def _register_stop_latency(bench_sub):
    """``bench interruptions`` (the Planner alone) and ``bench action-cancel`` (the node's action), alike."""
    for name, help_text, counted, seed_help, handler in (
            ("interruptions", "how promptly a plan stops on a cancel or a deadline (no ROS)", "states",
             "state and map stream seed", bench_interruptions),
            ("action-cancel", "cancel latency of the planner/plan_landing action", "goals",
             "map and cancel-time seed", bench_action_cancel)):
        b = bench_sub.add_parser(name, help=help_text)
        add(b, "n", f"number of {counted} (default 10)", default=10)
        add(b, "seed", seed_help, default=0)
        add(b, "param", PARAM_HELP)
        b.set_defaults(func=reporting(handler))


def bench_interruptions(args):
    from difftraj_ros.bench import planner
    report = planner.bench_interruptions(n=args.n, seed=args.seed, parameters=parameter_overrides(args.param))
    return planner.format_interruptions(report), report


def bench_action_cancel(args):
    from difftraj_ros.bench import planner
    latencies = planner.bench_action_cancel(n=args.n, seed=args.seed, parameters=parameter_overrides(args.param))
    return planner.format_cancel_latencies("planner/plan_landing action", latencies), latencies
