"""The ``difftraj`` command: ``demo``, ``solve``, ``dataset``, ``train``, ``distill``, ``export-numpy``, ``sample``,
``evaluate``, ``bench``, ``config``, ``replay``, ``mcap``.

One module per group registers its subcommands (``register(subparsers)``): ``node`` (demo, replay,
mcap), ``solve``, ``models`` (dataset, train, distill, export-numpy, sample), ``evaluate``, ``bench`` and
``config``; ``arguments`` holds what they share. Each subcommand has ``--help``. Imports are per
command: the modules load no torch, cvxpy or ROS until a handler runs (``difftraj solve`` never
does, nor ``--warm-start diffusion`` with the default numpy student; ``test/test_lazy_imports.py``).
"""

import argparse
import sys

from difftraj_ros.cli import bench, config, evaluate, models, node, solve
from difftraj_ros.cli.arguments import torch_threads
from difftraj_ros.core.validation import as_int

GROUPS = (node, solve, models, evaluate, bench, config)   # in the order of `difftraj --help`
DESCRIPTION = ("The difftraj command: the planner graph's tools, solver, models, evaluation, benchmarks and "
               "configuration files.")


def build_parser():
    parser = argparse.ArgumentParser(prog="difftraj", description=DESCRIPTION)
    sub = parser.add_subparsers(dest="command", required=True)
    for group in GROUPS:
        group.register(sub)
    return parser


def _samples(args):
    """Whether the command runs a torch model (``solve`` only with ``--warm-start diffusion`` and a ``.pt``
    ``--model``): only then torch."""
    if args.command != "solve":
        return True
    return getattr(args, "warm_start", None) == "diffusion" and solve.torch_model(args)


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
