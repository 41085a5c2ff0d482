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


class ReachThenLeavePolicy:
    """The expert to the goal; once an episode has been within 0.5 of it, the expert to the
    maze's far corner (3, 3), 2.8 away: successful, but not at the goal at the end."""

    AWAY = (3.0, 3.0)

    def __init__(self):
        self.to_goal, self.away = ExpertPolicy("umaze"), ExpertPolicy("umaze")

    def reset(self, obs, goal, mask=None):
        self.goal = np.asarray(goal, float)
        self.reached = np.zeros(len(obs), dtype=bool)
        self.to_goal.reset(obs, goal)
        self.away.reset(obs, np.tile(self.AWAY, (len(obs), 1)))

    def act(self, obs):
        self.reached |= np.hypot(*(obs[:, :2] - self.goal).T) <= 0.5
        return np.where(self.reached[:, None], self.away.act(obs), self.to_goal.act(obs))


def test_final_success_is_at_the_goal_on_the_last_step_not_ever():
    result = evaluate(ReachThenLeavePolicy(), "umaze", episodes=3, seed=0, progress=False,
                      record_paths=True)
    assert result.success.tolist() == [True] * 3
    assert result.final_success.tolist() == [False] * 3
    assert (result.returns > 0).all() and result.summary["success_rate"] == 1.0
    d = result.to_dict()
    assert d["final_success_rate"] == 0.0 and d["success_rate"] == 1.0
    # the recorded paths agree: some step within 0.5 of the goal, the last one far from it
    dist = np.hypot(*(result.paths - result.goals[:, None]).transpose(2, 0, 1))  # [E, T + 1]
    assert ((dist[:, 1:] <= 0.5).sum(axis=1) == result.returns).all()
    assert (dist[:, -1] > 2.0).all()
    # an expert that stays at the goal counts for both
    both = evaluate(ExpertPolicy("umaze"), "umaze", episodes=2, seed=0, progress=False)
    assert both.to_dict()["final_success_rate"] == 1.0


class HalfLeavePolicy(ReachThenLeavePolicy):
    """Episode 0 stays at the goal, every other episode leaves it."""

    def act(self, obs):
        self.reached |= np.hypot(*(obs[:, :2] - self.goal).T) <= 0.5
        leave = self.reached & (np.arange(len(obs)) > 0)
        return np.where(leave[:, None], self.away.act(obs), self.to_goal.act(obs))


def test_final_success_rate_counts_the_episodes_at_the_goal_at_the_end():
    result = evaluate(HalfLeavePolicy(), "umaze", episodes=2, seed=0, progress=False)
    assert result.success.tolist() == [True, True]
    assert result.final_success.tolist() == [True, False]
    assert result.to_dict()["final_success_rate"] == 0.5


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="episodes"):
        evaluate(RandomPolicy(0), "umaze", episodes=0, progress=False)
    with pytest.raises(ValueError, match="shape"):
        evaluate(ConstantPolicy([0.0, 0.0, 0.0]), "umaze", episodes=2, progress=False)
    with pytest.raises(ValueError, match="task"):
        evaluate(RandomPolicy(0), "umaze", episodes=2, task="none", progress=False)
