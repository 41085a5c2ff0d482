"""OpenLoopPlannerPolicy on the real env: tracking an expert's recorded trajectory reaches the goal.

The "planner" here records the waypoint expert from each episode's start, so the test
proves controller + env semantics (row t + 1 waypoint, velocity term, past-end hold)
before any diffusion model is trained.
"""

import numpy as np
import pytest
import torch

from vdiff.envs.maze2d import Maze2DEnv
from vdiff.envs.policies import ExpertPolicy, Policy
from vdiff.evaluation.runner import evaluate
from vdiff.planning import OpenLoopPlannerPolicy


class ExpertPlanner:
    """plan() = the expert's own trajectory of `horizon` rows [action, state] from `start`."""

    action_dim, obs_dim = 2, 4

    def __init__(self, maze, horizon):
        self.maze, self.horizon = maze, horizon
        self.calls = []

    def goal_state(self, goal_xy):
        return np.concatenate([goal_xy, np.zeros_like(goal_xy)], axis=1)

    def plan(self, start, goal_xy, k=1, generator=None):
        self.calls.append(len(start))
        plans = np.zeros((len(start), k, self.horizon, 6))
        for n, (s, g) in enumerate(zip(start, goal_xy, strict=True)):
            env = Maze2DEnv(self.maze)
            obs, _ = env.reset(seed=0, options={"start": tuple(s), "goal": tuple(g)})
            np.testing.assert_allclose(obs, s, atol=1e-9)
            expert = ExpertPolicy(self.maze, seed=n)
            expert.reset(obs[None], g[None])
            for t in range(self.horizon):
                a = expert.act(obs[None])[0]
                plans[n, :, t] = np.concatenate([a, obs])
                obs = env.step(a)[0]
            assert np.hypot(*(plans[n, 0, -1, 2:4] - g)) < 0.5, "expert plan must end at the goal"
        return plans


def test_open_loop_policy_tracks_expert_plan_to_goal():
    planner = ExpertPlanner("umaze", horizon=200)
    policy = OpenLoopPlannerPolicy(planner)
    assert isinstance(policy, Policy)
    result = evaluate(policy, "umaze", episodes=6, seed=1, progress=False, record_paths=True)
    expert = evaluate(ExpertPolicy("umaze"), "umaze", episodes=6, seed=1, progress=False)
    assert planner.calls == [6]  # all episodes planned in one batch
    assert policy.plans.shape == (6, 200, 6)
    assert result.success.all() and result.final_success.all()
    # it follows the expert's path, so it scores about as the expert does
    assert result.returns.mean() >= 0.9 * expert.returns.mean()
    # the visited path stays close to the plan while the plan lasts
    gap = np.hypot(*(result.paths[:, :200] - policy.plans[:, :, 2:4]).transpose(2, 0, 1))
    assert np.median(gap) < 0.1


def test_mask_reset_replans_only_chosen_episodes():
    planner = ExpertPlanner("umaze", horizon=200)
    policy = OpenLoopPlannerPolicy(planner)
    obs = np.array([[3.0, 1.0, 0.0, 0.0], [3.0, 3.0, 0.0, 0.0]])
    goal = np.array([[1.0, 1.0], [3.0, 1.0]])
    with pytest.raises(RuntimeError, match="before reset"):
        policy.act(obs)
    policy.reset(obs, goal)
    first = policy.plans.copy()
    for _ in range(5):
        policy.act(obs)
    assert policy.steps.tolist() == [5, 5]
    policy.reset(
        np.array([[1.0, 3.0, 0.0, 0.0], [1.0, 3.0, 0.0, 0.0]]), goal, mask=np.array([False, True])
    )
    assert planner.calls == [2, 1]
    assert policy.steps.tolist() == [5, 0]
    np.testing.assert_array_equal(policy.plans[0], first[0])
    np.testing.assert_allclose(policy.plans[1, 0, 2:], [1.0, 3.0, 0.0, 0.0])


def test_diffusion_planner_policy_runs_in_evaluation(tiny_unet_planner):
    """Wiring check with the real parts (untrained tiny U-Net): shapes, start row, action box."""
    policy = OpenLoopPlannerPolicy(tiny_unet_planner, generator=torch.Generator().manual_seed(1))
    result = evaluate(policy, "umaze", episodes=3, seed=2, progress=False)
    assert policy.plans.shape == (3, 16, 6)
    np.testing.assert_allclose(policy.plans[:, 0, 2:], result.starts, atol=1e-5)
    actions = policy.act(result.starts)
    assert actions.shape == (3, 2) and np.abs(actions).max() <= 1.0
