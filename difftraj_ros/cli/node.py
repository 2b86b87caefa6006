"""The node tools: ``difftraj demo`` (planner and stand-ins in one process), ``replay``, ``mcap recover``
and ``mcap replan``."""

import argparse

from difftraj_ros.cli.arguments import add, parameter_overrides


def register(sub):
    p = sub.add_parser("demo", help="the main job: planner and demo publishers in one process, one plan",
                       description="Run the risk-map publisher, the lander-state publisher and the planner node "
                                   "in one process (or replay a bag's inputs), plan once, print a summary and "
                                   "write OUT/plan.png and the planner's MCAP log in OUT.")
    source = p.add_mutually_exclusive_group()
    source.add_argument("--bag", help="replay this MCAP bag's /lander/state and /landing/risk_map instead")
    source.add_argument("--bundled-bag", action="store_true", help="replay the bundled example bag")
    add(p, "out", "folder for plan.png and the MCAP log (default out/demo)", default="out/demo")
    add(p, "param", "planner parameter override, e.g. --param candidates=32 (repeatable)")
    p.add_argument("--keep-outs", metavar="FILE",
                   help="also publish the keep-out volumes of FILE (JSON list or problem file, e.g. "
                        "config/keep_outs.json: a tower) on landing/keep_outs; plan.png draws them")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("replay", help="publish a recorded MCAP bag on its topics (as the `replay` executable)",
                       add_help=False)
    p.add_argument("arguments", nargs=argparse.REMAINDER, help="BAG [--rate R] [--loop] [--topics T ...]")
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("mcap", help="MCAP log tools", description="MCAP log tools.")
    mcap_sub = p.add_subparsers(dest="target", required=True)
    m = mcap_sub.add_parser("recover", help="make a cut-off MCAP file (crash, SIGKILL) whole again",
                            description="Rewrite every complete record of FILE into a valid indexed MCAP file: "
                                        "in place (original kept as FILE.bak) or into --out.")
    m.add_argument("file", help="the MCAP file")
    add(m, "out", "write the recovered file here instead of replacing FILE")
    m.set_defaults(func=cmd_mcap_recover)
    m = mcap_sub.add_parser("replan", help="re-plan every request of a planner log with the current code and "
                                           "compare", description="Plan every attempt of the planner log LOG again "
                            "(its state, risk map and configuration, with the --param overrides) with the current "
                            "code, and compare each plan with the logged one: status, landing site, t_f, fuel, "
                            "trajectory difference, time. Writes OUT/replan.json, replan.md and replan.png (the "
                            "worst differences).")
    m.add_argument("log", help="a planner's MCAP log (planner_*.mcap)")
    add(m, "param", "planner parameter override, e.g. --param candidates=32 (repeatable)")
    add(m, "out", "folder for replan.json, replan.md and replan.png (default out/replan)", default="out/replan")
    m.set_defaults(func=cmd_mcap_replan)


def cmd_demo(args):
    from difftraj_ros.ros.demo import BUNDLED_BAG, exit_code, format_summary, run_demo
    bag = BUNDLED_BAG if args.bundled_bag else args.bag
    result = run_demo(out_dir=args.out, bag=bag, planner_parameters=parameter_overrides(args.param),
                      keep_outs_file=args.keep_outs)
    print(format_summary(result))
    return exit_code(result)


def cmd_replay(args):
    from difftraj_ros.ros.replay import main as replay_main
    return replay_main(args.arguments)


def cmd_mcap_replan(args):
    from difftraj_ros.ros.log_replan import run
    print(run(args.log, parameter_overrides(args.param), args.out))
    return 0


def cmd_mcap_recover(args):
    from difftraj_ros.ros.mcap_recovery import recover, recover_in_place
    if args.out:
        count = recover(args.file, args.out)
        print(f"recovered {count} messages from {args.file} into {args.out}")
    else:
        count = recover_in_place(args.file)
        print(f"recovered {count} messages; {args.file} is whole again (original kept as {args.file}.bak)")
    return 0
