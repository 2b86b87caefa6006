"""The ``difftraj`` command: ``solve``, ``dataset``, ``bench``. Each subcommand has ``--help``."""

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from . import layout as L
from .config import ConfigError, load_yaml
from .problem import Problem
from .sampling import ProblemDistribution
from .scvx import ScvxSettings, solve


def _settings(path):
    return load_yaml(ScvxSettings, path) if path else ScvxSettings()


def _distribution(path):
    return load_yaml(ProblemDistribution, path) if path else ProblemDistribution()


def cmd_solve(args):
    problem = Problem.from_json(args.problem)
    guess = None
    if args.guess:
        guess = np.load(args.guess)
        if guess.shape != (problem.K, L.CHANNELS):
            raise ConfigError(args.guess, f"guess must be a ({problem.K}, {L.CHANNELS}) array, got {guess.shape}")
    solution = solve(problem, initial_guess=guess, settings=_settings(args.settings))
    print(summary(problem, solution))
    if args.out:
        record = {key: value for key, value in solution.to_dict().items() if key != "history"}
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
    from . import dataset
    result = dataset.generate(args.out, n=args.n, seed=args.seed, workers=args.workers, scheduler=args.scheduler,
                              distribution=_distribution(args.distribution), settings=_settings(args.settings))
    print(json.dumps(result, indent=1))
    return 0


def cmd_bench(args):
    from . import bench
    report = bench.bench_scvx(n=args.n, seed=args.seed, distribution=_distribution(args.distribution),
                              settings=_settings(args.settings))
    print(bench.format_report(report))
    if args.out:
        Path(args.out).write_text(json.dumps(report, indent=1))
    return 0


def build_parser():
    parser = argparse.ArgumentParser(prog="difftraj", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("solve", help="solve one landing problem with SCvx",
                       description="Solve the problem in PROBLEM.json (keys in the README) and print a summary.")
    p.add_argument("problem", help="problem JSON file")
    p.add_argument("--guess", help="initial guess, a K x 17 .npy trajectory (default: straight line)")
    p.add_argument("--out", help="write the solution JSON here")
    p.add_argument("--settings", help="SCvx settings YAML (default: built-in, as config/scvx.yaml)")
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
    p.set_defaults(func=cmd_dataset)

    p = sub.add_parser("bench", help="benchmarks", description="Benchmarks; `bench scvx` times cold SCvx solves.")
    bench_sub = p.add_subparsers(dest="target", required=True)
    b = bench_sub.add_parser("scvx", help="convergence and wall time of cold SCvx solves on Table 2 problems")
    b.add_argument("--n", type=int, default=100, help="number of problems (default 100)")
    b.add_argument("--seed", type=int, default=12345, help="problem stream seed")
    b.add_argument("--distribution", help="problem distribution YAML")
    b.add_argument("--settings", help="SCvx settings YAML")
    b.add_argument("--out", help="write the per-problem results as JSON here")
    b.set_defaults(func=cmd_bench)
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ConfigError, FileNotFoundError) as exc:
        print(f"difftraj {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"difftraj {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
