"""The real conf/ files compose into valid configs; bad input fails in one line naming the key."""

import subprocess
import sys

import pytest

from vdiff.config import ConfigError, config_to_dict, load_config, to_run_config
from vdiff.config.loading import GROUPS, conf_dir, group_options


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
    cfg = load_config([f"variant={variant}", f"maze={maze}", "budget=paper"])
    assert cfg.diffusion.n_timesteps == steps
    assert cfg.maze.horizon == horizon
    assert cfg.diffusion.parameterization == param


def test_param_group_overrides_variant_and_value_overrides_interpolation():
    cfg = load_config(["variant=diffuser", "param=v", "diffusion.n_timesteps=16", "diffusion.eta=0.5"])
    assert cfg.diffusion.parameterization == "v"
    assert cfg.diffusion.n_timesteps == 16
    assert cfg.diffusion.eta == 0.5
    assert "/diffuser-v-T16-H128-cpu-" in cfg.run_name and cfg.run_name.endswith("/seed0")


def _chosen(cfg, group):
    """The name a config records for its choice in `group`."""
    return {"variant": cfg.variant.name, "maze": cfg.maze.name, "param": cfg.param,
            "budget": cfg.budget.name, "planner": cfg.eval.planner.name}[group]


def test_every_group_option_composes():
    """Every conf/ option composes, and the config records it (its file was merged)."""
    seen = {}
    for group in GROUPS:
        for option in group_options(group):
            cfg = load_config([f"{group}={option}"])
            assert _chosen(cfg, group) == option
            seen.setdefault(group, []).append(option)
    assert seen == {
        "variant": ["arrive", "diffuser", "vd"], "maze": ["large", "medium", "umaze"],
        "param": ["eps", "v", "x0"], "budget": ["cpu", "gpu", "paper", "smoke"],
        "planner": ["learned", "mppi", "open_loop", "paper", "vdiff"],
    }
    for option in group_options("param"):  # param=... sets the network output
        assert load_config([f"param={option}"]).diffusion.parameterization == option
    horizons = {"umaze": 128, "medium": 256, "large": 384}  # Diffuser's; `cpu` halves Medium's
    for option in group_options("maze"):  # and Large's (its per_maze table)
        assert load_config([f"maze={option}", "budget=paper"]).maze.horizon == horizons[option]
        assert load_config([f"maze={option}", "budget=cpu"]).maze.horizon == \
            {"umaze": 128, "medium": 128, "large": 192}[option]


@pytest.mark.parametrize("maze,steps,horizon", [("umaze", 64, 128), ("medium", 256, 256),
                                                ("large", 256, 384)])
def test_paper_budget_is_diffusers_training_recipe(maze, steps, horizon):
    """budget=paper with variant=diffuser is Diffuser's maze2d setup: U-Net dim 32 with
    dim_mults (1, 4, 8), batch 32 with gradients accumulated over 2 batches a step, lr 2e-4
    constant (no warm-up, decay or clipping), EMA 0.995 updated every 10 steps from step
    2000, 2M steps; x0, l2, T 64 / 256 / 256, H 128 / 256 / 384. Nothing of the default cpu
    budget leaks in."""
    cfg = load_config(["variant=diffuser", f"maze={maze}", "budget=paper"])
    m, t, d = cfg.model, cfg.train, cfg.diffusion
    assert cfg.budget.name == "paper"
    assert (m.dim, list(m.dim_mults)) == (32, [1, 4, 8])
    assert (t.batch_size, t.accumulate_grad_batches, t.lr, t.weight_decay) == (32, 2, 2e-4, 0.0)
    assert (t.warmup_steps, t.lr_schedule, t.grad_clip, t.max_minutes) == (0, "constant", None, None)
    assert t.max_steps == 2_000_000
    assert (t.ema_decay, t.ema_every, t.ema_start) == (0.995, 10, 2000)
    assert (t.ckpt_every, t.val_every) == (10_000, 20_000)
    assert (cfg.eval.episodes, cfg.eval.final_episodes) == (50, 100)
    assert (d.parameterization, d.n_timesteps, cfg.maze.horizon) == ("x0", steps, horizon)
    assert (d.loss_type, d.eta, d.action_weight, d.discount) == ("l2", 0.0, 1.0, 1.0)
    assert (d.clip_denoised, d.vlb_term, d.timestep_weighting) == (True, False, "none")
    assert cfg.run_name.startswith(f"{maze}/diffuser-x0-T{steps}-H{horizon}-paper-")
    # the vd variant on the same budget: v with half the steps, the same recipe
    vd = load_config(["variant=vd", f"maze={maze}", "budget=paper"])
    assert (vd.diffusion.parameterization, vd.diffusion.n_timesteps) == ("v", steps // 2)
    assert vd.train == t and vd.model == m


@pytest.mark.parametrize(
    "override,fragment",
    [("train.lrr=1", "train.lrr"), ("train.lr=-1", "train.lr"), ("diffusion.eta=1.5", "diffusion.eta"),
     ("maze=nowhere", "maze"), ("train.batch_size=abc", "train.batch_size"),
     ("maze.horizon=30", "maze.horizon"), ("eval.sampling_steps=1000", "eval.sampling_steps"),
     ("diffusion.parameterization=score", "diffusion.parameterization"), ("nokey", "nokey"),
     ("diffusion.n_timesteps=1", "diffusion.n_timesteps"),
     ("train.accumulate_grad_batches=0", "train.accumulate_grad_batches"),
     ("data.arrival=stay", "data.arrival"), ("data.arrival=hold", "data.arrival")],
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


def test_schema_names_match_the_environment_and_the_command_line():
    """The schema's names are the ones the env accepts, and the CLI offers them as choices."""
    from vdiff.cli import build_parser
    from vdiff.config.schema import SAMPLERS, SCORERS, TASKS
    from vdiff.envs.maze2d import TASKS as env_tasks

    assert TASKS == env_tasks
    sub = next(a for a in build_parser()._actions if hasattr(a, "choices") and a.choices
               and "eval" in a.choices).choices["eval"]
    choices = {a.dest: tuple(a.choices) for a in sub._actions if a.choices}
    assert choices["task"] == TASKS
    # the planner's names are checked by the config, which lists the schema's choices
    for key, names in (("eval.planner.scorer.kind", SCORERS), ("eval.sampler", SAMPLERS)):
        with pytest.raises(ConfigError) as err:
            load_config([f"{key}=nope"])
        assert key in str(err.value) and all(n in str(err.value) for n in names)


def test_choices_are_enums_in_the_schema_and_plain_strings_in_a_config():
    """A choice's names are written once (vdiff.config.choices): the schema types the field
    with the enum, the help lists its names, a composed config and a dataclass built in
    Python are checked against it, and the values the code and the checkpoints get are plain
    strings (torch's weights-only loader reads no enum)."""
    from vdiff.cli.planner import planner_words
    from vdiff.config.choices import Contact, Parameterization, names
    from vdiff.config.planner import ScorerConfig
    from vdiff.config.schema import check_choices

    cfg = load_config(["diffusion.parameterization=x0", "eval.planner.scorer.contact=axis"])
    assert type(cfg.diffusion.parameterization) is str and cfg.diffusion.parameterization == "x0"
    assert type(cfg.eval.planner.scorer.contact) is str and type(cfg.maze.name) is str
    assert "eval.planner.scorer.contact {axis,smooth}" in planner_words()
    assert names(Parameterization) == ("eps", "x0", "v") and names(Contact) == ("axis", "smooth")
    with pytest.raises(ConfigError, match=r"^eval.planner.scorer.contact: must be one of \('axis', "
                                          r"'smooth'\), got 'wall'"):
        check_choices(ScorerConfig(contact="wall"), "eval.planner.scorer.")
    check_choices(ScorerConfig(contact="smooth"), "eval.planner.scorer.")  # names or members
    check_choices(ScorerConfig(contact=Contact.smooth), "eval.planner.scorer.")


def test_later_settings_at_their_neutral_values_stay_out_of_a_configs_plain_form():
    """A setting added after results were recorded (declared ``neutral`` on its field) is left out of
    config_to_dict while it has its neutral value, so older configs hash the same; set to
    anything else it is kept, and the YAML loads back either way."""
    from omegaconf import OmegaConf

    from vdiff.config import config_to_yaml

    plain = config_to_dict(load_config([]))
    assert "arrival_fractions" not in plain["eval"]["planner"]["goals"]
    assert "keep_previous" in plain["eval"]["planner"]["replan"]  # the others stay, unset or not
    cfg = load_config(["eval.planner.goals.arrival_fractions=[1.0,0.5]"])
    assert config_to_dict(cfg)["eval"]["planner"]["goals"]["arrival_fractions"] == [1.0, 0.5]
    back = OmegaConf.create(config_to_yaml(cfg))
    assert list(back.eval.planner.goals.arrival_fractions) == [1.0, 0.5]
    assert "accumulate_grad_batches" not in plain["train"]
    # the score scale and rollout settings: out of every config that leaves them alone (the
    # mppi preset of Table I's column), in the paper preset that sets them
    mppi = config_to_dict(load_config(["planner=mppi"]))["eval"]["planner"]["scorer"]
    paper = config_to_dict(load_config(["planner=paper"]))["eval"]["planner"]["scorer"]
    for key, value in (("score", "normalized"), ("rollout", "horizon")):
        assert key not in plain["eval"]["planner"]["scorer"] and key not in mppi
        assert paper[key] == value
    assert "rollout_from" not in paper  # the default, our correction
    paper = load_config(["budget=paper"])
    assert config_to_dict(paper)["train"]["accumulate_grad_batches"] == 2
    assert to_run_config(config_to_dict(paper)).train.accumulate_grad_batches == 2
    assert to_run_config(plain).train.accumulate_grad_batches == 1


def test_run_folder_follows_what_is_trained():
    base = ["maze=medium", "budget=cpu"]
    folder = {tuple(o): load_config(base + o).run_name.rsplit("/", 1)[0]
              for o in ([], ["maze.horizon=64"], ["train.lr=1e-4"], ["seed=3"],
                        ["diffusion.eta=0.5"], ["train.num_threads=1"], ["train.max_steps=7"])}
    # a setting that changes the weights gets its own folder, with its horizon in the name
    assert len({folder[()], folder[("maze.horizon=64",)], folder[("train.lr=1e-4",)]}) == 3
    assert "-H64-" in folder[("maze.horizon=64",)]
    # seeds are subfolders of one model's folder; threads do not change what is trained
    assert folder[("seed=3",)] == folder[("train.num_threads=1",)] == folder[()]
    # a longer run is the same run trained further: resume=true continues it
    assert folder[("train.max_steps=7",)] == folder[()]
    assert load_config(base + ["seed=3"]).run_name.endswith("/seed3")
    # eta only changes sampling (no VLB term): one model, one folder; with the VLB term eta
    # weighs the loss and names its own folder
    assert folder[("diffusion.eta=0.5",)] == folder[()]
    vlb = [load_config([*base, "diffusion.vlb_term=true", f"diffusion.eta={e}"]).run_name
           for e in (0, 0.5)]
    assert "-eta0.5-" in vlb[1] and vlb[0] != vlb[1]


def test_a_groups_per_maze_settings_apply_to_that_maze_only(tmp_path):
    import shutil

    from vdiff.config.loading import compose

    root = tmp_path / "conf"
    shutil.copytree(conf_dir(), root)
    (root / "budget" / "mine.yaml").write_text(
        "budget: {name: mine}\nper_maze:\n  medium: {train: {max_steps: 7}, maze: {horizon: 64}}\n")

    def steps(*overrides):
        cfg = to_run_config(compose(["budget=mine", *overrides], root))
        return cfg.train.max_steps, cfg.maze.horizon

    assert steps("maze=medium") == (7, 64)
    from vdiff.config.schema import MazeConfig, TrainConfig

    default = TrainConfig().max_steps  # "mine" sets no step count
    assert default != 7 and MazeConfig().horizon != 64
    assert steps("maze=umaze") == (default, 128) and steps("maze=large") == (default, 384)
    assert steps("maze=medium", "train.max_steps=9", "maze.horizon=32") == (9, 32)  # CLI wins


def test_a_budgets_per_variant_settings_apply_to_that_variant_and_maze_only(tmp_path):
    import shutil

    from vdiff.config.loading import compose

    root = tmp_path / "conf"
    shutil.copytree(conf_dir(), root)
    (root / "budget" / "mine.yaml").write_text(
        "budget: {name: mine}\nper_maze:\n  medium: {train: {max_steps: 7}, maze: {horizon: 64}}\n"
        "per_variant:\n  diffuser:\n    medium: {train: {max_steps: 3}, maze: {horizon: 96}}\n")

    def steps(*overrides):
        cfg = to_run_config(compose(["budget=mine", *overrides], root))
        return cfg.train.max_steps, cfg.maze.horizon

    assert steps("maze=medium", "variant=diffuser") == (3, 96)  # after the maze's entry
    assert steps("maze=medium", "variant=vd") == (7, 64)
    assert steps("maze=umaze", "variant=diffuser") == steps("maze=umaze", "variant=vd")
    assert steps("maze=medium", "variant=diffuser", "maze.horizon=32") == (3, 32)  # CLI wins


def test_the_cpu_diffuser_column_plans_at_diffusers_horizon_for_vds_training_time():
    for maze, horizon in (("medium", 256), ("large", 384)):
        vd, diffuser = (load_config([f"variant={v}", f"maze={maze}"]) for v in ("vd", "diffuser"))
        assert diffuser.maze.horizon == horizon == 2 * vd.maze.horizon
        # fewer steps at the longer horizon: a step costs 1.7-1.8x (docs/budgets.md)
        assert 0.5 < diffuser.train.max_steps / vd.train.max_steps < 0.65


def test_arrive_variant_pads_trips_and_keeps_vds_recipe():
    cfg = load_config(["variant=arrive"])
    vd = load_config([])
    assert (cfg.data.arrival, cfg.data.segmentation) == ("hold", "timeouts")
    assert (cfg.diffusion.parameterization, cfg.diffusion.n_timesteps) == ("v", vd.diffusion.n_timesteps)
    assert cfg.train == vd.train and cfg.model == vd.model
    # arrival=none is the neutral value: left out of the plain config, so no old hash moves
    assert "arrival" not in config_to_dict(vd)["data"]
    assert config_to_dict(cfg)["data"]["arrival"] == "hold"
