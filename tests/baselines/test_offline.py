"""CQL and IQL through d3rlpy: a few hundred steps give a policy of the right shape and
range; checkpoints are plain state dicts (weights_only) and a resumed run repeats an
uninterrupted one."""

import numpy as np
import pytest
import torch

from vdiff.baselines.config import load_baseline_config
from vdiff.baselines.offline import (
    build_mdp_dataset,
    load_checkpoint,
    load_offline_policy,
    relabelled_rewards,
    train_offline,
)
from vdiff.config.schema import ConfigError
from vdiff.data.io import load_dataset
from vdiff.evaluation.runner import evaluate

TINY = {
    "cql": ["cql.hidden=[16,16]", "cql.n_action_samples=2", "train.batch_size=32"],
    "iql": ["iql.hidden=[16,16]", "train.batch_size=32"],
}


def tiny_config(name, path, tmp_path, *extra):
    return load_baseline_config(name, "umaze", [
        "budget=smoke", f"data.path={path}", f"run_dir={tmp_path}", "train.progress=false",
        "eval.progress=false", *TINY[name], *extra])


def test_rewards_are_relabelled_for_the_fixed_goal(smoke_dataset, tmp_path):
    data = load_dataset(smoke_dataset("umaze"))
    goal = np.array([1.0, 1.0])
    r = relabelled_rewards(data["observations"], goal)
    np.testing.assert_array_equal(r, data["rewards"])  # our files store D4RL's relabelling
    cfg = tiny_config("iql", smoke_dataset("umaze"), tmp_path)
    ds = build_mdp_dataset(data, cfg)
    # One continuous stream: one episode, every transition kept but the last.
    assert len(ds.episodes) == 1 and ds.transition_count == len(r) - 1


def check_policy(checkpoint, steps):
    raw = torch.load(checkpoint, weights_only=True)  # data only, no pickled code
    assert raw["step"] == steps and "policy" in raw["states"]
    policy, _ = load_offline_policy(checkpoint)
    obs = np.random.default_rng(0).uniform([0.5, 0.5, -5, -5], [3.5, 3.5, 5, 5], size=(7, 4))
    actions = policy.act(obs)
    assert actions.shape == (7, 2) and actions.dtype == np.float64
    assert np.all(np.abs(actions) <= 1.0) and np.all(np.isfinite(actions))
    result = evaluate(policy, "umaze", episodes=2, seed=0, progress=False)
    assert result.returns.shape == (2,)


def test_cql_few_hundred_steps_give_a_valid_policy(smoke_dataset, tmp_path):
    cfg = tiny_config("cql", smoke_dataset("umaze"), tmp_path, "train.steps=200",
                      "train.ckpt_every=100")
    outcome = train_offline(cfg, tmp_path)
    assert outcome.finished and outcome.step == 200 and any((tmp_path / "tensorboard").iterdir())
    check_policy(outcome.checkpoint, 200)


def test_iql_valid_policy_and_resume_repeats_an_uninterrupted_run(smoke_dataset, tmp_path):
    path = smoke_dataset("umaze")
    steps = ["train.steps=300", "train.ckpt_every=100"]
    full = tiny_config("iql", path, tmp_path / "a", *steps)
    outcome = train_offline(full, tmp_path / "a")
    assert outcome.finished and any((tmp_path / "a/tensorboard").iterdir())
    check_policy(outcome.checkpoint, 300)
    assert train_offline(full, tmp_path / "a").trained_now == 0  # finished: not trained again
    # The same run, stopped by its time cap at its first checkpoint, then continued.
    part = tiny_config("iql", path, tmp_path / "b", *steps, "train.max_minutes=1e-6")
    first = train_offline(part, tmp_path / "b")
    assert first.step == 100 and not first.finished
    part.train.max_minutes = None
    second = train_offline(part, tmp_path / "b")
    assert second.finished and second.trained_now == 200
    a = load_checkpoint(tmp_path / "a/checkpoints/last.pt")["states"]
    b = load_checkpoint(tmp_path / "b/checkpoints/last.pt")["states"]
    for key in a["policy"]:
        torch.testing.assert_close(a["policy"][key], b["policy"][key], rtol=0, atol=0)


def test_a_checkpoint_of_other_settings_is_refused(smoke_dataset, tmp_path):
    path = smoke_dataset("umaze")
    train_offline(tiny_config("iql", path, tmp_path, "train.steps=20", "train.ckpt_every=10"), tmp_path)
    other = tiny_config("iql", path, tmp_path, "train.steps=20", "train.ckpt_every=10",
                        "iql.expectile=0.9")
    with pytest.raises(ConfigError, match="iql.expectile"):
        train_offline(other, tmp_path)


def test_a_non_finite_loss_stops_training(tmp_path):
    from vdiff.baselines.offline import _check_finite

    _check_finite({"q_loss": 0.1}, 3, tmp_path)
    with pytest.raises(ValueError, match="non-finite q_loss at step 3"):
        _check_finite({"q_loss": float("nan"), "v_loss": 0.0}, 3, tmp_path)
