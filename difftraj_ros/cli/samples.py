"""``difftraj evaluate samples``: the planner's samples one by one (``studies/samples.py``), under ``evaluate``."""

from difftraj_ros.cli.arguments import add, model_options, parameter_overrides, torch_threads

OUT_DEFAULT = "out/evaluation"


def register_samples(evaluate_sub):
    e = evaluate_sub.add_parser("samples", help="the planner's composed samples one by one, beside the baseline",
                                description="Plan N fresh requests with the planner and with the no-model baseline; "
                                            "judge every composed sample against the plan it was refined into "
                                            "(position roughness, landing on risky ground, dynamics defect, RMS to "
                                            "the plan); writes OUT/samples/report.json and samples.png.")
    model_options(e, "planner model file (default: the bundled planner model)")
    add(e, "n", "requests (default 16)", default=16)
    add(e, "seed", "request stream seed (default 7)", default=7)
    e.add_argument("--hazard", action="store_true",
                   help="maps with one hazard on the divert's touchdown (safe ground on both sides) instead of random "
                        "obstacle fields")
    add(e, "param", "planner setting NAME=VALUE, dotted for sections (composition.risk.alpha=0.3); repeatable")
    add(e, "out", "parent folder; results go to OUT/samples", default=OUT_DEFAULT)
    e.set_defaults(func=cmd_evaluate_samples)


def cmd_evaluate_samples(args):
    import json
    from pathlib import Path

    from difftraj_ros.diffusion.checkpoint import planner_model
    from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
    from difftraj_ros.planning.config import PlannerConfig
    from difftraj_ros.planning.planner import Planner
    from difftraj_ros.studies.reporting import json_safe
    from difftraj_ros.studies.samples import evaluate_samples, format_report, write_figure
    torch_threads(1)
    settings = {}
    for name, value in parameter_overrides(args.param).items():
        *sections, leaf = name.split(".")
        node = settings
        for section in sections:
            node = node.setdefault(section, {})
        node[leaf] = value
    config = PlannerConfig.from_mapping(settings)
    planner = Planner(TrajectoryPipeline.from_file(args.model or planner_model(False), device=args.device), config)
    planner.warm_up()
    report = evaluate_samples(planner, n=args.n, seed=args.seed, hazard=args.hazard)
    out = Path(args.out) / "samples"
    figure = write_figure(report, out / "samples.png", config.risk_threshold)
    for row in report["rows"]:
        row["risk_map"] = None   # the maps are regenerated from the seed; not worth the report's size
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "report.json", "w") as f:
        json.dump(json_safe(report), f, indent=1)
    print(format_report(report))
    print(f"wrote {out}/report.json and {figure}")
    return 0
