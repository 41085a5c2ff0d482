"""MPPI on the true simulator: weights, the Policy protocol, and that it reaches a goal."""

import numpy as np
import pytest

from vdiff.baselines.config import MPPIParams
from vdiff.baselines.mppi import MPPIPolicy, dense_return, sparse_return
from vdiff.envs.maze2d import Maze2DEnv
from vdiff.envs.policies import RandomPolicy
from vdiff.evaluation.runner import evaluate
from vdiff.planning.mppi import softmax_weights


def test_weights_and_returns():
    w = softmax_weights(np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 3.0]]), temperature=1.0)
    np.testing.assert_allclose(w.sum(axis=1), 1.0)
    np.testing.assert_allclose(w[0], 1 / 3)  # nothing reached the goal: plain mean
    assert w[1].argmax() == 2 and w[1, 2] > 0.8
    obs = np.zeros((1, 2, 3, 4))
    obs[0, 1, :, :2] = [[1.0, 1.0], [1.2, 1.0], [3.0, 3.0]]
    goal = np.array([[1.0, 1.0]])
    np.testing.assert_array_equal(sparse_return(obs, goal), [[0.0, 2.0]])
    assert dense_return(obs, goal)[0, 1] > dense_return(obs, goal)[0, 0]


def test_act_needs_bound_envs():
    policy = MPPIPolicy(MPPIParams(samples=4, horizon=4))
    policy.reset(np.zeros((1, 4)), np.ones((1, 2)))
    with pytest.raises(RuntimeError, match="bind_envs"):
        policy.act(np.zeros((1, 4)))


@pytest.mark.parametrize("cost", ["sparse", "dense"])
def test_reaches_the_goal_from_a_nearby_start(cost):
    env = Maze2DEnv("umaze")
    obs, _ = env.reset(seed=0, options={"start": (1.0, 1.9)})  # 0.9 from the goal (1, 1)
    policy = MPPIPolicy(MPPIParams(samples=32, horizon=32, noise_std=1.0, temperature=0.1,
                                   cost=cost), seed=0)
    policy.bind_envs([env])
    policy.reset(obs[None], env.goal[None])
    reached = 0
    for _ in range(80):
        action = policy.act(obs[None])
        assert action.shape == (1, 2) and np.abs(action).max() <= 1.0
        obs, reward, *_ = env.step(action[0])
        reached += reward
    assert reached >= 20  # there early, and stays


def test_beats_random_through_evaluate_with_a_tiny_budget():
    params = MPPIParams(samples=8, horizon=16, noise_std=1.0, temperature=0.1)
    mppi = evaluate(MPPIPolicy(params, seed=0), "umaze", episodes=4, seed=5, progress=False)
    rand = evaluate(RandomPolicy(0), "umaze", episodes=4, seed=5, progress=False)
    assert mppi.returns.sum() > rand.returns.sum()
