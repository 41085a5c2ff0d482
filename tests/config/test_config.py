"""The real conf/ files compose into valid configs; bad input fails in one line naming the key."""

import subprocess
import sys

import pytest

from vdiff.config import ConfigError, config_to_dict, load_config, to_run_config
from vdiff.config.loading import GROUPS, group_options


def test_defaults_are_umaze_v_cpu():
    cfg = load_config()
    assert (cfg.maze.name, cfg.diffusion.parameterization, cfg.budget.name) == ("umaze", "v", "cpu")
    assert cfg.maze.horizon == 128
    assert cfg.diffusion.n_timesteps == 32  # vd halves Diffuser's 64 on U-Maze


@pytest.mark.parametrize(
    "variant,maze,steps,horizon,param",
    [("diffuser", "umaze", 64, 128, "x0"), ("diffuser", "medium", 256, 256, "x0"),
     ("diffuser", "large", 256, 384, "x0"), ("vd", "umaze", 32, 128, "v"),
     ("vd", "medium", 128, 256, "v"), ("vd", "large", 128, 384, "v")],
)
def test_variant_table(variant, maze, steps, horizon, param):
    cfg = load_config([f"variant={variant}", f"maze={maze}"])
    assert cfg.diffusion.n_timesteps == steps
    assert cfg.maze.horizon == horizon
    assert cfg.diffusion.parameterization == param


def test_param_group_overrides_variant_and_value_overrides_interpolation():
    cfg = load_config(["variant=diffuser", "param=v", "diffusion.n_timesteps=16", "diffusion.eta=0.5"])
    assert cfg.diffusion.parameterization == "v"
    assert cfg.diffusion.n_timesteps == 16
    assert cfg.diffusion.eta == 0.5
    assert "diffuser-v-T16-eta0.5-cpu/seed0" in cfg.run_name


def test_every_group_option_composes():
    for group in GROUPS:
        for option in group_options(group):
            load_config([f"{group}={option}"])


@pytest.mark.parametrize(
    "override,fragment",
    [("train.lrr=1", "train.lrr"), ("train.lr=-1", "train.lr"), ("diffusion.eta=1.5", "diffusion.eta"),
     ("maze=nowhere", "maze"), ("train.batch_size=abc", "train.batch_size"),
     ("maze.horizon=30", "maze.horizon"), ("eval.sampling_steps=1000", "eval.sampling_steps"),
     ("diffusion.parameterization=score", "diffusion.parameterization"), ("nokey", "nokey"),
     ("diffusion.n_timesteps=1", "diffusion.n_timesteps")],
)
def test_bad_input_is_one_line_naming_the_key(override, fragment):
    with pytest.raises(ConfigError) as info:
        load_config([override])
    message = str(info.value)
    assert message.startswith(fragment)
    assert "\n" not in message


def test_round_trip_through_plain_dict():
    cfg = load_config(["maze=medium", "seed=3"])
    again = to_run_config(config_to_dict(cfg))
    assert again == cfg


def test_cli_reports_config_error_before_work():
    proc = subprocess.run([sys.executable, "-m", "vdiff.cli", "train", "train.lrr=1"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "train.lrr" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_schema_names_match_the_diffusion_registry():
    from vdiff.config.schema import TIMESTEP_WEIGHTINGS
    from vdiff.diffusion import TIMESTEP_WEIGHTINGS as registry

    assert set(TIMESTEP_WEIGHTINGS) == set(registry)


def test_unset_later_settings_stay_out_of_a_configs_plain_form():
    """A setting added after results were recorded (schema.OMITTED_WHEN_UNSET) is left out of
    config_to_dict while unset, so older configs hash the same; once set it is kept, and the
    YAML loads back either way."""
    from omegaconf import OmegaConf

    from vdiff.config import config_to_yaml

    plain = config_to_dict(load_config([]))
    assert "arrival_fractions" not in plain["eval"]["planner"]
    assert "keep_previous" in plain["eval"]["planner"]  # the others stay, unset or not
    cfg = load_config(["eval.planner.arrival_fractions=[1.0,0.5]"])
    assert config_to_dict(cfg)["eval"]["planner"]["arrival_fractions"] == [1.0, 0.5]
    back = OmegaConf.create(config_to_yaml(cfg))
    assert list(back.eval.planner.arrival_fractions) == [1.0, 0.5]
