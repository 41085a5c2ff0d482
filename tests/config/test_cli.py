"""The command line keeps every subcommand the docs promise (edits of build_parser that
drop one have happened; this catches them)."""

import argparse

import pytest

from vdiff.cli import build_parser


def test_every_documented_subcommand_is_registered():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert {"train", "config", "data", "eval", "plan", "refscores", "baseline",
            "reproduce-table"} <= set(sub.choices)


def test_train_overrides_reach_the_config():
    args = build_parser().parse_args(["train", "maze=medium", "train.lr=1e-3"])
    assert args.overrides == ["maze=medium", "train.lr=1e-3"]


def test_eval_and_plan_compose_the_planner_from_key_value_words():
    """vdiff eval / plan take the planner as the config's own words (planner=NAME,
    eval.planner.*), each command with its default preset."""
    from vdiff.cli import build_parser
    from vdiff.cli.planner import eval_config
    from vdiff.config import load_config

    parser = build_parser()
    for command in ("eval", "plan"):
        sub = next(a for a in parser._actions if hasattr(a, "choices") and a.choices
                   and command in a.choices).choices[command]
        # the planner's settings are key=value words of the config, not flags of their own
        assert not {a.dest for a in sub._actions} & {"k", "scorer", "planner", "sampler"}
        # ... and listed in its help, with the schema's choices
        assert "eval.planner.scorer.kind {plan,model,sim,learned}:" in sub.format_help()
    got = eval_config(["planner=mppi", "eval.planner.k=8",
                        "eval.planner.goals.arrival_fractions=[1,0.5]", "eval.sampler=ddim"])
    want = load_config(["planner=mppi", "eval.planner.k=8", "eval.planner.goals.arrival_fractions=[1,0.5]",
                        "eval.sampler=ddim"]).eval
    assert got == want and got.planner.k == 8 and got.planner.goals.arrival_fractions == [1.0, 0.5]
    # one default planner for both commands (and training): conf/config.yaml's
    assert eval_config().planner == load_config([]).eval.planner
    assert load_config([]).eval.planner.name == "open_loop"


def test_the_sampling_steps_are_bounded_by_the_evaluated_models_T_not_the_default_mazes():
    """A Medium model of T = 128 samples with all 128 steps; the default maze's T (U-Maze: 32)
    does not refuse it, and more steps than the model's T are refused naming the key."""
    from vdiff.cli.planner import eval_config
    from vdiff.config import ConfigError, load_config

    medium = load_config(["maze=medium"])  # a Medium model of T = 128
    assert eval_config(["eval.sampling_steps=128"], medium).sampling_steps == 128
    assert eval_config(["eval.sampling_steps=7"], load_config(["diffusion.n_timesteps=8"])).sampling_steps == 7
    with pytest.raises(ConfigError, match=r"eval.sampling_steps: must be in \[1, diffusion.n_timesteps=64\]"):
        eval_config(["eval.sampling_steps=128"], load_config(["maze=medium", "diffusion.n_timesteps=64"]))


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


def test_the_printed_result_says_what_the_planner_knew_even_when_nothing(capsys):
    from vdiff.cli.planner import print_eval

    report = {"env_id": "maze2d-umaze-v1", "task": "single", "episodes": 2, "planner": "mppi",
              "return_mean": 150.0, "return_se": 1.0, "score_mean": 1.2, "score_se": 0.01,
              "success_rate": 1.0, "wall_seconds": 3.0}
    for knows, says in (("none", "knows none beyond"), ("dynamics+map", "knows dynamics+map"),
                        ("simulator", "knows simulator")):
        print_eval({**report, "knowledge": knows, "privileged": knows == "simulator"})
        line = capsys.readouterr().out
        assert says in line and ("PRIVILEGED" in line) == (knows == "simulator"), line
