"""The evaluation runner: same episodes for every policy, returns as the env counts them."""

import numpy as np
import pytest

from vdiff.envs import make_env
from vdiff.envs.policies import ExpertPolicy, RandomPolicy
from vdiff.evaluation.runner import episode_seeds, evaluate


class ConstantPolicy:
    """Pushes with a fixed action; records what the runner hands it."""

    def __init__(self, action):
        self.action = np.asarray(action, float)
        self.resets, self.bound = [], []

    def bind_envs(self, envs):
        self.bound.append(len(envs))

    def reset(self, obs, goal, mask=None):
        self.resets.append((obs.copy(), goal.copy()))

    def act(self, obs):
        return np.tile(self.action, (len(obs), 1))


def test_episodes_depend_only_on_seed_and_index():
    a = evaluate(RandomPolicy(0), "umaze", episodes=7, seed=3, progress=False)
    b = evaluate(ExpertPolicy("umaze"), "umaze", episodes=7, seed=3, num_envs=3, progress=False)
    np.testing.assert_array_equal(a.starts, b.starts)
    np.testing.assert_array_equal(a.goals, b.goals)
    c = evaluate(RandomPolicy(0), "umaze", episodes=4, seed=3, progress=False)
    np.testing.assert_array_equal(c.starts, a.starts[:4])  # a prefix of the same episodes
    assert episode_seeds(3, 4) == episode_seeds(3, 7)[:4]
    assert episode_seeds(3, 4) != episode_seeds(4, 4)


def test_returns_match_gymnasium_env_and_rounds():
    policy = ConstantPolicy([0.3, -0.2])
    result = evaluate(
        policy, "umaze", episodes=5, seed=1, num_envs=2, progress=False, record_paths=True
    )
    assert policy.bound == [2, 2, 1] and [len(o) for o, _ in policy.resets] == [2, 2, 1]
    seeds = episode_seeds(1, 5)
    for k in (0, 4):
        env = make_env("umaze")
        obs, _ = env.reset(seed=seeds[k])
        np.testing.assert_array_equal(obs, result.starts[k])
        total, path, done = 0.0, [obs[:2]], False
        while not done:
            obs, r, term, trunc, _ = env.step(policy.action)
            total, done = total + r, term or trunc
            path.append(obs[:2])
        assert total == result.returns[k]
        np.testing.assert_array_equal(np.array(path), result.paths[k])
    assert result.paths.shape == (5, 301, 2)
    d = result.to_dict()
    assert d["episodes"] == 5 and len(d["returns"]) == 5 and "paths" not in d


def test_success_and_summary_for_the_expert():
    result = evaluate(ExpertPolicy("umaze"), "umaze", episodes=6, seed=0, progress=False)
    assert result.success.all() and result.final_success.all()
    assert result.summary["success_rate"] == 1.0
    assert result.summary["score_mean"] > 1.0  # the honest expert beats D4RL's ref_max
    assert result.paths is None


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="episodes"):
        evaluate(RandomPolicy(0), "umaze", episodes=0, progress=False)
    with pytest.raises(ValueError, match="shape"):
        evaluate(ConstantPolicy([0.0, 0.0, 0.0]), "umaze", episodes=2, progress=False)
    with pytest.raises(ValueError, match="task"):
        evaluate(RandomPolicy(0), "umaze", episodes=2, task="none", progress=False)
