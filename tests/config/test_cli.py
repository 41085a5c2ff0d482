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


def test_every_planner_setting_is_a_flag_that_means_its_override():
    """vdiff eval / plan's flags are generated from PlannerConfig: each field (its label
    aside) is one, and a flag is the eval.planner override it names."""
    import dataclasses

    from vdiff.cli import _eval_config, build_parser
    from vdiff.config import load_config
    from vdiff.config.schema import PlannerConfig

    parser = build_parser()
    for command in ("eval", "plan"):
        sub = next(a for a in parser._actions if hasattr(a, "choices") and a.choices
                   and command in a.choices).choices[command]
        dests = {a.dest for a in sub._actions}
        assert {f.name for f in dataclasses.fields(PlannerConfig)} - {"name"} <= dests
        sub.format_help()  # every help string renders
    args = parser.parse_args(["eval", "ckpt.pt", "--planner", "mppi", "--k", "8",
                              "--arrival-fractions", "1,0.5", "--keep-previous",
                              "--tie-break", "none", "--sampler", "ddim"])
    got = _eval_config(args)
    want = load_config(["planner=mppi", "eval.planner.k=8", "eval.planner.arrival_fractions=[1,0.5]",
                        "eval.planner.keep_previous=true", "eval.sampler=ddim"]).eval
    assert got == want and got.planner.k == 8 and got.planner.arrival_fractions == [1.0, 0.5]


def test_a_command_line_builds_only_its_own_package_command_with_the_same_help():
    """`vdiff --help` and a bad key answer without importing torch: of the commands defined
    by their packages only the named one is built, and each is listed with its own help."""
    import subprocess
    import sys

    from vdiff.cli import PACKAGE_COMMANDS

    def helps(parser):
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        return {a.dest: a.help for a in sub._choices_actions}, sub.choices

    full, full_choices = helps(build_parser())
    lazy, lazy_choices = helps(build_parser(["train", "maze=umaze"]))
    assert lazy == full and set(PACKAGE_COMMANDS) <= set(full)
    assert all(PACKAGE_COMMANDS[name][0] == full[name] for name in PACKAGE_COMMANDS)
    # the placeholder has no options; the named command has its own
    assert not {a.dest for a in lazy_choices["migrate"]._actions} - {"help"}
    _, named = helps(build_parser(["-v", "migrate", "--check"]))
    assert "check" in {a.dest for a in named["migrate"]._actions}
    code = ("import sys\nfrom vdiff.cli import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('torch', 'mujoco', 'lightning') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]"
