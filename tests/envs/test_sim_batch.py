"""Batched simulations (SimBatch) reproduce Maze2DEnv.step, velocity clip and walls included."""

import numpy as np
import pytest

from vdiff.envs import make_env
from vdiff.envs.maze2d import MAX_VELOCITY, Maze2DEnv


@pytest.mark.parametrize("maze", ["umaze", "large"])
def test_batch_rollout_matches_env_step(maze):
    rng = np.random.default_rng(0)
    sim = Maze2DEnv(maze)
    sim.reset(seed=3)
    roller = sim.sim_batch()
    n, horizon = 6, 120
    # Long pushes in one direction: the velocity reaches the +-5 clip and the walls.
    actions = np.repeat(rng.uniform(-1.5, 1.5, size=(n, 6, 2)), horizon // 6, axis=1)
    starts, expected = [], np.empty((n, horizon, 4))
    for k in range(n):
        env = make_env(maze)  # the gymnasium-registered env, through its public step
        env.reset(seed=10 + k)
        starts.append(env.unwrapped.get_sim_state())
        for t in range(horizon):
            expected[k, t] = env.step(actions[k, t])[0]
    got = roller.rollout(np.stack(starts), actions)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
    assert np.abs(got[..., 2:]).max() > MAX_VELOCITY  # the clip mattered (observed ~5.2)
    threaded = sim.sim_batch(num_threads=2).rollout(np.stack(starts), actions)
    np.testing.assert_array_equal(threaded, got)  # MuJoCo's batch: same bits on any threads


def test_rollout_leaves_the_env_alone_and_checks_shapes():
    env = Maze2DEnv("umaze")
    obs, _ = env.reset(seed=1)
    roller = env.sim_batch()
    state = env.get_sim_state()
    out = roller.rollout(np.stack([state, state]), np.zeros((2, 5, 2)))
    assert out.shape == (2, 5, 4)
    np.testing.assert_array_equal(env.get_sim_state(), state)
    np.testing.assert_array_equal(out[0], out[1])
    with pytest.raises(ValueError, match="actions"):
        roller.rollout(np.stack([state]), np.zeros((2, 5, 2)))
