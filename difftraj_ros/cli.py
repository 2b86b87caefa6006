"""The ``difftraj`` command: ``demo``, ``solve``, ``dataset``, ``train``, ``distill``, ``export-numpy``, ``sample``,
``evaluate``, ``bench``, ``replay``, ``mcap``.

Each subcommand has ``--help``. Imports are per command: the module itself loads no torch, cvxpy or
ROS (``difftraj solve`` never does, nor ``--warm-start diffusion`` with the default numpy student;
``test/test_lazy_imports.py``)."""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from difftraj_ros.composition.choices import CORRECTORS
from difftraj_ros.core import layout as L
from difftraj_ros.core.validation import ConfigError, as_int, load_yaml, read_mapping
from difftraj_ros.diffusion.choices import DEFAULT_DDIM_STEPS, SAMPLERS
from difftraj_ros.vehicle.distribution import ProblemDistribution
from difftraj_ros.vehicle.problem import Problem


def _settings(path):
    from difftraj_ros.scvx.solver import (
        ScvxSettings,  # cvxpy is slow to import: only the commands that solve pay for it
    )
    return load_yaml(ScvxSettings, path) if path else ScvxSettings()


def _distribution(path):
    return load_yaml(ProblemDistribution, path) if path else ProblemDistribution()


def cmd_solve(args):
    from difftraj_ros.scvx.solver import solve
    problem = Problem.from_json(args.problem)
    guess, guess_time_s = None, 0.0
    if args.guess:
        guess = np.load(args.guess)
        if guess.shape != (problem.K, L.CHANNELS):
            raise ConfigError(args.guess, f"guess must be a ({problem.K}, {L.CHANNELS}) array, got {guess.shape}")
    elif args.warm_start == "diffusion":
        from difftraj_ros.planning.warm_start import CLI_STEPS, GUESS_STEPS, cli_guess
        if args.steps is None:
            args.steps = GUESS_STEPS if _torch_model(args) else CLI_STEPS
        guess, guess_time_s = cli_guess(problem, args.model, args.device, args.samples, args.criterion, args.steps)
    if args.reference:
        from difftraj_ros.scvx.reference import reference_solve
        if guess is not None:
            raise ConfigError("--reference", "the reference solve starts cold; give no --guess or --warm-start")
        solution = reference_solve(problem, settings=_settings(args.settings))
    else:
        solution = solve(problem, initial_guess=guess, settings=_settings(args.settings))
    fell_back = args.warm_start == "diffusion" and not solution.converged
    if fell_back:   # a warm start never ends worse than the cold solve: then the cold solve decides
        warm = solution
        solution = solve(problem, settings=_settings(args.settings))
        print(f"warm-started solve did not converge ({warm.reason}, {warm.iterations} iterations, "
              f"{warm.solve_time_s:.3f} s): solved cold")
    print(summary(problem, solution))
    if args.warm_start == "diffusion":
        model = args.model or ("the numpy student" if not _torch_model(args) else "the bundled model")
        print(f"guess         best of {args.samples} diffusion samples of {model} ({args.steps} DDIM steps) by "
              f"{args.criterion}: {guess_time_s:.3f} s")
    if args.out:
        record = {key: value for key, value in solution.to_dict().items() if key != "history"}
        record["guess_time_s"] = guess_time_s
        record["warm_start_fell_back"] = fell_back
        Path(args.out).write_text(json.dumps(record, indent=1))
        print(f"wrote {args.out}")
    return 0 if solution.converged else 1


def summary(problem, solution):
    """A short human-readable report of one solve."""
    z = solution.trajectory
    thrust = np.linalg.norm(z[:, L.T], axis=1)
    lines = [
        f"converged     {solution.converged} ({solution.reason}) after {solution.iterations} iterations",
        f"t_f           {solution.t_f:.4f}   fuel {solution.fuel:.4f}   landing at "
        f"({z[-1, 0]:.3f}, {z[-1, 1]:.3f}, {z[-1, 2]:.3f})",
        f"thrust        {thrust.min():.3f} .. {thrust.max():.3f}   (bounds {problem.T_min:.3f} .. {problem.T_max:.3f})",
        f"time          {solution.solve_time_s:.3f} s (discretize {solution.time_discretize_s:.3f} s, "
        f"convex solves {solution.time_solve_s:.3f} s)",
    ]
    return "\n".join(lines)


def cmd_dataset(args):
    from difftraj_ros.data import dataset
    from difftraj_ros.data.free_site import FreeSiteSettings
    result = dataset.generate(args.out, n=args.n, seed=args.seed, workers=args.workers, scheduler=args.scheduler,
                              distribution=_distribution(args.distribution), settings=_settings(args.settings),
                              free_site=FreeSiteSettings() if args.free_site else None)
    print(json.dumps(result, indent=1))
    return 0


def cmd_train(args):
    from difftraj_ros.data.dataset import is_free_site
    from difftraj_ros.diffusion.pipeline import default_device
    from difftraj_ros.diffusion.training import TrainConfig, Trainer
    from difftraj_ros.studies.conditions import free_site_training_set, training_set
    config = TrainConfig.from_yaml(args.config) if args.config else TrainConfig()
    if is_free_site(args.data):   # each solve's site shown or hidden as the data says
        trajectories, conditions, site_given = free_site_training_set(args.data)
    else:
        (trajectories, conditions), site_given = training_set(args.data, config.conditioned), None
    print(f"training {config.parameterization} {config.architecture} on {len(trajectories)} trajectories "
          f"from {args.data}, {config.steps} steps -> {args.out}")
    trainer = Trainer(config, trajectories, args.out, device=args.device or default_device(), source=args.data,
                      dataset_seed=_dataset_seed(args.data), conditions=conditions, site_given=site_given)
    result = trainer.run(resume=not args.restart)
    val_loss = result["last"].get("val_loss", float("nan"))
    print(f"wrote {args.out} (step {result['steps']}, validation loss {val_loss:.4f}, "
          f"{result['wall_s']:.0f} s of training)")
    return 0


def cmd_retrieval_library(args):
    from difftraj_ros.data.dataset import load_free_site
    from difftraj_ros.planning.retrieval import TrajectoryLibrary
    from difftraj_ros.vehicle.problem import Problem
    hidden = [(params, trajectory) for params, trajectory, given in load_free_site(args.data) if not given]
    library = TrajectoryLibrary.from_solves([Problem.from_dict(p) for p, _ in hidden], [t for _, t in hidden])
    print(f"wrote {library.save(args.out)} ({len(hidden)} site-hidden solves of {args.data})")
    return 0


def cmd_export_numpy(args):
    from difftraj_ros.diffusion.numpy_student import export
    print(f"wrote {export(args.model, args.out)}")
    return 0


def cmd_distill(args):
    from difftraj_ros.composition.composed import ComposedSampler
    from difftraj_ros.diffusion.distillation import DistillConfig, Distiller
    from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
    from difftraj_ros.studies.conditions import table2_conditions
    torch_threads(1)
    teacher = TrajectoryPipeline.from_file(args.teacher, device=args.device)
    cache = Path(args.out).with_name(Path(args.out).name + ".teacher.npz")
    if not cache.is_file():   # teacher samples: Table 2 stream 4 to distill on, held-out stream 1 to validate
        sets = {}
        for name, stream, count in (("train", 4, args.samples), ("val", 1, 256)):
            conditions = table2_conditions(count, seed=stream)
            samples = ComposedSampler(teacher).sample(count, steps=args.teacher_steps, seed=stream,
                                                      condition=conditions)
            sets.update({f"{name}_samples": samples, f"{name}_conditions": conditions})
            print(f"{count} teacher samples ({args.teacher_steps} DDIM steps) on Table 2 stream {stream}")
        cache.parent.mkdir(parents=True, exist_ok=True)
        np.savez(cache, **sets)
    data = np.load(cache)
    config = DistillConfig(steps=args.steps, seed=args.seed, parameterization=args.parameterization,
                           warmup_steps=0 if args.init else DistillConfig.warmup_steps)
    distiller = Distiller(teacher, data["train_samples"], data["train_conditions"], args.out, config,
                          validation=(data["val_samples"], data["val_conditions"]), init=args.init)
    result = distiller.run(resume=not args.restart)
    last = result["last"]
    print(f"wrote {args.out} (step {result['steps']}, held-out loss {last.get('val_loss', np.nan):.4f}, "
          f"|eps_S - eps_T|^2 = {last.get('val_relative', np.nan):.3f} of |eps_T|^2, {result['wall_s']:.0f} s)")
    return 0


def _dataset_seed(path):
    manifest = Path(path) / "manifest.json"
    return read_mapping(manifest).get("seed") if manifest.is_file() else None


def cmd_sample(args):
    from difftraj_ros.composition.composed import ComposedSampler, CompositionConfig
    from difftraj_ros.composition.inpainting import Inpainting
    from difftraj_ros.core.risk_map import load_risk_map
    from difftraj_ros.diffusion.checkpoint import default_model
    from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
    config = CompositionConfig.from_yaml(args.composition) if args.composition else CompositionConfig()
    mcmc = args.mcmc if args.mcmc is not None else config.mcmc.kind
    pipeline = TrajectoryPipeline.from_file(args.model or default_model(mcmc != "none"), device=args.device)
    composed = ComposedSampler(
        pipeline, config, glideslope_deg=args.glideslope,
        risk_map=load_risk_map(args.risk_map) if args.risk_map else None,
        inpainting=Inpainting.from_json(args.inpaint, pipeline.horizon) if args.inpaint else None,
        mcmc=args.mcmc, guidance=args.guidance)
    condition = None
    if args.problem:
        from difftraj_ros.diffusion.conditioning import condition_vector
        condition = condition_vector(Problem.from_json(args.problem))
    start = time.perf_counter()
    samples = composed.sample(args.n, sampler=args.sampler, steps=args.steps, seed=args.seed,
                              batch_size=args.batch_size, condition=condition, use_site=not args.free_site)
    elapsed = time.perf_counter() - start
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    np.save(out, samples)
    print(f"wrote {out}: {samples.shape[0]} x {samples.shape[1]} x {samples.shape[2]} trajectories "
          f"({args.sampler}, {elapsed:.2f} s of sampling on {pipeline.device})")
    return 0


def cmd_evaluate_composition(args):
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


def torch_threads(count):
    import torch
    torch.set_num_threads(count)


def cmd_evaluate_warmstart(args):
    from difftraj_ros.data import dataset
    from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
    from difftraj_ros.studies.warmstart import evaluate_warmstart, format_warmstart_report, training_pairs
    torch_threads(1)  # batches of 1-8 samples: a second thread only contends with the solver
    pipeline = TrajectoryPipeline.from_file(args.model, device=args.device)
    features, trajectories = training_pairs(dataset.load(args.data))
    report = evaluate_warmstart(pipeline, features, trajectories, n=args.n, seed=args.seed, samples=args.samples,
                                steps=args.steps, out_dir=Path(args.out) / "warmstart")
    print(format_warmstart_report(report))
    print(f"wrote {args.out}/warmstart/report.json and {len(report['figures'])} figures")
    return 0


def cmd_evaluate_homotopy(args):
    from difftraj_ros.studies.homotopy import evaluate_homotopy, format_homotopy_report
    out = Path(args.out) / "homotopy"
    report = evaluate_homotopy(seeds=range(args.seeds), n_train=args.n_train, n_test=args.n_test,
                               n_boundary=args.n_boundary, data_seed=args.seed, out_dir=out, sampler=args.sampler,
                               sampling_steps=args.steps, workers=args.workers)
    print(format_homotopy_report(report))
    print(f"wrote {out}")
    return 0


def cmd_evaluate_paper(args):
    from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
    from difftraj_ros.studies.paper import FULL, QUICK, evaluate_paper, format_paper_table
    torch_threads(args.threads)
    pipeline = TrajectoryPipeline.from_file(args.model, device=args.device)
    report = evaluate_paper(pipeline, args.out, QUICK if args.quick else FULL, seed=args.seed,
                            only=args.only.split(",") if args.only else None)
    print(format_paper_table(report), end="")
    print(f"wrote {Path(args.out) / 'paper'}/report.json, report.md and figures")
    return 0


def cmd_evaluate(args):
    from difftraj_ros.data import dataset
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
    from difftraj_ros.studies.warmstart import training_pairs
    report = evaluate_distribution(pipeline, reference, n=args.n, seed=args.seed, sampler=args.sampler,
                                   steps=args.steps, out_dir=args.out, conditions=training_pairs(held_out)[0])
    print(format_distribution_report(report))
    print(f"wrote {args.out}/report.json and {len(report['figures'])} figures")
    return 0


def _parameter_overrides(pairs):
    """``["name=value", ...]`` → ``{name: value}`` with YAML typing (``8`` int, ``0.5`` float, ``ddpm`` str)."""
    import yaml
    out = {}
    for pair in pairs or []:
        name, sep, value = pair.partition("=")
        if not sep or not name:
            raise ConfigError("--param", f"expected NAME=VALUE, got {pair!r}")
        out[name] = yaml.safe_load(value)
    return out


def cmd_demo(args):
    from difftraj_ros.ros.demo import BUNDLED_BAG, exit_code, format_summary, run_demo
    bag = BUNDLED_BAG if args.bundled_bag else args.bag
    result = run_demo(out_dir=args.out, bag=bag, planner_parameters=_parameter_overrides(args.param))
    print(format_summary(result))
    return exit_code(result)


def cmd_replay(args):
    from difftraj_ros.ros.replay import main as replay_main
    return replay_main(args.arguments)


def cmd_mcap_recover(args):
    from difftraj_ros.ros.mcap_log import recover, recover_in_place
    if args.out:
        count = recover(args.file, args.out)
        print(f"recovered {count} messages from {args.file} into {args.out}")
    else:
        count = recover_in_place(args.file)
        print(f"recovered {count} messages; {args.file} is whole again (original kept as {args.file}.bak)")
    return 0


def cmd_bench_planner(args):
    from difftraj_ros.bench import planner as bench_planner
    report = bench_planner.bench_planner(n=args.n, seed=args.seed, out_dir=args.log_dir,
                                         parameters=_parameter_overrides(args.param), reference=args.reference,
                                         baseline=args.baseline)
    print(bench_planner.format_report(report))
    if args.out:
        Path(args.out).write_text(json.dumps(report, indent=1))
    return 0


def cmd_bench_replan(args):
    from difftraj_ros.bench import replan
    report = replan.bench_replan(n=args.n, seed=args.seed, elapsed=tuple(args.elapsed),
                                 perturbation=args.perturbation, parameters=_parameter_overrides(args.param))
    print(replan.format_report(report))
    if args.out:
        Path(args.out).write_text(json.dumps({**report, "summary": replan.summary(report)}, indent=1))
    return 0


def cmd_bench_warm_start(args):
    from difftraj_ros.bench import warm_start
    report = warm_start.bench_solves(n=args.n, data=args.data, seed=args.seed, steps=tuple(args.steps),
                                     samples=args.samples)
    walls = warm_start.bench_commands(args.repeats) if args.repeats else None
    print(warm_start.format_report(report, walls))
    if args.out:
        Path(args.out).write_text(json.dumps({**report, "summary": warm_start.summary(report), "walls": walls},
                                             indent=1))
    return 0


def cmd_bench_reachability(args):
    from difftraj_ros.bench import reachability
    report = reachability.bench_reachability(n=args.n, seed=args.seed)
    print(reachability.format_report(report))
    if args.out:
        Path(args.out).write_text(json.dumps(report, indent=1))
    return 0


def cmd_bench_flood(args):
    from difftraj_ros.bench import flood
    report = flood.run(args.rate, args.invalid, args.plans, topic=args.topic)
    print(json.dumps({k: v for k, v in report.items() if k != "plans_rows"}, indent=2))
    if args.out:
        Path(args.out).write_text(json.dumps(report, indent=2))
    return 0


def cmd_bench_interruptions(args):
    from difftraj_ros.bench import planner as bench_planner
    report = bench_planner.bench_interruptions(n=args.n, seed=args.seed, parameters=_parameter_overrides(args.param))
    print(bench_planner.format_interruptions(report))
    return 0


def cmd_bench_action_cancel(args):
    from difftraj_ros.bench import planner as bench_planner
    latencies = bench_planner.bench_action_cancel(n=args.n, seed=args.seed, parameters=_parameter_overrides(args.param))
    print(bench_planner.format_cancel_latencies("planner/plan_landing action", latencies))
    return 0


def cmd_bench(args):
    from dataclasses import replace

    from difftraj_ros.bench import scvx as bench
    settings = _settings(args.settings)
    if args.backend:
        settings = replace(settings, backend=args.backend)
    report = bench.bench_scvx(n=args.n, seed=args.seed, distribution=_distribution(args.distribution),
                              settings=settings, reference=args.reference)
    print(bench.format_report(report))
    if args.out:
        Path(args.out).write_text(json.dumps(report, indent=1))
    return 0


def _model_options(parser, model_help="model file (default: the bundled model)"):
    parser.add_argument("--model", help=model_help)
    parser.add_argument("--device", help="torch device (default: cuda if available, else cpu)")
    parser.add_argument("--threads", type=int, default=1, metavar="N",
                        help="torch threads for sampling (default 1, as the planner: on a loaded machine a "
                             "second thread mostly waits for a busy core)")


def _sampler_options(parser):
    parser.add_argument("--sampler", choices=SAMPLERS, default="ddim", help="reverse process (default ddim)")
    parser.add_argument("--steps", type=int, help=f"network evaluations (default: {DEFAULT_DDIM_STEPS} for ddim, "
                                                  "every step for ddpm)")


def build_parser():
    parser = argparse.ArgumentParser(prog="difftraj", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("demo", help="the main job: planner and demo publishers in one process, one plan",
                       description="Run the risk-map publisher, the lander-state publisher and the planner node "
                                   "in one process (or replay a bag's inputs), plan once, print a summary and "
                                   "write OUT/plan.png and the planner's MCAP log in OUT.")
    source = p.add_mutually_exclusive_group()
    source.add_argument("--bag", help="replay this MCAP bag's /lander/state and /landing/risk_map instead")
    source.add_argument("--bundled-bag", action="store_true", help="replay the bundled example bag")
    p.add_argument("--out", default="out/demo", help="folder for plan.png and the MCAP log (default out/demo)")
    p.add_argument("--param", action="append", metavar="NAME=VALUE",
                   help="planner parameter override, e.g. --param candidates=32 (repeatable)")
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
    m.add_argument("--out", help="write the recovered file here instead of replacing FILE")
    m.set_defaults(func=cmd_mcap_recover)

    p = sub.add_parser("solve", help="solve one landing problem with SCvx",
                       description="Solve the problem in PROBLEM.json (keys in the README) and print a summary.")
    p.add_argument("problem", help="problem JSON file")
    p.add_argument("--guess", help="initial guess, a K x 17 .npy trajectory (default: straight line)")
    p.add_argument("--out", help="write the solution JSON here")
    p.add_argument("--settings", help="SCvx settings YAML (default: built-in, as config/scvx.yaml)")
    p.add_argument("--reference", action="store_true",
                   help="solve for the reference optimum instead: long and tight (trust penalty 0.01, stationarity "
                        "1e-4, up to 300 iterations), restarted twice from its own answer, best feasible run kept")
    p.add_argument("--warm-start", choices=("none", "diffusion"), default="none",
                   help="diffusion: start from the best of --samples conditioned diffusion samples (default none); "
                        "without --model (or with a .npz) the distilled student in numpy, no torch")
    p.add_argument("--samples", type=int, default=8, help="diffusion samples for --warm-start diffusion (default 8)")
    p.add_argument("--criterion", choices=("defect", "energy"), default="defect",
                   help="best-of-N ranking: translational dynamics defect or model energy (default defect)")
    p.add_argument("--steps", type=int, help="DDIM steps per sample (default: warm_start.CLI_STEPS for the numpy "
                                             "student, GUESS_STEPS (10) for a .pt --model)")
    _model_options(p, "model file: a .npz numpy model (difftraj export-numpy) or a .pt torch model "
                      "(default: the bundled student's .npz)")
    p.set_defaults(func=cmd_solve)

    p = sub.add_parser("dataset", help="generate a training dataset from the Table 2 distribution",
                       description="Sample N problems (Table 2), solve each with SCvx and append the results "
                                   "to OUT/records.jsonl. Rerunning with the same OUT resumes.")
    p.add_argument("--n", type=int, required=True, help="number of problems")
    p.add_argument("--seed", type=int, default=0, help="problem stream seed (default 0)")
    p.add_argument("--out", required=True, help="dataset folder")
    p.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    p.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://host:8786 (instead of local workers)")
    p.add_argument("--distribution", help="problem distribution YAML (default: Table 2, as config/dataset.yaml)")
    p.add_argument("--settings", help="SCvx settings YAML")
    p.add_argument("--free-site", action="store_true",
                   help="free-site records: each draw's divert (site free, the planner's glideslope), its in-flight "
                        "tails and a nearby fixed site (data/free_site.py; with config/dataset_free_site.yaml "
                        "for the planner's vehicle)")
    p.set_defaults(func=cmd_dataset)

    p = sub.add_parser("retrieval-library", help="the retrieval baseline's library from a free-site dataset",
                       description="Write the site-hidden solves (diverts and in-flight tails) of a free-site dataset "
                                   "as the nearest-neighbour library of site_selection: retrieval "
                                   "(planning/retrieval.py).")
    p.add_argument("--data", required=True, help="free-site dataset folder (difftraj dataset --free-site)")
    p.add_argument("--out", required=True, help="library file to write, e.g. difftraj_ros/models/retrieval.npz")
    p.set_defaults(func=cmd_retrieval_library)

    p = sub.add_parser("train", help="train a trajectory diffusion model on a dataset",
                       description="Train the diffusion model on the converged trajectories of DATA (a dataset "
                                   "folder or an N x K x 17 .npy). Writes the EMA model to OUT every "
                                   "checkpoint_every steps and the resumable state to OUT.state.pt; rerunning "
                                   "the same command resumes.")
    p.add_argument("--data", required=True, help="dataset folder (difftraj dataset) or .npy trajectory array")
    p.add_argument("--config", help="training YAML (default: built-in, as config/train.yaml)")
    p.add_argument("--out", required=True, help="model file to write, e.g. model.pt")
    p.add_argument("--restart", action="store_true", help="ignore OUT.state.pt and start from step 0")
    p.add_argument("--device", help="torch device (default: cuda if available, else cpu)")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("distill", help="distill an eps-network from the energy model (no dataset needed)",
                       description="Sample the energy TEACHER on Table 2 conditions (cached in OUT.teacher.npz), "
                                   "then train an eps-parameterized student to match the teacher's eps on noised "
                                   "samples (diffusion/distillation.py). Resumable as train.")
    p.add_argument("--out", required=True, help="student model file to write, e.g. eps_student.pt")
    p.add_argument("--teacher", help="energy model file (default: the bundled model)")
    p.add_argument("--samples", type=int, default=6000, help="teacher samples to distill on (default 6000)")
    p.add_argument("--teacher-steps", type=int, default=20, help="DDIM steps of the teacher samples (default 20)")
    p.add_argument("--steps", type=int, default=10000, help="optimizer steps (default 10000)")
    p.add_argument("--parameterization", choices=("v", "eps"), default="v", help="student output (default v)")
    p.add_argument("--init", help="model file of the same network to start from (no warm-up then)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--restart", action="store_true", help="ignore OUT.state.pt and start from step 0")
    p.add_argument("--device", help="torch device (default: cuda if available, else cpu)")
    p.set_defaults(func=cmd_distill)

    p = sub.add_parser("export-numpy", help="write a forward-only model's weights as a .npz for the numpy student",
                       description="Export a forward-only (eps or v) unet1d model file to the .npz that "
                                   "diffusion/numpy_student.py runs without torch (solve --warm-start diffusion).")
    p.add_argument("model", help="model file (.pt), e.g. difftraj_ros/models/eps_student.pt")
    p.add_argument("out", help=".npz file to write, e.g. difftraj_ros/models/eps_student.npz")
    p.set_defaults(func=cmd_export_numpy)

    p = sub.add_parser("sample", help="sample trajectories from a diffusion model",
                       description="Draw N trajectories from the model and write an N x 20 x 17 float array "
                                   "(physical non-dimensional units, layout of the README) to OUT.")
    _model_options(p, "model file (default: the bundled student eps_student.pt; with --mcmc ula/mala/hmc the "
                      "energy teacher default.pt)")
    p.add_argument("--n", type=int, required=True, help="number of trajectories")
    _sampler_options(p)
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--batch-size", type=int, default=1000, help="trajectories per batch (default 1000)")
    p.add_argument("--glideslope", type=float, metavar="DEG",
                   help="compose with the glideslope constraint energy at this angle (negation)")
    p.add_argument("--risk-map", metavar="FILE",
                   help="compose with a landing-risk map: .npz map or .json obstacle list (negation)")
    p.add_argument("--inpaint", metavar="FILE.json",
                   help='equality constraints: JSON list of {"node": k, "channel": 0-16 or name, "value": v}')
    p.add_argument("--mcmc", choices=CORRECTORS,
                   help="MCMC corrector between reverse steps (default: config's mcmc.kind)")
    p.add_argument("--composition", help="composition weights YAML (default: built-in, as config/composition.yaml)")
    p.add_argument("--problem", metavar="PROBLEM.json",
                   help="condition a conditioned model on this problem (default: unconditional samples)")
    p.add_argument("--free-site", action="store_true", help="with --problem: hide its landing site (as the planner)")
    p.add_argument("--guidance", type=float, default=0.0, metavar="W",
                   help="classifier-free guidance weight: E = (1 + W) E(x|c) - W E(x) (default 0)")
    p.add_argument("--out", required=True, help="output .npy file")
    p.set_defaults(func=cmd_sample)

    p = sub.add_parser("evaluate", help="evaluate a diffusion model",
                       description="Evaluations; `evaluate distribution` compares model samples with "
                                   "held-out optimizer trajectories.")
    evaluate_sub = p.add_subparsers(dest="target", required=True)
    e = evaluate_sub.add_parser("distribution", help="samples vs held-out optimizer trajectories, per channel",
                                description="Sample N trajectories and compare them with N held-out optimizer "
                                            "trajectories: per-channel worst-node mean difference (IQR units) and "
                                            "std ratio, dynamics defect, quaternion norm, monotone mass; writes "
                                            "report.json and PNG figures to OUT.")
    _model_options(e)
    e.add_argument("--n", type=int, default=1000, help="samples and reference trajectories (default 1000)")
    e.add_argument("--reference", default="data/heldout",
                   help="held-out dataset folder, seed not used in training (default data/heldout)")
    _sampler_options(e)
    e.add_argument("--seed", type=int, default=0, help="sampling seed (default 0)")
    e.add_argument("--out", default="out/evaluation", help="folder for report.json and figures")
    e.set_defaults(func=cmd_evaluate)
    e = evaluate_sub.add_parser("warmstart", help="SCvx from cold, diffusion, best-of-N and regression guesses",
                                description="Solve N held-out Table 2 problems with SCvx from the straight line, "
                                            "an inpainted diffusion sample, the best of SAMPLES samples and a "
                                            "regression network trained on DATA; prints the table, writes "
                                            "OUT/warmstart/report.json and warmstart.png.")
    _model_options(e)
    e.add_argument("--data", default="data/train", help="training dataset for the regression baseline")
    e.add_argument("--n", type=int, default=200, help="problems (default 200)")
    e.add_argument("--seed", type=int, default=2, help="held-out problem stream seed (default 2; training used 0)")
    e.add_argument("--samples", type=int, default=8, help="diffusion samples for best-of-N (default 8)")
    e.add_argument("--steps", type=int, help="DDIM steps per guess (default: the sampler's, 20)")
    e.add_argument("--out", default="out/evaluation", help="parent folder; results go to OUT/warmstart")
    e.set_defaults(func=cmd_evaluate_warmstart)
    e = evaluate_sub.add_parser("homotopy", help="2-D obstacle example: regression DNN vs diffusion crossing share",
                                description="Builds a 2-D powered-descent dataset around a circular obstacle (one "
                                            "convex program per homotopy class), trains a feed-forward DNN and a small "
                                            "diffusion model on it and reports the share of held-out samples that "
                                            "cross the obstacle; writes OUT/homotopy/homotopy.png and homotopy.json.")
    e.add_argument("--n-train", type=int, default=2000, help="training starts (default 2000)")
    e.add_argument("--n-test", type=int, default=200, help="held-out starts drawn like the training ones (default 200)")
    e.add_argument("--n-boundary", type=int, default=100, help="held-out starts near the class boundary (default 100)")
    e.add_argument("--seeds", type=int, default=5, help="training seeds 0..SEEDS-1 (default 5)")
    e.add_argument("--seed", type=int, default=0, help="data seed (held-out starts use seed + 1 and seed + 2)")
    e.add_argument("--sampler", choices=SAMPLERS, default="ddpm", help="diffusion reverse process (default ddpm)")
    e.add_argument("--steps", type=int, help="network evaluations (default: every step for ddpm, 20 for ddim)")
    e.add_argument("--workers", type=int, default=2,
                   help="processes training the seeds, one torch thread each (default 2; same results with 1)")
    e.add_argument("--out", default="out/evaluation", help="parent folder; results go to OUT/homotopy")
    e.set_defaults(func=cmd_evaluate_homotopy)
    e = evaluate_sub.add_parser("paper", help="the paper's experiments in one seeded run: report.json, figures, table",
                                description="Runs glideslope, risk, inpainting, the negative-energy figure, the "
                                            "distribution and warm-start studies (when data/heldout and data/train "
                                            "exist), sampling vs optimizer timing and the homotopy example at the "
                                            "paper's settings; writes OUT/paper/report.json, report.md (paper figure | "
                                            "paper value | ours | command | commit) and figures.")
    _model_options(e)
    e.add_argument("--quick", action="store_true", help="tiny settings (seconds; what the test suite runs)")
    e.add_argument("--only", help="comma-separated experiments to run (default all)")
    e.add_argument("--seed", type=int, default=0, help="sampling seed (default 0)")
    e.add_argument("--out", default="out/evaluation", help="parent folder; results go to OUT/paper")
    e.set_defaults(func=cmd_evaluate_paper)
    helps = {"glideslope": "share of segments outside the glideslope cone, composed vs plain (same seeds)",
             "risk": "share of landings where risk > 10 %, composed vs plain, over random risk maps",
             "inpainting": "exactness of inpainted entries and the left/right split around a waypoint",
             "cost": "time per sample: plain, composed, inpainted, with each MCMC corrector"}
    for target, text in helps.items():
        e = evaluate_sub.add_parser(target, help=text, description=text + "; writes report.json and PNGs.")
        _model_options(e)
        e.add_argument("--n", type=int, help="samples (per map for risk; default 50, or 100 for inpainting/cost)")
        if target == "glideslope":
            e.add_argument("--angle", type=float, default=30.0, help="glideslope angle in degrees (default 30)")
        if target == "risk":
            e.add_argument("--maps", type=int, default=20, help="random risk maps (default 20)")
        if target in ("glideslope", "risk"):
            e.add_argument("--mcmc", choices=CORRECTORS, help="MCMC corrector for the composed run")
        _sampler_options(e)
        e.add_argument("--seed", type=int, default=0, help="sampling seed (default 0)")
        e.add_argument("--composition", help="composition weights YAML (default: as config/composition.yaml)")
        e.add_argument("--out", default="out/evaluation", help="parent folder; results go to OUT/" + target)
        e.set_defaults(func=cmd_evaluate_composition)

    p = sub.add_parser("bench", help="benchmarks", description="Benchmarks; `bench scvx` times cold SCvx solves.")
    bench_sub = p.add_subparsers(dest="target", required=True)
    b = bench_sub.add_parser("scvx", help="convergence and wall time of cold SCvx solves on Table 2 problems")
    b.add_argument("--n", type=int, default=100, help="number of problems (default 100)")
    b.add_argument("--seed", type=int, default=12345, help="problem stream seed")
    b.add_argument("--distribution", help="problem distribution YAML")
    b.add_argument("--settings", help="SCvx settings YAML")
    b.add_argument("--backend", help="sub-problem backend (ScvxSettings.backend), overriding --settings' one")
    b.add_argument("--reference", action=argparse.BooleanOptionalAction, default=True,
                   help="also solve each T/W >= 1.5 draw for its reference optimum and report the gap (default on)")
    b.add_argument("--out", help="write the per-problem results as JSON here")
    b.set_defaults(func=cmd_bench)
    b = bench_sub.add_parser("planner", help="latency, acceptance and log size of the planner node",
                             description="Plan N times in a real planner node on Table 2 states and random "
                                         "risk maps; reports latency p50/p90 split by stage, accepted share "
                                         "and MCAP bytes per plan.")
    b.add_argument("--n", type=int, default=50, help="number of plans (default 50)")
    b.add_argument("--seed", type=int, default=0, help="state and map stream seed")
    b.add_argument("--param", action="append", metavar="NAME=VALUE", help="planner parameter override")
    b.add_argument("--log-dir", default="out/bench_planner", help="where the planner's MCAP log goes")
    b.add_argument("--reference", action="store_true",
                   help="also solve each accepted plan's problem (same landing site) for its reference optimum "
                        "and report the t_f gap")
    b.add_argument("--baseline", action="store_true",
                   help="also plan each request with the no-model baseline (free-site SCvx, then the nearest "
                        "admissible cells) in the same process, side by side (rows[].baseline)")
    b.add_argument("--out", help="write the per-plan results as JSON here")
    b.set_defaults(func=cmd_bench_planner)
    b = bench_sub.add_parser("replan", help="replanning from the previous plan against planning fresh (no ROS)",
                             description="Plan N Table 2 requests, fly each plan for a share of its t_f by the "
                                         "nonlinear model (plus a perturbation), then replan from there with "
                                         "and without the previous plan: acceptance, plan time p50/p90, SCvx "
                                         "iterations, t_f against the fresh plan, landing risk.")
    b.add_argument("--n", type=int, default=30, help="number of requests (default 30)")
    b.add_argument("--seed", type=int, default=0, help="state, map and flight stream seed")
    b.add_argument("--elapsed", type=float, nargs=2, default=(0.1, 0.3), metavar=("LOW", "HIGH"),
                   help="share of the first plan's t_f flown before the replan, uniform in [LOW, HIGH] (0.1 0.3)")
    b.add_argument("--perturbation", type=float, default=0.01,
                   help="std of the position and velocity perturbation per axis after the flight (default 0.01)")
    b.add_argument("--param", action="append", metavar="NAME=VALUE", help="planner parameter override")
    b.add_argument("--out", help="write the per-request results and the summary as JSON here")
    b.set_defaults(func=cmd_bench_replan)
    b = bench_sub.add_parser("warm-start", help="solve --warm-start diffusion (numpy student) against cold solves",
                             description="N problems solved cold and from the numpy student's best-of-N guess "
                                         "with each --steps: convergence, iterations, guess + solve time, t_f gap; "
                                         "then the wall time of the cold and warm `difftraj solve` commands.")
    b.add_argument("--n", type=int, default=50, help="number of problems (default 50)")
    b.add_argument("--data", help="dataset folder whose first N draws to use (e.g. data/heldout; default: fresh "
                                  "Table 2 draws of --seed)")
    b.add_argument("--seed", type=int, default=5, help="Table 2 stream without --data (default 5)")
    b.add_argument("--steps", type=int, nargs="+", default=[2, 3, 5, 10], help="DDIM steps to try (2 3 5 10)")
    b.add_argument("--samples", type=int, default=8, help="samples per guess (default 8)")
    b.add_argument("--repeats", type=int, default=10, help="runs of each command for the wall time (0: skip)")
    b.add_argument("--out", help="write the rows, the summary and the walls as JSON here")
    b.set_defaults(func=cmd_bench_warm_start)
    b = bench_sub.add_parser("reachability", help="3-DoF reachability verdicts against 6-DoF reference solves",
                             description="The planner's 3-DoF reachability test on N (Table 2 state, random site) "
                                         "pairs against reference 6-DoF solves: agreement, time, disagreements.")
    b.add_argument("--n", type=int, default=200, help="number of (state, site) pairs (default 200)")
    b.add_argument("--seed", type=int, default=0, help="pair stream seed")
    b.add_argument("--out", help="write the per-pair results as JSON here")
    b.set_defaults(func=cmd_bench_reachability)
    b = bench_sub.add_parser("flood", help="planner/plan round trip, quiet and under a fast lander/state stream",
                             description="A real planner node; a second process streams LanderState (a share "
                                         "invalid) on localhost; planner/plan round trips quiet and under it.")
    b.add_argument("--rate", type=float, default=1000.0, help="lander/state messages per second (default 1000)")
    b.add_argument("--invalid", type=float, default=0.5, help="share of the stream with a NaN position (0.5)")
    b.add_argument("--plans", type=int, default=5, help="planner/plan calls per phase (default 5)")
    b.add_argument("--topic", help="publish the stream here instead (e.g. decoy/state: the publisher's own load, "
                                   "with nothing reaching the planner)")
    b.add_argument("--out", help="write the report as JSON here")
    b.set_defaults(func=cmd_bench_flood)
    b = bench_sub.add_parser("interruptions", help="how promptly a plan stops on a cancel or a deadline (no ROS)")
    b.add_argument("--n", type=int, default=10, help="number of states (default 10)")
    b.add_argument("--seed", type=int, default=0, help="state and map stream seed")
    b.add_argument("--param", action="append", metavar="NAME=VALUE", help="planner parameter override")
    b.set_defaults(func=cmd_bench_interruptions)
    b = bench_sub.add_parser("action-cancel", help="cancel latency of the planner/plan_landing action")
    b.add_argument("--n", type=int, default=10, help="number of goals (default 10)")
    b.add_argument("--seed", type=int, default=0, help="map and cancel-time seed")
    b.add_argument("--param", action="append", metavar="NAME=VALUE", help="planner parameter override")
    b.set_defaults(func=cmd_bench_action_cancel)
    return parser


def _torch_model(args):
    """Whether ``solve --warm-start diffusion`` samples a torch model (else the numpy student: no torch)."""
    from difftraj_ros.planning.warm_start import numpy_path
    return not numpy_path(args.model, args.criterion)


def _samples(args):
    """Whether the command runs a torch model (``solve`` only with ``--warm-start diffusion`` and a ``.pt``
    ``--model``): only then torch."""
    if args.command != "solve":
        return True
    return getattr(args, "warm_start", None) == "diffusion" and _torch_model(args)


def main(argv=None):
    args = build_parser().parse_args(argv)
    try:
        if getattr(args, "threads", None) is not None and _samples(args):
            torch_threads(as_int("--threads", args.threads, 1))
        return args.func(args)
    except (ValueError, OSError) as exc:  # ConfigError, ModelFileError, bad composition, file errors
        print(f"difftraj {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"difftraj {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
