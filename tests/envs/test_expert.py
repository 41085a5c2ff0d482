"""D4RL's waypoint expert: controller semantics and success rates."""

import numpy as np
import pytest

from vdiff.envs.expert import WaypointController
from vdiff.envs.maps import MAZES, shortest_path
from vdiff.envs.maze2d import Maze2DEnv
from vdiff.envs.policies import ExpertPolicy, Policy, RandomPolicy
from vdiff.evaluation.runner import evaluate


def test_waypoints_follow_the_shortest_path_with_d4rl_jitter():
    spec = MAZES["large"]
    ctrl = WaypointController(spec, rng=np.random.default_rng(0))
    ctrl.get_action(np.array([1.05, 1.0]), np.zeros(2), np.array([7.0, 9.0]))
    cells = shortest_path(spec, (1, 1), (7, 9))[1:]
    wps = np.array(ctrl.waypoints)
    assert len(wps) == len(cells)
    off = np.array(cells, float) - wps
    assert (off[:-1] >= 0).all() and (off[:-1] <= 0.2).all()  # cell - U(0, 0.2)
    np.testing.assert_array_equal(wps[-1], [7.0, 9.0])  # the target itself


def test_pd_action_clip_and_done():
    spec = MAZES["umaze"]
    ctrl = WaypointController(spec, rng=np.random.default_rng(0))
    # At the target and still: solved, and the PD law (10 * dx - v) acts on the target.
    a, done = ctrl.get_action(np.array([1.0, 1.02]), np.array([0.1, 0.0]), np.array([1.0, 1.0]))
    assert done
    np.testing.assert_allclose(a, [10 * 0.0 - 0.1, 10 * -0.02 - 0.0])
    # Far from the first waypoint the action saturates.
    a, done = ctrl.get_action(np.array([3.0, 1.0]), np.zeros(2), np.array([1.0, 1.0]))
    assert not done and np.abs(a).max() == 1.0


def test_waypoints_change_only_with_the_target_cell():
    spec = MAZES["umaze"]
    ctrl = WaypointController(spec, rng=np.random.default_rng(0))
    ctrl.get_action(np.array([3.0, 1.0]), np.zeros(2), np.array([1.0, 1.0]))
    before = ctrl.waypoints
    # same cell (rounded), different start: no replanning (D4RL's quirk)
    ctrl.get_action(np.array([1.0, 3.0]), np.zeros(2), np.array([1.04, 0.97]))
    assert ctrl.waypoints == before
    ctrl.get_action(np.array([1.0, 3.0]), np.zeros(2), np.array([3.0, 3.0]))
    assert ctrl.waypoints != before
    ctrl.reset()
    ctrl.get_action(np.array([1.0, 3.0]), np.zeros(2), np.array([3.0, 3.0]))
    assert len(ctrl.waypoints) == len(shortest_path(spec, (1, 3), (3, 3))) - 1


@pytest.mark.parametrize("name", list(MAZES))
def test_fresh_expert_reaches_the_goal(name):
    """The issue's bar: >= 95% of episodes reach the goal (measured: 100% of 100)."""
    result = evaluate(ExpertPolicy(name), name, episodes=30, seed=1, progress=False)
    assert result.summary["success_rate"] >= 0.95
    assert result.final_success.mean() >= 0.95  # and it stays there


def test_reused_controller_fails_about_half():
    """D4RL's reference procedure: one controller for all episodes in turn."""
    reused = evaluate(
        ExpertPolicy("umaze", fresh_per_episode=False),
        "umaze",
        episodes=40,
        seed=0,
        num_envs=1,
        progress=False,
    )
    fresh = evaluate(ExpertPolicy("umaze"), "umaze", episodes=40, seed=0, progress=False)
    assert 0.3 <= reused.summary["success_rate"] <= 0.8
    assert fresh.summary["success_rate"] == 1.0
    assert reused.summary["return_mean"] < 0.85 * fresh.summary["return_mean"]


def test_random_policy_is_near_d4rl_ref_min():
    spec = MAZES["umaze"]
    s = evaluate(RandomPolicy(0), "umaze", episodes=100, seed=0, progress=False).summary
    assert abs(s["return_mean"] - spec.ref_min) < 3 * s["return_se"]


def test_policies_shapes_masks_and_protocol():
    env = Maze2DEnv("medium")
    obs = np.stack([env.reset(seed=s)[0] for s in range(4)])
    goal = np.tile(env.goal, (4, 1))
    for policy in (ExpertPolicy("medium"), RandomPolicy(3)):
        assert isinstance(policy, Policy)
        policy.reset(obs, goal)
        a = policy.act(obs)
        assert a.shape == (4, 2) and np.abs(a).max() <= 1.0
        with pytest.raises(ValueError, match="mask"):
            policy.reset(obs, goal, mask=np.ones(3, bool))
    expert = ExpertPolicy("medium")
    expert.reset(obs, goal)
    expert.act(obs)
    kept = expert.controllers[1].waypoints
    expert.reset(obs, goal, mask=np.array([True, False, False, False]))
    assert expert.controllers[0].waypoints == [] and expert.controllers[1].waypoints == kept
    np.testing.assert_array_equal(RandomPolicy(5).act(obs), RandomPolicy(5).act(obs))


@pytest.mark.slow
@pytest.mark.parametrize("name", list(MAZES))
def test_fresh_expert_reaches_the_goal_100_episodes(name):
    result = evaluate(ExpertPolicy(name), name, episodes=100, seed=0, progress=False)
    assert result.summary["success_rate"] >= 0.95
