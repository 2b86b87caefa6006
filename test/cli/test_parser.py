"""The ``difftraj`` parser built from the command modules (difftraj_ros.cli): every help renders, the
groups keep their order, and the shared arguments keep their types."""

import argparse

from difftraj_ros.cli import build_parser
from difftraj_ros.cli.arguments import parameter_overrides


def subparsers(parser, prefix=("difftraj",)):
    """``[(command words, parser)]`` of ``parser`` and every subcommand below it."""
    found = [(prefix, parser)]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                found += subparsers(sub, prefix + (name,))
    return found


def test_every_help_renders_and_the_commands_keep_their_order():
    parser = build_parser()
    helps = {" ".join(words): sub.format_help() for words, sub in subparsers(parser)}   # "10 %" once failed here
    assert len(helps) == 34 and all(text.startswith("usage: ") for text in helps.values())
    assert not [words for words, text in helps.items() if "``" in text]   # plain text, not reST (issue 34)
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices
    assert list(commands) == ["demo", "replay", "mcap", "solve", "dataset", "train", "retrieval-library", "distill",
                              "export-numpy", "sample", "evaluate", "bench", "config"]


def test_the_shared_arguments_parse_alike_in_every_group():
    parser = build_parser()
    args = parser.parse_args(["bench", "planner", "--n", "3", "--seed", "4", "--param", "candidates=8",
                              "--param", "sampler=ddpm", "--out", "x.json"])
    assert (args.n, args.seed, args.out) == (3, 4, "x.json")
    assert parameter_overrides(args.param) == {"candidates": 8, "sampler": "ddpm"}
    assert parser.parse_args(["sample", "--n", "2", "--out", "s.npy"]).threads == 1
    assert parser.parse_args(["evaluate", "risk"]).out == "out/evaluation"
