"""The one evaluation path with MPPI + replanning: config -> policy -> JSON, `vdiff eval`
flags and `vdiff plan`, on a tiny untrained system saved as a checkpoint (no training)."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from vdiff.cli import main
from vdiff.config import ConfigError, config_to_dict, load_config
from vdiff.config.schema import EvalConfig, PlannerConfig
from vdiff.data.normalizers import LimitsNormalizer
from vdiff.training.evaluate import build_policy, evaluate_checkpoint, evaluate_system
from vdiff.training.system import DiffuserSystem

SMOKE = ["budget=smoke", "diffusion.n_timesteps=4", "maze.horizon=16"]


def tiny_system(*overrides: str) -> DiffuserSystem:
    torch.manual_seed(0)
    cfg = load_config([*SMOKE, *overrides])
    lo = np.array([-1.0, -1.0, 0.4, 0.5, -5.0, -5.0])
    normalizer = LimitsNormalizer(6).fit(np.stack([lo, -lo + np.array([0, 0, 3.6, 3.7, 0, 0])]))
    return DiffuserSystem.from_run_config(cfg, 2, 4, normalizer).eval()


def save_checkpoint(system: DiffuserSystem, path):
    torch.save({"state_dict": system.state_dict(), "global_step": 0,
                "vdiff": {"config": config_to_dict(system.cfg), "action_dim": 2, "obs_dim": 4,
                          "normalizer": "limits", "commit": "test"}}, path)
    return path


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return save_checkpoint(tiny_system(), tmp_path_factory.mktemp("ckpt") / "tiny.ckpt")


def mppi_cfg(**kw) -> EvalConfig:
    planner = PlannerConfig(name="mppi", k=3, scorer="sim", combine="select", replan="receding",
                            replan_every=100, warm_start=0.5)
    return EvalConfig(planner=replace(planner, **kw))


def test_config_builds_the_policy_and_json_says_privileged():
    system = tiny_system()
    policy = build_policy(system, mppi_cfg())
    assert policy.mppi.k == 3 and policy.replanning.every == 100 and policy.warm_start.fraction == 0.5
    report = evaluate_system(system, episodes=2, eval_cfg=mppi_cfg(), progress=False,
                             keep_paths=True)
    data = report.to_json()
    assert data["privileged"] is True and data["planner_settings"]["scorer"] == "sim"
    assert data["decisions_per_second"] > 0 and data["plan_stats"]["sample_calls"] == 3  # t=0,100,200
    assert report.plans.shape == (2, 3, 16, 6) and report.plan_steps == [0, 100, 200]
    assert report.figure("t") is not None
    no_sim = evaluate_system(system, episodes=2, eval_cfg=mppi_cfg(scorer="plan"), progress=False)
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
    rc = main(["eval", str(checkpoint), "--planner", "mppi", "--k", "2", "--scorer", "plan",
               "--combine", "select", "--replan", "receding", "--replan-every", "150",
               "--episodes", "2", "--json", "--video", str(gif), "--video-episodes", "1",
               "--video-backend", "matplotlib"])
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    assert data["planner"] == "mppi" and data["planner_settings"]["k"] == 2
    assert data["planner_settings"]["replan_every"] == 150 and data["privileged"] is False
    assert data["planner_settings"]["arrival_fractions"] == [1.0, 0.75, 0.5, 0.25]  # the preset's
    assert data["video"]["backend"] == "matplotlib" and gif.stat().st_size > 1000
    assert main(["eval", str(checkpoint), "--k", "0", "--episodes", "1"]) == 2  # one-line error
    assert main(["eval", str(checkpoint), "--arrival-fractions", "1,1.5", "--episodes", "1"]) == 2
    # several checkpoints (training seeds): one summary, the SE between seeds
    assert main(["eval", str(checkpoint), str(checkpoint), "--episodes", "2", "--json"]) == 0
    pooled = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert pooled["seeds"] == 2 and len(pooled["per_seed"]) == 2 and pooled["score_se"] == 0


def test_cli_plan_draws_candidates(checkpoint, tmp_path, capsys):
    out = tmp_path / "plan.png"
    rc = main(["plan", str(checkpoint), "--start", "3,1", "--goal", "1,1", "--out", str(out),
               "--k", "4", "--scorer", "sim"])
    assert rc == 0 and out.stat().st_size > 1000
    data = json.loads(capsys.readouterr().out)
    assert len(data["weights"]) == 4 and data["privileged"] is True
    assert abs(sum(data["weights"]) - 1) < 1e-3
    # the weights are the scores' softmax at the preset's temperature (1), not any weights
    temperature = load_config([]).eval.planner.temperature
    scores = np.asarray(data["scores"]) / temperature
    softmax = np.exp(scores - scores.max()) / np.exp(scores - scores.max()).sum()
    np.testing.assert_allclose(data["weights"], softmax, atol=1e-4)


def test_compare_grid_caches_each_result_and_renders_a_table(checkpoint, tmp_path):
    from vdiff.evaluation.compare import load_grid
    from vdiff.evaluation.compare import main as compare

    rows = load_grid("planners")
    assert rows[0].planner.k == 1 and rows[1].planner.scorer == "sim"  # open loop, the paper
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
    assert "| open loop (Diffuser) | " in table and table.count("not run") == len(rows) - 2
    data = json.loads(files[0].read_text())
    assert data["episodes"] == 2 and len(data["returns"]) == 2 and "label" in data
    with pytest.raises(SystemExit):
        compare([str(checkpoint), "--rows", "99", "--out", str(tmp_path)])
    # results are keyed by training seed: another model's seed 0 must not be served as this
    # one's (nor pooled with it), alone or beside this model's checkpoint
    other = save_checkpoint(tiny_system("param=eps"), tmp_path / "eps.ckpt")
    for ckpts in ([other], [checkpoint, other]):
        with pytest.raises(SystemExit) as exit_:
            compare([*map(str, ckpts), "--episodes", "2", "--rows", "0", "--out", str(tmp_path)])
        assert exit_.value.code == 2
    assert [f.stat().st_mtime_ns for f in files] == stamp and len(list(files[0].parent.glob("*.json"))) == 2
