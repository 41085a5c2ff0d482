"""The oracle (a return a controller reaches) and the upper bound (one none can beat)."""

import numpy as np
import pytest

from vdiff.envs.maps import MAZES, wall_center
from vdiff.envs.maze2d import Maze2DEnv
from vdiff.envs.oracle import (
    OracleParams,
    OraclePolicy,
    clearance_map,
    oracle_returns,
    return_upper_bound,
    rollout_return,
    taut_path,
    visible,
)
from vdiff.envs.policies import ExpertPolicy
from vdiff.evaluation.refscores import format_table, measure_reference_scores
from vdiff.evaluation.runner import evaluate


def test_clearance_map():
    spec = MAZES["umaze"]
    cmap = clearance_map(spec)
    # cell (1, 2): walls above and below, free left and right -> 0.5 from its centre
    assert cmap.lookup(np.array(wall_center(1, 2))) == pytest.approx(0.5, abs=0.011)
    assert cmap.lookup(np.array(wall_center(2, 1))) == 0.0
    assert cmap.lookup(np.array(wall_center(1, 1))) == pytest.approx(0.5, abs=0.011)


def test_taut_path_is_visible_and_ends_at_goal():
    spec = MAZES["umaze"]
    cmap = clearance_map(spec)
    start, goal = np.array([3.0, 1.0]), np.array([1.0, 1.0])
    path = taut_path(spec, cmap, start, goal, 0.1)
    np.testing.assert_array_equal(path[-1], goal)
    pts = np.vstack([start, path])
    assert all(visible(cmap, a, b, 0.1) for a, b in zip(pts[:-1], pts[1:], strict=True))
    assert len(path) <= 4  # corners cut: far fewer points than the 6 cells
    assert not visible(cmap, start, goal, 0.1)  # through the wall


def test_settle_shortcut_equals_full_rollout():
    spec = MAZES["medium"]
    env = Maze2DEnv("medium")
    policy = OraclePolicy(spec, OracleParams(0.1, 16.0, 3.0))
    for start in ([1.0, 1.0, 0.0, 0.0], [4.0, 6.0, 0.3, -0.2]):
        start = np.array(start)
        fast = rollout_return(env, policy, start, env.goal, 600, settle=True)
        full = rollout_return(env, policy, start, env.goal, 600, settle=False)
        assert fast == full > 0


def test_oracle_beats_expert_and_respects_bound():
    spec = MAZES["umaze"]
    expert = evaluate(ExpertPolicy("umaze"), "umaze", episodes=4, seed=2, progress=False)
    grid = [OracleParams(0.1, 16.0, 3.0), OracleParams(0.12, 20.0, 10.0, 2.0)]
    best, chosen = oracle_returns(spec, expert.starts, expert.goals, grid)
    bound = return_upper_bound(spec, expert.starts, np.array(spec.goal_cell, float))
    assert len(chosen) == 4
    assert (best >= expert.returns).all() and best.mean() > expert.returns.mean()
    assert (best <= bound).all() and (bound <= spec.max_episode_steps).all()


def test_measure_reference_scores_and_table():
    result = measure_reference_scores(
        "umaze", episodes=3, seed=0, progress=False, policies=("random", "oracle")
    )
    assert set(result["policies"]) == {"random", "expert_fresh", "oracle"}
    assert result["d4rl"] == {"ref_min": 23.85, "ref_max": 161.86}
    assert len(result["policies"]["oracle"]["returns"]) == 3
    table = format_table([result])
    assert table.count("| umaze |") == 2 and "—" in table
    with pytest.raises(ValueError, match="unknown policies"):
        measure_reference_scores("umaze", episodes=1, policies=("bogus",))
