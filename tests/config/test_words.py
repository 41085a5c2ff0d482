"""Every command takes its own options as key=value too: one shape of command line."""

import pytest

from vdiff.cli import build_parser, main
from vdiff.config import ConfigError
from vdiff.config.words import as_flags


@pytest.fixture(scope="module")
def parser():
    return build_parser()


def test_options_as_key_value_become_the_flags_they_name(parser):
    assert as_flags(parser, ["refscores", "umaze", "episodes=3", "no_progress=true",
                             "policies=random,expert"]) == \
        ["refscores", "umaze", "--episodes=3", "--no-progress", "--policies", "random", "expert"]
    assert as_flags(parser, ["reproduce-table", "dry-run=false", "seeds=2",
                             "eval.final_episodes=5"]) == \
        ["reproduce-table", "--seeds=2", "eval.final_episodes=5"]
    # a switch under a subcommand's options; a config group stays a word
    assert as_flags(parser, ["-v", "eval", "ck.pt", "json=true", "planner=mppi"]) == \
        ["-v", "eval", "ck.pt", "--json", "planner=mppi"]
    # nested subcommands: data generate's --steps
    assert as_flags(parser, ["data", "generate", "umaze", "steps=5000"]) == \
        ["data", "generate", "umaze", "--steps=5000"]


def test_parsed_the_same_as_the_flags(parser):
    a = parser.parse_args(as_flags(parser, ["reproduce-table", "mazes=umaze,medium", "seeds=2",
                                            "force=true", "budget=smoke"]))
    b = parser.parse_args(["reproduce-table", "--mazes", "umaze", "medium", "--seeds", "2",
                           "--force", "--budget", "smoke"])
    assert vars(a) == vars(b)
    assert a.seeds == 2 and a.force and a.budget == "smoke"


def test_config_overrides_are_left_to_the_config(parser):
    words = ["train", "maze=medium", "train.lr=1e-3", "seed=1"]
    assert as_flags(parser, words) == words  # train has no such options: all overrides


def test_a_key_that_names_nothing_is_one_line_exit_2(parser, capsys):
    with pytest.raises(ConfigError, match="bogus: not a setting of vdiff refscores"):
        as_flags(parser, ["refscores", "bogus=1"])
    with pytest.raises(ConfigError, match="dry_run: must be true or false, got 'maybe'"):
        as_flags(parser, ["reproduce-table", "dry_run=maybe"])
    assert main(["migrate", "check=perhaps"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["vdiff: error: check: must be true or false, got 'perhaps'"]


def test_commands_whose_positionals_are_paths_refuse_an_unknown_key(parser, capsys):
    # compare and release take checkpoints only: a key=value word that names none of their
    # options is a mistaken setting, not a file to look for
    for words in (["compare", "ck.pt", "bad=1"], ["release", "ck.pt", "bad=1"]):
        with pytest.raises(ConfigError, match="bad: not a setting of vdiff "):
            as_flags(parser, words)
    # eval's positionals are paths and planner overrides: the word reaches its own check
    assert as_flags(parser, ["eval", "ck.pt", "planner=mppi"]) == ["eval", "ck.pt", "planner=mppi"]


def test_an_option_with_an_optional_value_is_the_flag_alone_for_true(parser):
    # release --index [FOLDER]: index=true is the flag (its default folder), not a folder "true"
    assert as_flags(parser, ["release", "index=true"]) == ["release", "--index"]
    assert as_flags(parser, ["release", "index=false"]) == ["release"]
    assert as_flags(parser, ["release", "index=out/rel"]) == ["release", "--index=out/rel"]
    assert parser.parse_args(as_flags(parser, ["release", "index=true"])).index == "releases"


def test_a_value_argparse_refuses_is_one_line_exit_2(capsys):
    # argparse's own refusals (a bad int, a bad choice) come as one line too, not its usage
    for words, says in ((["reproduce-table", "seeds=x"], "argument --seeds: invalid int value"),
                        (["baseline", "nope", "umaze"], "invalid choice: 'nope' (choose from "
                                                        "'mppi', 'cql', 'iql')")):
        with pytest.raises(SystemExit) as exit_:
            main(words)
        assert exit_.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and says in err[0], err


def test_a_list_option_does_not_swallow_the_overrides_after_it(parser):
    # mazes=a,b is --mazes a b: placed last, so that an override after it stays an override
    args = parser.parse_args(as_flags(parser, ["reproduce-table", "mazes=umaze,medium",
                                               "eval.final_episodes=5", "seeds=2"]))
    assert args.mazes == ["umaze", "medium"] and args.overrides == ["eval.final_episodes=5"]
    assert args.seeds == 2
