"""The data and the models: ``difftraj dataset``, ``train``, ``distill``, ``export-numpy``, ``sample``."""

from difftraj_ros.cli.arguments import add, distribution, model_options, sampler_options, scvx_settings, torch_threads
from difftraj_ros.composition.choices import CORRECTORS

DEVICE_HELP = "torch device (default: cuda if available, else cpu)"
RESTART_HELP = "ignore OUT.state.pt and start from step 0"


def register(sub):
    for register_command in (_register_dataset, _register_train, _register_retrieval_library, _register_distill,
                             _register_export_numpy, _register_sample):
        register_command(sub)


def _register_dataset(sub):
    p = sub.add_parser("dataset", help="generate a training dataset from the Table 2 distribution",
                       description="Sample N problems (Table 2), solve each with SCvx and append the results "
                                   "to OUT/records.jsonl. Rerunning with the same OUT resumes.")
    add(p, "n", "number of problems", required=True)
    add(p, "seed", "problem stream seed (default 0)", default=0)
    add(p, "out", "dataset folder", required=True)
    p.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    p.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://host:8786 (instead of local workers)")
    p.add_argument("--distribution", help="problem distribution YAML (default: Table 2, as config/dataset.yaml)")
    p.add_argument("--settings", help="SCvx settings YAML")
    p.add_argument("--free-site", action="store_true",
                   help="free-site records: each draw's divert (site free, the planner's glideslope), its in-flight "
                        "tails and a nearby fixed site (data/free_site.py; with config/dataset_free_site.yaml "
                        "for the planner's vehicle)")
    p.add_argument("--near-sites", type=int, help="with --free-site: fixed sites near each divert's, solved warm "
                                                  "(default 3): the site-hidden samples' spread")
    p.set_defaults(func=cmd_dataset)


def cmd_dataset(args):
    import json

    from difftraj_ros.data import dataset
    result = dataset.generate(args.out, n=args.n, seed=args.seed, workers=args.workers, scheduler=args.scheduler,
                              distribution=distribution(args.distribution), settings=scvx_settings(args.settings),
                              free_site=free_site_settings(args))
    print(json.dumps(result, indent=1))
    return 0


def free_site_settings(args):
    """The free-site settings of ``difftraj dataset`` (None: a fixed-site dataset)."""
    from difftraj_ros.data.free_site import FreeSiteSettings
    near = {} if args.near_sites is None else {"near_sites": args.near_sites}
    return FreeSiteSettings(**near) if args.free_site else None


def _register_train(sub):
    p = sub.add_parser("train", help="train a trajectory diffusion model on a dataset",
                       description="Train the diffusion model on the converged trajectories of DATA (a dataset "
                                   "folder or an N x K x 17 .npy). Writes the EMA model to OUT every "
                                   "checkpoint_every steps and the resumable state to OUT.state.pt; rerunning "
                                   "the same command resumes.")
    p.add_argument("--data", required=True, help="dataset folder (difftraj dataset) or .npy trajectory array")
    p.add_argument("--config", help="training YAML (default: built-in, as config/train.yaml)")
    add(p, "out", "model file to write, e.g. model.pt", required=True)
    p.add_argument("--restart", action="store_true", help=RESTART_HELP)
    p.add_argument("--device", help=DEVICE_HELP)
    p.set_defaults(func=cmd_train)


def cmd_train(args):
    from difftraj_ros.data.conditions import free_site_training_set, training_set
    from difftraj_ros.data.dataset import dataset_seed, is_free_site
    from difftraj_ros.diffusion.pipeline import default_device
    from difftraj_ros.diffusion.training import TrainConfig, Trainer
    config = TrainConfig.from_yaml(args.config) if args.config else TrainConfig()
    if is_free_site(args.data):   # each solve's site shown or hidden as the data says
        trajectories, conditions, site_given = free_site_training_set(args.data)
    else:
        (trajectories, conditions), site_given = training_set(args.data, config.conditioned), None
    print(f"training {config.parameterization} {config.architecture} on {len(trajectories)} trajectories "
          f"from {args.data}, {config.steps} steps -> {args.out}")
    trainer = Trainer(config, trajectories, args.out, device=args.device or default_device(), source=args.data,
                      dataset_seed=dataset_seed(args.data), conditions=conditions, site_given=site_given)
    result = trainer.run(resume=not args.restart)
    val_loss = result["last"].get("val_loss", float("nan"))
    print(f"wrote {args.out} (step {result['steps']}, validation loss {val_loss:.4f}, "
          f"{result['wall_s']:.0f} s of training)")
    return 0


def _register_retrieval_library(sub):
    p = sub.add_parser("retrieval-library", help="the retrieval baseline's library from a free-site dataset",
                       description="Write the site-hidden solves (diverts and in-flight tails) of a free-site dataset "
                                   "as the nearest-neighbour library of site_selection: retrieval "
                                   "(planning/retrieval.py).")
    p.add_argument("--data", required=True, help="free-site dataset folder (difftraj dataset --free-site)")
    add(p, "out", "library file to write, e.g. difftraj_ros/models/retrieval.npz", required=True)
    p.set_defaults(func=cmd_retrieval_library)


def cmd_retrieval_library(args):
    from difftraj_ros.data.dataset import load_free_site
    from difftraj_ros.planning.retrieval import TrajectoryLibrary
    from difftraj_ros.vehicle.problem import Problem
    hidden = [(params, trajectory) for params, trajectory, given in load_free_site(args.data, near_sites_hidden=False)
              if not given]   # the optima: diverts and tails
    library = TrajectoryLibrary.from_solves([Problem.from_dict(p) for p, _ in hidden], [t for _, t in hidden])
    print(f"wrote {library.save(args.out)} ({len(hidden)} site-hidden solves of {args.data})")
    return 0


def _register_distill(sub):
    p = sub.add_parser("distill", help="distill an eps-network from the energy model (no dataset needed)",
                       description="Sample the energy TEACHER on Table 2 conditions (cached in OUT.teacher.npz), "
                                   "then train an eps-parameterized student to match the teacher's eps on noised "
                                   "samples (diffusion/distillation.py). Resumable as train.")
    add(p, "out", "student model file to write, e.g. eps_student.pt", required=True)
    p.add_argument("--teacher", help="energy model file (default: the bundled model)")
    p.add_argument("--samples", type=int, default=6000, help="teacher samples to distill on (default 6000)")
    p.add_argument("--teacher-steps", type=int, default=20, help="DDIM steps of the teacher samples (default 20)")
    p.add_argument("--steps", type=int, default=10000, help="optimizer steps (default 10000)")
    p.add_argument("--parameterization", choices=("v", "eps"), default="v", help="student output (default v)")
    p.add_argument("--init", help="model file of the same network to start from (no warm-up then)")
    add(p, "seed", default=0)
    p.add_argument("--restart", action="store_true", help=RESTART_HELP)
    p.add_argument("--device", help=DEVICE_HELP)
    p.set_defaults(func=cmd_distill)


def teacher_samples(teacher, cache, samples, steps):
    """The teacher's samples to distill on (Table 2 stream 4) and to validate on (held-out stream 1, 256),
    as arrays ``{train,val}_{samples,conditions}``; drawn once, then read from ``cache`` (``.npz``)."""
    import numpy as np

    from difftraj_ros.composition.composed import ComposedSampler
    from difftraj_ros.data.conditions import table2_conditions
    if not cache.is_file():
        sets = {}
        for name, stream, count in (("train", 4, samples), ("val", 1, 256)):
            conditions = table2_conditions(count, seed=stream)
            drawn = ComposedSampler(teacher).sample(count, steps=steps, seed=stream, condition=conditions)
            sets.update({f"{name}_samples": drawn, f"{name}_conditions": conditions})
            print(f"{count} teacher samples ({steps} DDIM steps) on Table 2 stream {stream}")
        cache.parent.mkdir(parents=True, exist_ok=True)
        np.savez(cache, **sets)
    return np.load(cache)


def cmd_distill(args):
    from pathlib import Path

    from difftraj_ros.diffusion.distillation import DistillConfig, Distiller
    from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
    torch_threads(1)
    teacher = TrajectoryPipeline.from_file(args.teacher, device=args.device)
    data = teacher_samples(teacher, Path(args.out).with_name(Path(args.out).name + ".teacher.npz"), args.samples,
                           args.teacher_steps)
    config = DistillConfig(steps=args.steps, seed=args.seed, parameterization=args.parameterization,
                           warmup_steps=0 if args.init else DistillConfig.warmup_steps)
    distiller = Distiller(teacher, data["train_samples"], data["train_conditions"], args.out, config,
                          validation=(data["val_samples"], data["val_conditions"]), init=args.init)
    result = distiller.run(resume=not args.restart)
    last = result["last"]
    print(f"wrote {args.out} (step {result['steps']}, held-out loss {last.get('val_loss', float('nan')):.4f}, "
          f"|eps_S - eps_T|^2 = {last.get('val_relative', float('nan')):.3f} of |eps_T|^2, {result['wall_s']:.0f} s)")
    return 0


def _register_export_numpy(sub):
    p = sub.add_parser("export-numpy", help="write a forward-only model's weights as a .npz for the numpy student",
                       description="Export a forward-only (eps or v) unet1d model file to the .npz that "
                                   "diffusion/numpy_student.py runs without torch (solve --warm-start diffusion).")
    p.add_argument("model", help="model file (.pt), e.g. difftraj_ros/models/eps_student.pt")
    p.add_argument("out", help=".npz file to write, e.g. difftraj_ros/models/eps_student.npz")
    p.set_defaults(func=cmd_export_numpy)


def cmd_export_numpy(args):
    from difftraj_ros.diffusion.numpy_student import export
    print(f"wrote {export(args.model, args.out)}")
    return 0


def _register_sample(sub):
    p = sub.add_parser("sample", help="sample trajectories from a diffusion model",
                       description="Draw N trajectories from the model and write an N x 20 x 17 float array "
                                   "(physical non-dimensional units, layout of the README) to OUT.")
    model_options(p, "model file (default: the bundled student eps_student.pt; with --mcmc ula/mala/hmc the "
                     "energy teacher default.pt)")
    add(p, "n", "number of trajectories", required=True)
    sampler_options(p)
    add(p, "seed", "random seed (default 0)", default=0)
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
    p.add_argument("--problem", metavar="PROBLEM.json", action="append",
                   help="condition a conditioned model on this problem (default: unconditional samples); repeated: "
                        "the mixture of the conditionals (an energy model; default then the energy teacher)")
    p.add_argument("--free-site", action="store_true", help="with --problem: hide its landing site (as the planner)")
    p.add_argument("--guidance", type=float, default=0.0, metavar="W",
                   help="classifier-free guidance weight: E = (1 + W) E(x|c) - W E(x) (default 0)")
    add(p, "out", "output .npy file", required=True)
    p.set_defaults(func=cmd_sample)


def composed_sampler(args):
    """The ``sample`` command's ``ComposedSampler``: the model, the composition and its terms from the options."""
    from difftraj_ros.composition.composed import ComposedSampler, CompositionConfig
    from difftraj_ros.composition.inpainting import Inpainting
    from difftraj_ros.core.risk_map import load_risk_map
    from difftraj_ros.diffusion.checkpoint import default_model
    from difftraj_ros.diffusion.pipeline import TrajectoryPipeline
    config = CompositionConfig.from_yaml(args.composition) if args.composition else CompositionConfig()
    mcmc = args.mcmc if args.mcmc is not None else config.mcmc.kind
    energy = mcmc != "none" or len(args.problem or ()) > 1   # MCMC and mixture weights need energies
    pipeline = TrajectoryPipeline.from_file(args.model or default_model(energy), device=args.device)
    return ComposedSampler(
        pipeline, config, glideslope_deg=args.glideslope,
        risk_map=load_risk_map(args.risk_map) if args.risk_map else None,
        inpainting=Inpainting.from_json(args.inpaint, pipeline.horizon) if args.inpaint else None,
        mcmc=args.mcmc, guidance=args.guidance)


def cmd_sample(args):
    import time
    from pathlib import Path

    import numpy as np
    composed = composed_sampler(args)
    conditions = {}
    if args.problem:
        from difftraj_ros.diffusion.conditioning import condition_vector
        from difftraj_ros.vehicle.problem import Problem
        vectors = np.stack([condition_vector(Problem.from_json(path)) for path in args.problem])
        conditions = {"condition": vectors[0]} if len(vectors) == 1 else {"mixture": vectors}
    start = time.perf_counter()
    samples = composed.sample(args.n, sampler=args.sampler, steps=args.steps, seed=args.seed,
                              batch_size=args.batch_size, use_site=not args.free_site, **conditions)
    elapsed = time.perf_counter() - start
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    np.save(out, samples)
    print(f"wrote {out}: {samples.shape[0]} x {samples.shape[1]} x {samples.shape[2]} trajectories "
          f"({args.sampler}, {elapsed:.2f} s of sampling on {composed.pipeline.device})")
    return 0
