"""The command line keeps every subcommand the docs promise (edits of build_parser that
drop one have happened; this catches them)."""

import argparse

from vdiff.cli import build_parser


def test_every_documented_subcommand_is_registered():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert {"train", "config", "data", "eval", "plan", "refscores", "baseline",
            "reproduce-table"} <= set(sub.choices)


def test_train_overrides_reach_the_config():
    args = build_parser().parse_args(["train", "maze=medium", "train.lr=1e-3"])
    assert args.overrides == ["maze=medium", "train.lr=1e-3"]
