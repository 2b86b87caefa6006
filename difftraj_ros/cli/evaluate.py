"""``difftraj evaluate``: distribution, warmstart, homotopy, paper, keep-outs, and the composition studies.

Each study writes its own report and figures under ``--out``; the command prints its table.
"""

from difftraj_ros.cli.arguments import add, model_options, sampler_options, torch_threads
from difftraj_ros.cli.keep_outs import register_keep_outs
from difftraj_ros.cli.samples import register_samples
from difftraj_ros.composition.choices import CORRECTORS
from difftraj_ros.diffusion.choices import SAMPLERS

OUT_DEFAULT = "out/evaluation"
# The composition studies (composition_evaluation.py): target → what it measures.
COMPOSITION_STUDIES = {
    "glideslope": "share of segments outside the glideslope cone, composed vs plain (same seeds)",
    "risk": "share of landings where risk > 10 %, composed vs plain, over random risk maps",
    "inpainting": "exactness of inpainted entries and the left/right split around a waypoint",
    "cost": "time per sample: plain, composed, inpainted, with each MCMC corrector"}


def register(sub):
    p = sub.add_parser("evaluate", help="evaluate a diffusion model",
                       description="Evaluations; `evaluate distribution` compares model samples with "
                                   "held-out optimizer trajectories.")
    evaluate_sub = p.add_subparsers(dest="target", required=True)
    for register_study in (_register_distribution, register_samples, _register_warmstart, _register_homotopy,
                           _register_paper, register_keep_outs):
        register_study(evaluate_sub)
    for target, text in COMPOSITION_STUDIES.items():
        _register_composition(evaluate_sub, target, text)


def _register_distribution(evaluate_sub):
    e = evaluate_sub.add_parser("distribution", help="samples vs held-out optimizer trajectories, per channel",
                                description="Sample N trajectories and compare them with N held-out optimizer "
                                            "trajectories: per-channel worst-node mean difference (IQR units) and "
                                            "std ratio, dynamics defect, quaternion norm, monotone mass; writes "
                                            "report.json and PNG figures to OUT.")
    model_options(e)
    add(e, "n", "samples and reference trajectories (default 1000)", default=1000)
    e.add_argument("--reference", default="data/heldout",
                   help="held-out dataset folder, seed not used in training (default data/heldout); a free-site "
                        "one (difftraj dataset --free-site) is compared with site-hidden samples")
    sampler_options(e)
    add(e, "seed", "sampling seed (default 0)", default=0)
    add(e, "out", "folder for report.json and figures", default=OUT_DEFAULT)
    e.add_argument("--planner-view", action="store_true",
                   help="sample as the planner does (node 0 and the touchdown inpainted from each reference) and "
                        "judge the inner nodes only")
    e.set_defaults(func=cmd_evaluate_distribution)


def cmd_evaluate_distribution(args):
    from pathlib import Path

    from difftraj_ros.core.validation import ConfigError
    from difftraj_ros.data import dataset
    from difftraj_ros.data.conditions import training_pairs
    from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
    from difftraj_ros.studies.evaluation import evaluate_distribution, format_distribution_report
    if not Path(args.reference).exists():
        raise ConfigError("--reference", f"no held-out dataset at {args.reference}; generate it with "
                                         f"`difftraj dataset --n 1150 --seed 1 --out {args.reference}`")
    held_out = dataset.load(args.reference)
    pipeline = TrajectoryPipeline.from_file(args.model, device=args.device)
    train_seed = pipeline.info.get("training", {}).get("dataset_seed")
    held_out_seed = (held_out["manifest"] or {}).get("seed")
    if train_seed is not None and held_out_seed == train_seed:
        raise ConfigError("--reference", f"dataset seed {held_out_seed} is the model's training seed; "
                                         "the reference must be held out (another --seed)")
    reference = held_out["trajectories"]
    if len(reference) < args.n:
        print(f"note: only {len(reference)} converged reference trajectories for --n {args.n}")
    free_site = dataset.is_free_site(args.reference)   # its diverts: the site is what the model must predict
    report = evaluate_distribution(pipeline, reference, n=args.n, seed=args.seed, sampler=args.sampler,
                                   steps=args.steps, out_dir=args.out, conditions=training_pairs(held_out)[0],
                                   use_site=not free_site, planner_view=args.planner_view)
    print(format_distribution_report(report))
    print(f"wrote {args.out}/report.json and {len(report['figures'])} figures")
    return 0


def _register_warmstart(evaluate_sub):
    e = evaluate_sub.add_parser("warm-start", help="SCvx from cold, diffusion, best-of-N and regression guesses",
                                description="Solve N held-out Table 2 problems with SCvx from the straight line, "
                                            "an inpainted diffusion sample, the best of SAMPLES samples and a "
                                            "regression network trained on DATA; prints the table, writes "
                                            "OUT/warmstart/report.json and warmstart.png.")
    model_options(e)
    e.add_argument("--data", default="data/train", help="training dataset for the regression baseline")
    add(e, "n", "problems (default 200)", default=200)
    add(e, "seed", "held-out problem stream seed (default 2; training used 0)", default=2)
    e.add_argument("--samples", type=int, default=8, help="diffusion samples for best-of-N (default 8)")
    e.add_argument("--steps", type=int, help="DDIM steps per guess (default: the sampler's, 20)")
    add(e, "out", "parent folder; results go to OUT/warmstart", default=OUT_DEFAULT)
    e.set_defaults(func=cmd_evaluate_warmstart)


def cmd_evaluate_warmstart(args):
    from pathlib import Path

    from difftraj_ros.data import dataset
    from difftraj_ros.data.conditions import training_pairs
    from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
    from difftraj_ros.studies.warm_start import evaluate_warmstart, format_warmstart_report
    torch_threads(1)  # batches of 1-8 samples: a second thread only contends with the solver
    pipeline = TrajectoryPipeline.from_file(args.model, device=args.device)
    features, trajectories = training_pairs(dataset.load(args.data))
    report = evaluate_warmstart(pipeline, features, trajectories, n=args.n, seed=args.seed, samples=args.samples,
                                steps=args.steps, out_dir=Path(args.out) / "warmstart")
    print(format_warmstart_report(report))
    print(f"wrote {args.out}/warmstart/report.json and {len(report['figures'])} figures")
    return 0


def _register_homotopy(evaluate_sub):
    e = evaluate_sub.add_parser("homotopy", help="2-D obstacle example: regression DNN vs diffusion crossing share",
                                description="Builds a 2-D powered-descent dataset around a circular obstacle (one "
                                            "convex program per homotopy class), trains a feed-forward DNN and a small "
                                            "diffusion model on it and reports the share of held-out samples that "
                                            "cross the obstacle; writes OUT/homotopy/homotopy.png and homotopy.json.")
    e.add_argument("--n-train", type=int, default=2000, help="training starts (default 2000)")
    e.add_argument("--n-test", type=int, default=200, help="held-out starts drawn like the training ones (default 200)")
    e.add_argument("--n-boundary", type=int, default=100, help="held-out starts near the class boundary (default 100)")
    e.add_argument("--seeds", type=int, default=5, help="training seeds 0..SEEDS-1 (default 5)")
    add(e, "seed", "data seed (held-out starts use seed + 1 and seed + 2)", default=0)
    e.add_argument("--sampler", choices=SAMPLERS, default="ddpm", help="diffusion reverse process (default ddpm)")
    e.add_argument("--steps", type=int, help="network evaluations (default: every step for ddpm, 20 for ddim)")
    e.add_argument("--workers", type=int, default=2,
                   help="processes training the seeds, one torch thread each (default 2; same results with 1)")
    add(e, "out", "parent folder; results go to OUT/homotopy", default=OUT_DEFAULT)
    e.set_defaults(func=cmd_evaluate_homotopy)


def cmd_evaluate_homotopy(args):
    from pathlib import Path

    from difftraj_ros.studies.homotopy import evaluate_homotopy, format_homotopy_report
    out = Path(args.out) / "homotopy"
    report = evaluate_homotopy(seeds=range(args.seeds), n_train=args.n_train, n_test=args.n_test,
                               n_boundary=args.n_boundary, data_seed=args.seed, out_dir=out, sampler=args.sampler,
                               sampling_steps=args.steps, workers=args.workers)
    print(format_homotopy_report(report))
    print(f"wrote {out}")
    return 0


def _register_paper(evaluate_sub):
    e = evaluate_sub.add_parser("paper", help="the paper's experiments in one seeded run: report.json, figures, table",
                                description="Runs glideslope, risk, inpainting, the negative-energy figure, the "
                                            "distribution and warm-start studies (when data/heldout and data/train "
                                            "exist), sampling vs optimizer timing and the homotopy example at the "
                                            "paper's settings; writes OUT/paper/report.json, report.md (paper figure | "
                                            "paper value | ours | command | commit) and figures.")
    model_options(e)
    e.add_argument("--quick", action="store_true", help="tiny settings (seconds; what the test suite runs)")
    e.add_argument("--only", help="comma-separated experiments to run (default all)")
    add(e, "seed", "sampling seed (default 0)", default=0)
    add(e, "out", "parent folder; results go to OUT/paper", default=OUT_DEFAULT)
    e.set_defaults(func=cmd_evaluate_paper)


def cmd_evaluate_paper(args):
    from pathlib import Path

    from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
    from difftraj_ros.studies.paper import FULL, QUICK, evaluate_paper, format_paper_table
    torch_threads(args.threads)
    pipeline = TrajectoryPipeline.from_file(args.model, device=args.device)
    report = evaluate_paper(pipeline, args.out, QUICK if args.quick else FULL, seed=args.seed,
                            only=args.only.split(",") if args.only else None)
    print(format_paper_table(report), end="")
    print(f"wrote {Path(args.out) / 'paper'}/report.json, report.md and figures")
    return 0


def _register_composition(evaluate_sub, target, text):
    # argparse %-formats a help string: "10 %" must be escaped there, not in the description.
    e = evaluate_sub.add_parser(target, help=text.replace("%", "%%"),
                                description=text + "; writes report.json and PNGs.")
    model_options(e)
    add(e, "n", "samples (per map for risk; default 50, or 100 for inpainting/cost)")
    if target == "glideslope":
        e.add_argument("--angle", type=float, default=30.0, help="glideslope angle in degrees (default 30)")
    if target == "risk":
        e.add_argument("--maps", type=int, default=20, help="random risk maps (default 20)")
    if target in ("glideslope", "risk"):
        e.add_argument("--mcmc", choices=CORRECTORS, help="MCMC corrector for the composed run")
    sampler_options(e)
    add(e, "seed", "sampling seed (default 0)", default=0)
    e.add_argument("--composition", help="composition weights YAML (default: as config/composition.yaml)")
    add(e, "out", "parent folder; results go to OUT/" + target, default=OUT_DEFAULT)
    e.set_defaults(func=cmd_evaluate_composition)


def cmd_evaluate_composition(args):
    from pathlib import Path

    from difftraj_ros.composition.composed import CompositionConfig
    from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
    from difftraj_ros.studies import composition_evaluation as ce
    pipeline = TrajectoryPipeline.from_file(args.model, device=args.device)
    config = CompositionConfig.from_yaml(args.composition) if args.composition else CompositionConfig()
    out = Path(args.out) / args.target
    common = {"seed": args.seed, "steps": args.steps, "out_dir": out}
    if args.target == "glideslope":
        report = ce.evaluate_glideslope(pipeline, config, n=args.n or 50, glideslope_deg=args.angle,
                                        sampler=args.sampler, mcmc=args.mcmc, **common)
        text = ce.format_glideslope_report(report)
    elif args.target == "risk":
        report = ce.evaluate_risk(pipeline, config, maps=args.maps, n_per_map=args.n or 50, sampler=args.sampler,
                                  mcmc=args.mcmc, **common)
        text = ce.format_risk_report(report)
    elif args.target == "inpainting":
        report = ce.evaluate_inpainting(pipeline, n=args.n or 100, sampler=args.sampler, **common)
        text = ce.format_inpainting_report(report)
    else:
        report = ce.evaluate_cost(pipeline, config, n=args.n or 100, sampler=args.sampler, **common)
        text = ce.format_cost_report(report)
    print(text)
    print(f"wrote {out}/report.json and {len(report.get('figures', []))} figures")
    return 0
