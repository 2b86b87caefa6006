"""``difftraj evaluate keep-outs``: the keep-out study (``studies/keep_out_study.py``), registered by ``evaluate``."""

from difftraj_ros.cli.arguments import add, distribution, model_options, reporting, scvx_settings, torch_threads


def register_keep_outs(evaluate_sub):
    e = evaluate_sub.add_parser("keep-outs", help="SCvx around one volume: straight line, three starts, composed "
                                                  "diffusion",
                                description="Table 2 requests with one volume on the path to the free-site "
                                            "touchdown (studies/keep_out_study.py): acceptance (dense propagated "
                                            "check), t_f against the straight line's, p50/p90 time and the "
                                            "classes found, per method.")
    add(e, "n", "requests (default 20)", default=20)
    add(e, "seed", "request stream seed (default 33)", default=33)
    e.add_argument("--shape", choices=("dome", "hill", "tower"), default="dome",
                   help="dome: the issue's half-sphere; hill: up to R above the straight line; tower: twice the "
                        "start's altitude (default dome)")
    e.add_argument("--no-model", action="store_true", help="SCvx methods only (no torch)")
    e.add_argument("--planner", action="store_true",
                   help="the planner itself (Planner.plan with the volume, its model and defaults) and its "
                        "mean-substitution control, on its own vehicle (studies/keep_out_planner.py)")
    e.add_argument("--steps", type=int, default=10, help="DDIM steps per sample (default 10)")
    e.add_argument("--settings", help="SCvx settings YAML")
    e.add_argument("--distribution", help="problem distribution YAML (default Table 2)")
    model_options(e, "model file (default: the bundled model default.pt, trained on Table 2 problems)")
    add(e, "out", "write the per-request rows as JSON here")
    e.add_argument("--figure", help="write a top view of the request with the most classes here (PNG)")
    e.set_defaults(func=reporting(cmd_evaluate_keep_outs))


def cmd_evaluate_keep_outs(args):
    """``(table, record)`` of the keep-out study."""
    if args.planner:
        return planner_study(args)
    from difftraj_ros.studies.keep_out_report import format_report
    from difftraj_ros.studies.keep_out_study import evaluate_keep_outs
    pipeline = None
    if not args.no_model:
        from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
        torch_threads(args.threads)
        pipeline = TrajectoryPipeline.from_file(args.model, device=args.device)
    report = evaluate_keep_outs(args.n, args.seed, distribution(args.distribution), scvx_settings(args.settings),
                                args.shape, pipeline, args.steps)
    text = format_report(report)
    if args.figure:
        from difftraj_ros.studies.keep_out_report import write_figure
        text += f"\nwrote {write_figure(report, args.figure)}"
    return text, report


def planner_study(args):
    """``(table, record)`` of the planner's keep-out study (``--planner``)."""
    from difftraj_ros.diffusion.checkpoint import planner_model
    from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
    from difftraj_ros.planning.config import PlannerConfig
    from difftraj_ros.planning.planner import Planner
    from difftraj_ros.studies.keep_out_planner import evaluate_planner_keep_outs, format_planner_report
    torch_threads(args.threads)
    config = PlannerConfig()
    planner = Planner(TrajectoryPipeline.from_file(args.model or planner_model(False), device=args.device), config)
    planner.warm_up()
    report = evaluate_planner_keep_outs(planner, args.n, args.seed, config.scvx, args.shape)
    return format_planner_report(report), report
