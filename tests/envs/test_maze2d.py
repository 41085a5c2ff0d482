"""Maze2DEnv: D4RL's task on gymnasium-robotics' PointMaze model."""

import gymnasium
import numpy as np
import pytest
from gymnasium_robotics.envs.maze.point_maze import PointMazeEnv

from vdiff.envs import MAZES, Maze2DEnv, make_env
from vdiff.envs.batch import EnvBatch
from vdiff.envs.maps import free_cells


@pytest.mark.parametrize("name", list(MAZES))
def test_matches_gymnasium_robotics_point_maze_bit_for_bit(name):
    """Same MuJoCo model and step (velocity clip, then physics): after frame conversion
    our trajectory equals PointMazeEnv's exactly, contacts included."""
    env = Maze2DEnv(name)
    obs, _ = env.reset(seed=1)
    layout = [[1 if c == "#" else 0 for c in row] for row in env.spec_maze.layout]
    ref = PointMazeEnv(maze_map=layout)
    ref.reset(seed=0)
    ref.point_env.set_state(env.frame.pos_to_sim(obs[:2]), env.frame.vec_to_sim(obs[2:]))
    actions = np.random.default_rng(0).uniform(-1.5, 1.5, size=(600, 2))
    ours, theirs = [], []
    for a in actions:
        ours.append(env.sim_step(a))
        p = ref.step(env.frame.vec_to_sim(a))[0]["observation"]
        theirs.append(
            np.concatenate([env.frame.pos_from_sim(p[:2]), env.frame.vec_from_sim(p[2:])])
        )
    ref.close()
    np.testing.assert_array_equal(np.array(ours), np.array(theirs))


def test_velocity_is_clipped_before_each_step():
    env = Maze2DEnv("large")
    # Row 3 of the large maze is free from column 1 to 6: accelerate along it.
    env.reset(options={"start": (3.0, 1.0, 0.0, 0.0)})
    speeds = [env.sim_step(np.array([0.0, 1.0]))[3] for _ in range(40)]
    top = max(speeds)
    # clipped to 5, then one step of full thrust: 5 + 0.01 * (100 - 5) / m, m = 4.189
    assert 5.2 < top < 5.0 + 0.01 * 100 / 4.18879 + 1e-9
    assert speeds[-1] == pytest.approx(top)


def test_reward_threshold_is_0_5_and_no_termination():
    env = Maze2DEnv("umaze")
    goal = env.goal
    for offset, reward in [(0.499, 1.0), (0.501, 0.0)]:
        env.reset(options={"start": (goal[0], goal[1] + offset)})
        obs, r, terminated, truncated, info = env.step(np.zeros(2))
        assert r == reward and info["success"] == bool(reward)
        assert not terminated and not truncated
        np.testing.assert_array_equal(info["goal"], goal)


@pytest.mark.parametrize("name", list(MAZES))
def test_gymnasium_make_truncates_at_d4rl_episode_length(name):
    spec = MAZES[name]
    env = gymnasium.make(spec.gym_id)
    assert env.spec.max_episode_steps == spec.max_episode_steps
    env.reset(seed=0)
    for t in range(spec.max_episode_steps):
        obs, r, terminated, truncated, _ = env.step(env.action_space.sample())
        assert not terminated
        assert truncated == (t == spec.max_episode_steps - 1)
    assert obs.shape == (4,) and obs.dtype == np.float64
    env.close()


def test_seeding_is_deterministic():
    a, b = make_env("medium", task="multi"), make_env("medium", task="multi")
    oa, ia = a.reset(seed=7)
    ob, ib = b.reset(seed=7)
    np.testing.assert_array_equal(oa, ob)
    np.testing.assert_array_equal(ia["goal"], ib["goal"])
    acts = np.random.default_rng(0).uniform(-1, 1, size=(50, 2))
    np.testing.assert_array_equal([a.step(x)[0] for x in acts], [b.step(x)[0] for x in acts])
    oc, ic = b.reset(seed=8)
    assert not np.array_equal(oa, oc)


def test_reset_distribution_single_and_multi():
    spec = MAZES["umaze"]
    cells = np.array(free_cells(spec), float)
    env = Maze2DEnv("umaze", task="multi")
    starts, goals = [], []
    for s in range(300):
        obs, info = env.reset(seed=s)
        starts.append(obs)
        goals.append(info["goal"])
    starts, goals = np.array(starts), np.array(goals)
    for pts in (starts[:, :2], goals):
        nearest = np.rint(pts)
        assert np.abs(pts - nearest).max() <= 0.1  # D4RL's U(-0.1, 0.1) jitter
        # every free cell (goal cell included, as D4RL) is used
        assert {tuple(c) for c in nearest} == {tuple(c) for c in cells}
    assert 0.07 < starts[:, 2:].std() < 0.13  # D4RL's N(0, 0.1^2) initial velocity
    single = Maze2DEnv("umaze")
    for s in range(5):
        np.testing.assert_array_equal(single.reset(seed=s)[1]["goal"], [1.0, 1.0])
    # a given seed gives the same start in both tasks
    np.testing.assert_array_equal(single.reset(seed=3)[0], env.reset(seed=3)[0])


def test_reset_options_and_errors():
    env = Maze2DEnv("umaze", task="multi")
    obs, info = env.reset(options={"start": (3.0, 1.0, 0.5, -0.5), "goal": (3.0, 3.0)})
    np.testing.assert_allclose(obs, [3.0, 1.0, 0.5, -0.5], atol=1e-12)
    np.testing.assert_array_equal(info["goal"], [3.0, 3.0])
    with pytest.raises(ValueError, match="start"):
        env.reset(options={"start": (1.0, 2.0, 3.0)})
    with pytest.raises(ValueError, match="task"):
        Maze2DEnv("umaze", task="both")


def test_sim_state_restores_exactly():
    env = Maze2DEnv("medium")
    env.reset(seed=3)
    rng = np.random.default_rng(1)
    for a in rng.uniform(-1, 1, size=(100, 2)):
        env.sim_step(a)
    state = env.get_sim_state()
    later = rng.uniform(-1, 1, size=(200, 2))
    first = [env.sim_step(a) for a in later]
    env.set_sim_state(state)
    second = [env.sim_step(a) for a in later]
    np.testing.assert_array_equal(first, second)
    with pytest.raises(ValueError, match="shape"):
        env.set_sim_state(state[:-1])


def test_sync_vector_env_and_env_batch_agree():
    n, seeds = 3, [11, 12, 13]
    vec = gymnasium.vector.SyncVectorEnv([lambda: make_env("umaze") for _ in range(n)])
    obs_v, info = vec.reset(seed=seeds)
    batch = EnvBatch("umaze", n=n)
    obs_b, goals = batch.reset(seeds)
    np.testing.assert_array_equal(obs_v, obs_b)
    np.testing.assert_array_equal(info["goal"], goals)
    for a in np.random.default_rng(0).uniform(-1, 1, size=(60, n, 2)):
        obs_v, rew_v, term, trunc, _ = vec.step(a)
        obs_b, rew_b = batch.step(a)
        np.testing.assert_array_equal(obs_v, obs_b)
        np.testing.assert_array_equal(rew_v, rew_b)
        assert not term.any() and not trunc.any()
    vec.close()


def test_render_rgb_array():
    env = Maze2DEnv("umaze", render_mode="rgb_array", width=48, height=48)
    env.reset(seed=0)
    try:
        image = env.render()
    except Exception as err:  # no OpenGL backend on this machine
        pytest.skip(f"rendering unavailable: {err}")
    finally:
        env.close()
    assert image.shape == (48, 48, 3) and image.dtype == np.uint8


@pytest.mark.filterwarnings("ignore:.*Box observation space")
def test_passes_gymnasium_env_checker():
    from gymnasium.utils.env_checker import check_env

    check_env(Maze2DEnv("umaze", task="multi"), skip_render_check=True)
