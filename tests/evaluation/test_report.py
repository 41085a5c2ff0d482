"""The one evaluation path with MPPI + replanning: config -> policy -> JSON, `vdiff eval`
flags and `vdiff plan`, on a tiny untrained system saved as a checkpoint (no training)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from vdiff.cli import main
from vdiff.config import ConfigError, config_to_dict, load_config
from vdiff.config.planner import PlannerConfig, ReplanConfig, ScorerConfig
from vdiff.config.schema import EvalConfig
from vdiff.data.normalizers import LimitsNormalizer
from vdiff.evaluation.report import evaluate_checkpoint, evaluate_planner
from vdiff.planning import ScoreContext
from vdiff.planning.build import build_policy
from vdiff.planning.bundle import PlannerBundle

SMOKE = ["budget=smoke", "diffusion.n_timesteps=4", "maze.horizon=16"]
ROOT = Path(__file__).resolve().parents[2]


def tiny_system(*overrides: str) -> PlannerBundle:
    torch.manual_seed(0)
    cfg = load_config([*SMOKE, *overrides])
    lo = np.array([-1.0, -1.0, 0.4, 0.5, -5.0, -5.0])
    normalizer = LimitsNormalizer(6).fit(np.stack([lo, -lo + np.array([0, 0, 3.6, 3.7, 0, 0])]))
    return PlannerBundle(config_to_dict(cfg), 2, 4, normalizer).eval()


def save_checkpoint(system: PlannerBundle, path):
    torch.save({"state_dict": system.state_dict(), "global_step": 0,
                "vdiff": {"config": config_to_dict(system.cfg), "action_dim": 2, "obs_dim": 4,
                          "normalizer": "limits", "commit": "test"}}, path)
    return path


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return save_checkpoint(tiny_system(), tmp_path_factory.mktemp("ckpt") / "tiny.ckpt")


def mppi_cfg(scorer: str = "sim", every: int = 100, combine: str = "select",
             **scorer_settings) -> EvalConfig:
    planner = PlannerConfig(name="mppi", k=3, combine=combine,
                            scorer=ScorerConfig(kind=scorer, **scorer_settings),
                            replan=ReplanConfig(kind="receding", every=every, warm_start=0.5))
    return EvalConfig(planner=planner)


def test_config_builds_the_policy_and_json_says_privileged():
    system = tiny_system()
    policy = build_policy(system, mppi_cfg())
    assert policy.mppi.k == 3 and policy.replanning.every == 100 and policy.warm_start.fraction == 0.5
    report = evaluate_planner(system, episodes=2, eval_cfg=mppi_cfg(), progress=False,
                             keep_paths=True)
    data = report.to_json()
    assert data["privileged"] is True and data["planner_settings"]["scorer"]["kind"] == "sim"
    assert data["decisions_per_second"] > 0 and data["plan_stats"]["sample_calls"] == 3  # t=0,100,200
    assert report.plans.shape == (2, 3, 16, 6) and report.plan_steps == [0, 100, 200]
    assert report.figure("t") is not None
    no_sim = evaluate_planner(system, episodes=2, eval_cfg=mppi_cfg(scorer="plan"), progress=False)
    assert no_sim.to_json()["privileged"] is False
    with pytest.raises(ConfigError, match="eval.planner.combine"):
        build_policy(system, mppi_cfg(combine="median"))


def test_evaluation_repeats_with_its_seed_and_runs_episodes_one_at_a_time(checkpoint):
    run = [evaluate_checkpoint(checkpoint, episodes=2, seed=seed, progress=False, keep_paths=True,
                               eval_cfg=mppi_cfg(scorer="plan")) for seed in (0, 0, 1)]
    a, b, c = run
    assert a.returns == b.returns and a.meta["checkpoint_step"] == 0
    # the same seed: the same episodes, plans and paths, bit for bit; another seed: others
    np.testing.assert_array_equal(a.goals, b.goals)
    np.testing.assert_array_equal(a.plans, b.plans)
    np.testing.assert_array_equal(a.paths, b.paths)
    assert not np.array_equal(a.paths[:, 0], c.paths[:, 0])  # other starts
    assert not np.array_equal(a.plans, c.plans)
    one = evaluate_checkpoint(checkpoint, episodes=2, progress=False, num_envs=1, keep_paths=True,
                              eval_cfg=EvalConfig())
    assert one.meta["num_envs"] == 1 and one.plans is None and one.paths.shape[0] == 2


def test_cli_eval_flags_json_and_video(checkpoint, tmp_path, capsys):
    gif = tmp_path / "ep.gif"
    rc = main(["eval", str(checkpoint), "planner=mppi", "eval.planner.k=2", "eval.planner.scorer.kind=plan",
               "eval.planner.combine=select", "eval.planner.replan.kind=receding",
               "eval.planner.replan.every=150", "--episodes", "2", "--json", "--video", str(gif),
               "--video-episodes", "1", "--video-backend", "matplotlib"])
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    assert data["planner"] == "mppi" and data["planner_settings"]["k"] == 2
    assert data["planner_settings"]["replan"]["every"] == 150 and data["privileged"] is False
    assert data["knowledge"] == "dynamics+map"  # the plan scorer: walls and point-mass limits
    # the preset's
    assert data["planner_settings"]["goals"]["arrival_fractions"] == [1.0, 0.75, 0.5, 0.25]
    assert data["video"]["backend"] == "matplotlib" and gif.stat().st_size > 1000
    capsys.readouterr()
    for bad, says in ((["eval.planner.k=0"], "eval.planner.k"),
                      (["eval.planner.goals.arrival_fractions=[1,1.5]"], "eval.planner.goals.arrival_fractions"),
                      # a planner setting as a flag names the word that replaces it
                      (["--scorer", "sim"], "--scorer: the planner's settings are key=value words: "
                                            "eval.planner.scorer.kind=VALUE"),
                      (["--planner=mppi"], "planner=NAME"),
                      (["--no-keep-previous"], "eval.planner.replan.keep_previous=VALUE"),
                      (["--sampling-steps", "4"], "eval.sampling_steps=VALUE"),
                      # the evaluations during training's settings are refused, not ignored
                      (["eval.episodes=3"], "eval.episodes: a setting of the evaluations during "
                                            "training; vdiff eval runs episodes=N"),
                      (["eval.seed=2"], "vdiff eval takes seed=N  (-v"),
                      (["planner=nope"], "planner: unknown option 'nope', choose from"),
                      # a preset's released dynamics model of the model's budget and maze
                      (["planner=vdiff"], "eval.planner.scorer.dynamics: vdiff plans with the released "
                                          "dynamics model of budget smoke, maze umaze: no "
                                          "releases/smoke/umaze/dynamics/seed0.safetensors")):
        assert main(["eval", str(checkpoint), "--episodes", "1", *bad]) == 2, bad
        err = capsys.readouterr().err.strip()
        assert says in err and len(err.splitlines()) == 1, (bad, err)
    # several checkpoints (training seeds): one summary, the SE between seeds
    assert main(["eval", str(checkpoint), str(checkpoint), "--episodes", "2", "--json"]) == 0
    pooled = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert pooled["seeds"] == 2 and len(pooled["per_seed"]) == 2 and pooled["score_se"] == 0


def test_cli_eval_takes_key_value_overrides_after_the_options(checkpoint, capsys):
    # the mppi preset's own U-Maze steps (8) would win over eval.sampling_steps: left out
    rc = main(["eval", str(checkpoint), "--episodes", "2", "--json", "planner=mppi",
               "eval.planner.k=3", "eval.planner.scorer.kind=plan", "eval.sampling_steps=2",
               "eval.planner.sampling_steps=null", "eval.planner.temperature=0.5",
               "episodes=2"])  # an option as a word too
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    assert data["planner"] == "mppi" and data["planner_settings"]["k"] == 3
    assert data["planner_settings"]["temperature"] == 0.5 and data["sampling_steps"] == 2
    assert data["episodes"] == 2
    assert data["knowledge"] == "dynamics+map"
    capsys.readouterr()
    assert main(["eval", str(checkpoint), "train.lr=1", "--episodes", "1"]) == 2  # the model's
    err = capsys.readouterr().err
    assert "train.lr: vdiff eval takes planner=NAME and eval.* overrides only" in err
    assert len(err.strip().splitlines()) == 1


def test_cli_eval_runs_the_vdiff_planner_by_name_on_its_models_maze(tmp_path, capsys,
                                                                     monkeypatch):
    """planner=vdiff on a cpu-budget U-Maze model: U-Maze's entry, and the committed dynamics
    model of that budget and maze."""
    monkeypatch.chdir(ROOT)
    ckpt = save_checkpoint(tiny_system("budget=cpu"), tmp_path / "cpu.ckpt")
    assert main(["eval", str(ckpt), "planner=vdiff", "--episodes", "1", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["planner"] == "vdiff" and data["knowledge"] == "none"
    settings = data["planner_settings"]
    assert settings["scorer"]["dynamics"] == "releases/cpu/umaze/dynamics/seed0.safetensors"
    assert settings["scorer"]["tie_break"] == "closest"
    assert "cold_stall" not in settings["replan"]  # U-Maze's


def test_cli_plan_draws_candidates(checkpoint, tmp_path, capsys):
    out = tmp_path / "plan.png"
    rc = main(["plan", str(checkpoint), "--start", "3,1", "--goal", "1,1", "--out", str(out),
               "eval.planner.k=4", "eval.planner.scorer.kind=sim"])
    assert rc == 0 and out.stat().st_size > 1000
    data = json.loads(capsys.readouterr().out)
    assert len(data["weights"]) == 4 and data["privileged"] is True
    assert data["knowledge"] == "simulator"
    assert abs(sum(data["weights"]) - 1) < 1e-3
    # the weights are the scores' softmax at the preset's temperature (1), not any weights
    temperature = load_config([]).eval.planner.temperature
    scores = np.asarray(data["scores"]) / temperature
    softmax = np.exp(scores - scores.max()) / np.exp(scores - scores.max()).sum()
    np.testing.assert_allclose(data["weights"], softmax, atol=1e-4)
    # the default planner, as vdiff eval's: the one plan open loop follows
    assert main(["plan", str(checkpoint), "--start", "3,1", "--goal", "1,1", "--out", str(out)]) == 0
    assert json.loads(capsys.readouterr().out)["weights"] == [1.0]


def test_compare_grid_caches_each_result_and_renders_a_table(checkpoint, tmp_path):
    from vdiff.cli import main
    from vdiff.compare import load_grid

    def compare(argv):
        return main(["compare", *argv])

    rows = load_grid("planners")
    assert rows[0].planner.k == 1 and rows[1].planner.scorer.kind == "sim"  # open loop, the paper
    assert len({r.key for r in rows}) == len(rows)  # one result file per setting
    argv = [str(checkpoint), "--episodes", "2", "--rows", "0,6", "--out", str(tmp_path),
            "--no-progress"]
    assert compare(argv) == 0
    files = sorted((tmp_path / "planners").glob("*.json"))
    assert len(files) == 2
    stamp = [f.stat().st_mtime_ns for f in files]
    assert compare(argv) == 0  # served from disk: nothing re-measured
    assert [f.stat().st_mtime_ns for f in files] == stamp
    table = (tmp_path / "planners.md").read_text()
    assert "| open loop (Diffuser; knows none) | " in table and table.count("not run") == len(rows) - 2
    data = json.loads(files[0].read_text())
    assert data["episodes"] == 2 and len(data["returns"]) == 2 and "label" in data
    assert compare([str(checkpoint), "--rows", "99", "--out", str(tmp_path)]) == 2
    # results are keyed by training seed: another model's seed 0 must not be served as this
    # one's (nor pooled with it), alone or beside this model's checkpoint
    other = save_checkpoint(tiny_system("param=eps"), tmp_path / "eps.ckpt")
    for ckpts in ([other], [checkpoint, other]):
        assert compare([*map(str, ckpts), "--episodes", "2", "--rows", "0",
                        "--out", str(tmp_path)]) == 2
    assert [f.stat().st_mtime_ns for f in files] == stamp and len(list(files[0].parent.glob("*.json"))) == 2


def test_paper_preset_weights_are_exp_of_normalized_returns_over_4_and_it_follows_their_mean():
    """planner=paper as the seed paper's code: 16 candidates, simulator rollouts of H - 1
    steps from the current row, D4RL-normalized returns, weights exp(score / 4) normalized,
    the followed plan their weighted mean. The weights are computed here by hand."""
    system = tiny_system()
    paper = load_config(["planner=paper"]).eval
    policy = build_policy(system, paper)
    assert (policy.mppi.k, policy.mppi.combine, policy.mppi.temperature) == (16, "mean", 4.0)
    assert policy.replanning.name == "anchored" and policy.replanning.every == 16 // 4
    sim = policy.mppi.scorer.scorer  # inside the D4RL normalization
    assert (sim.knowledge, sim.rollout_steps, sim.from_start) == ("simulator", 15, False)
    assert policy.knowledge == "simulator" and policy.privileged
    seed = build_policy(system, replace(paper, planner=replace(paper.planner, scorer=replace(
        paper.planner.scorer, rollout_from="start"))))
    assert seed.mppi.scorer.scorer.from_start

    returns = np.linspace(0.0, 150.0, 16)[None]  # [N = 1, K = 16] reward steps

    def fixed(states, ctx):
        return returns

    fixed.reads = frozenset({"simulator"})
    policy.mppi.scorer.scorer = fixed
    candidates = np.random.default_rng(0).normal(size=(1, 16, 16, 6))
    ctx = ScoreContext(np.zeros((1, 4)), np.ones((1, 2)), np.zeros(1, int))
    decision = policy.mppi.choose(candidates, ctx, action_dim=2)
    score = (returns[0] - 23.85) / (161.86 - 23.85)  # D4RL's U-Maze references
    w = np.exp(score / 4.0)
    w /= w.sum()
    np.testing.assert_allclose(decision.scores[0], score, atol=1e-12)
    np.testing.assert_allclose(decision.weights[0], w, atol=1e-12)
    assert decision.weights[0].max() / decision.weights[0].min() == pytest.approx(
        np.exp(150.0 / (161.86 - 23.85) / 4.0))  # 1.31: close to the plain mean
    expected = sum(w[j] * candidates[0, j] for j in range(16))
    np.testing.assert_allclose(decision.plans[0], expected, atol=1e-12)
    assert decision.chosen.tolist() == [-1]


def test_results_say_what_the_planner_knows():
    system = tiny_system()
    expect = {"sim": "simulator", "model": "dynamics+map", "plan": "dynamics+map"}
    for scorer, knowledge in expect.items():
        report = evaluate_planner(system, episodes=1, progress=False,
                                 eval_cfg=mppi_cfg(scorer=scorer, every=150))
        assert report.knowledge == report.to_json()["knowledge"] == knowledge
        assert report.to_json()["privileged"] is (knowledge == "simulator")
        # what its parts read, item by item: the scorer's beside the policy's own
        reads = report.to_json()["reads"]
        assert {"dataset", "goal", "task: episode length", "task: goal radius"} <= set(reads)
        assert ("simulator" in reads) is (scorer == "sim") and reads == sorted(reads)
    open_loop = evaluate_planner(system, episodes=1, progress=False, eval_cfg=EvalConfig())
    assert open_loop.to_json()["knowledge"] == "none" and not open_loop.privileged
    assert open_loop.to_json()["reads"] == ["dataset", "goal", "task: action bound"]
    # the normalized scale keeps what the scorer knows
    model = build_policy(system, mppi_cfg(scorer="model", score="normalized"))
    assert model.knowledge == "dynamics+map"
