"""Baseline configs: every conf/baseline file and budget loads; bad values fail in one line."""

import pytest

from vdiff.baselines.config import (
    BASELINE_NAMES,
    baseline_config_to_dict,
    config_from_dict,
    load_baseline_config,
    training_identity,
)
from vdiff.config.loading import group_options
from vdiff.config.schema import ConfigError

BUDGET_NAMES = group_options("budget")  # the runs' budgets: every baseline has each


@pytest.mark.parametrize("name", BASELINE_NAMES)
@pytest.mark.parametrize("budget", BUDGET_NAMES)
def test_every_baseline_and_budget_loads(name, budget):
    cfg = load_baseline_config(name, "maze2d-medium-v1", [f"budget={budget}"])
    assert (cfg.name, cfg.maze, cfg.budget) == (name, "medium", budget)
    assert cfg.run_name == f"medium/{name}-{budget}/seed0"
    assert cfg.privileged == (name == "mppi")
    assert config_from_dict(baseline_config_to_dict(cfg)) == cfg


def test_every_baseline_has_exactly_the_runs_budgets():
    import yaml

    from vdiff.config.loading import conf_dir

    for name in BASELINE_NAMES:
        table = yaml.safe_load((conf_dir() / "baseline" / f"{name}.yaml").read_text())["budgets"]
        assert sorted(table) == sorted(BUDGET_NAMES), name


def test_paper_hyperparameters_and_budgets():
    iql = load_baseline_config("iql", "umaze")
    assert (iql.budget, iql.iql.expectile, iql.iql.weight_temp, iql.train.batch_size) == ("cpu", 0.7, 3.0, 256)
    cql = load_baseline_config("cql", "umaze", ["budget=paper"])
    assert cql.cql.conservative_weight == 5.0 and cql.cql.hidden == [256, 256, 256]
    assert cql.train.steps == 1_000_000
    assert load_baseline_config("iql", "umaze", ["budget=smoke"]).train.steps < 1000


def test_overrides_tag_and_identity():
    cfg = load_baseline_config("mppi", "umaze", ["mppi.cost=dense", "seed=2", "mppi.samples=8"])
    assert cfg.run_name == "umaze/mppi-dense-cpu/seed2" and cfg.mppi.samples == 8
    a = load_baseline_config("iql", "umaze", ["eval.episodes=7"])
    b = load_baseline_config("iql", "umaze", ["train.steps=7"])
    assert training_identity(a) == training_identity(load_baseline_config("iql", "umaze"))
    assert training_identity(b) != training_identity(a)


@pytest.mark.parametrize("args, key", [
    (["iql", "umaze", ["iql.expectle=0.5"]], "expectle"),
    (["iql", "umaze", ["iql.expectile=1.5"]], "iql.expectile"),
    (["cql", "umaze", ["eval.task=multi"]], "eval.task"),
    (["iql", "umaze", ["eval.task=multi"]], "eval.task"),
    (["cql", "umaze", ["iql.expectile=0.8"]], "iql"),  # another baseline's section
    (["mppi", "umaze", ["cql.hidden=[8]"]], "cql"),
    (["mppi", "umaze", ["mppi.cost=banana"]], "mppi.cost"),
    (["iql", "umaze", ["budget=huge"]], "budget"),
    (["iql", "nowhere", []], "maze"),
    (["iql", "umaze", ["maze=large"]], "maze"),
])
def test_bad_values_fail_in_one_line_naming_the_key(args, key):
    with pytest.raises(ConfigError) as err:
        load_baseline_config(*args)
    assert key in str(err.value) and "\n" not in str(err.value)


def test_mppi_cpu_budget_gives_every_maze_the_same_simulator_steps():
    """A budget's per_maze entry: Medium / Large episodes are longer, so fewer samples keep
    the 100-episode evaluation at U-Maze's simulator steps (and within one 75-minute run)."""
    from vdiff.envs.maps import get_maze

    def steps(maze, overrides=()):
        m = load_baseline_config("mppi", maze, ["budget=cpu", *overrides]).mppi
        return get_maze(maze).max_episode_steps * m.samples * m.horizon

    assert [load_baseline_config("mppi", m).mppi.samples for m in ("umaze", "medium", "large")] \
        == [32, 16, 12]
    assert steps("medium") == steps("large") == steps("umaze") == 300 * 32 * 256
    # the command line still wins over the budget's per-maze value
    assert load_baseline_config("mppi", "medium", ["mppi.samples=32"]).mppi.samples == 32


def test_mppi_accepts_multi_task():
    assert load_baseline_config("mppi", "large", ["eval.task=multi"]).eval.task == "multi"


def test_the_gpu_budget_is_the_cpu_budget_on_the_gpu():
    """A budget option may extend another: gpu is cpu with the device, threads and a cap."""
    from vdiff.baselines.config import baseline_config_to_dict, load_baseline_config
    from vdiff.config import differences

    cpu = baseline_config_to_dict(load_baseline_config("iql", "umaze", ["budget=cpu"]))
    gpu = baseline_config_to_dict(load_baseline_config("iql", "umaze", ["budget=gpu"]))
    changed = {key for key, _, _ in differences(cpu, gpu)}
    assert changed == {"budget", "train.device", "train.max_minutes"}
    assert gpu["train"]["device"] == "cuda:0" and gpu["train"]["steps"] == cpu["train"]["steps"]


def test_an_option_extending_a_missing_one_is_one_line():
    from omegaconf import OmegaConf

    from vdiff.baselines.config import IQLConfig
    from vdiff.config import ConfigError
    from vdiff.config.loading import compose_layers

    table = {"cpu": {"train": {"steps": 7}}, "gpu": {"extends": "tpu"}}
    with pytest.raises(ConfigError, match=r"budget.gpu.extends: no option 'tpu'"):
        compose_layers(IQLConfig, OmegaConf.create({}), {"budget": table}, ["budget=gpu"],
                       maze_key="maze")
    ok = compose_layers(IQLConfig, OmegaConf.create({}), {"budget": table}, ["budget=cpu"],
                        record=("budget",), maze_key="maze")
    assert ok.train.steps == 7 and ok.budget == "cpu"
