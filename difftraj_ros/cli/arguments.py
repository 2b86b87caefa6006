"""What the command modules share: the common arguments, the settings files, and printing a report.

Every command module imports only this and torch-free option names at load time; a handler
imports what it runs (``test/test_lazy_imports.py``).
"""

import json
from pathlib import Path

from difftraj_ros.core.validation import ConfigError, load_yaml
from difftraj_ros.diffusion.choices import DEFAULT_DDIM_STEPS, SAMPLERS

THREADS_HELP = ("torch threads for sampling (default 1, as the planner: on a loaded machine a second thread mostly "
                "waits for a busy core)")

# The common arguments' shared parts; the default, the help and ``required`` are each command's.
COMMON = {
    "n": {"type": int},
    "seed": {"type": int},
    "out": {},
    "param": {"action": "append", "metavar": "NAME=VALUE"},
    "threads": {"type": int, "default": 1, "metavar": "N", "help": THREADS_HELP},
}


def add(parser, name, help=None, **options):
    """Add the common argument ``--name`` (a key of :data:`COMMON`) with this command's help and options."""
    spec = {**COMMON[name], **options}
    if help is not None:
        spec["help"] = help
    parser.add_argument("--" + name, **spec)


def model_options(parser, model_help="model file (default: the bundled model)"):
    """``--model``, ``--device`` and ``--threads``: the options of every command that samples a model."""
    parser.add_argument("--model", help=model_help)
    parser.add_argument("--device", help="torch device (default: cuda if available, else cpu)")
    add(parser, "threads")


def sampler_options(parser):
    """``--sampler`` and ``--steps``: the reverse process of the commands that sample."""
    parser.add_argument("--sampler", choices=SAMPLERS, default="ddim", help="reverse process (default ddim)")
    parser.add_argument("--steps", type=int, help=f"network evaluations (default: {DEFAULT_DDIM_STEPS} for ddim, "
                                                  "every step for ddpm)")


def scvx_settings(path):
    """``ScvxSettings`` from a YAML file, or the defaults (cvxpy is slow to import: only solving commands pay)."""
    from difftraj_ros.scvx.solver import ScvxSettings
    return load_yaml(ScvxSettings, path) if path else ScvxSettings()


def distribution(path):
    """``ProblemDistribution`` from a YAML file, or Table 2."""
    from difftraj_ros.vehicle.distribution import ProblemDistribution
    return load_yaml(ProblemDistribution, path) if path else ProblemDistribution()


def parameter_overrides(pairs):
    """``["name=value", ...]`` → ``{name: value}`` with YAML typing (``8`` int, ``0.5`` float, ``ddpm`` str)."""
    import yaml
    out = {}
    for pair in pairs or []:
        name, sep, value = pair.partition("=")
        if not sep or not name:
            raise ConfigError("--param", f"expected NAME=VALUE, got {pair!r}")
        out[name] = yaml.safe_load(value)
    return out


def torch_threads(count):
    import torch
    torch.set_num_threads(count)


def write_json(path, record, indent=1):
    Path(path).write_text(json.dumps(record, indent=indent))


def reporting(run, indent=1):
    """The handler of a report command: ``run(args) → (text, record)``; it prints the text and, with
    ``--out``, writes the record there as JSON. Exit code 0."""
    def handler(args):
        text, record = run(args)
        print(text)
        if getattr(args, "out", None):
            write_json(args.out, record, indent)
        return 0
    handler.__doc__ = run.__doc__
    return handler
