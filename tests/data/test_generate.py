"""Generation with D4RL's procedure: same seed same bytes, states in free space, velocities
within the clip, goals reached many times, D4RL's timeout and reward conventions."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vdiff.data.generate import ACTION_NOISE_STD, generate_dataset, rollout_stream
from vdiff.data.io import load_dataset, read_attrs
from vdiff.envs.maps import cell_center, get_maze, is_free

DT = 0.01  # MuJoCo timestep of the point mass


def test_same_seed_same_bytes(tmp_path: Path) -> None:
    a = generate_dataset("umaze", steps=5000, seed=7, out=tmp_path / "a.hdf5", progress=False)
    b = generate_dataset("umaze", steps=5000, seed=7, out=tmp_path / "b.hdf5", progress=False)
    c = generate_dataset("umaze", steps=5000, seed=8, out=tmp_path / "c.hdf5", progress=False)
    assert a.read_bytes() == b.read_bytes()
    assert read_attrs(a)["content_sha256"] != read_attrs(c)["content_sha256"]


def test_generated_file_loads_with_metadata(umaze_file: Path) -> None:
    data = load_dataset(umaze_file)
    attrs = read_attrs(umaze_file)
    assert attrs["env_id"] == "maze2d-umaze-v1" and attrs["seed"] == 0 and attrs["steps"] == 20_000
    assert attrs["action_noise_std"] == ACTION_NOISE_STD
    assert data["observations"].shape == (20_000, 4) and data["observations"].dtype == np.float32
    # D4RL's hosted convention: goal changes are timeouts, no terminal states.
    assert data["timeouts"].sum() == attrs["goal_changes"] and not data["terminals"].any()
    # Rewards: D4RL's sparse relabel against the fixed goal, on the recorded observation.
    goal = np.array(cell_center(*get_maze("umaze").goal_cell))
    near = np.linalg.norm(data["observations"][:, :2] - goal, axis=1) <= 0.5
    np.testing.assert_array_equal(data["rewards"], near.astype(np.float32))
    assert 0 < data["rewards"].mean() < 0.5


# Mean steps between goals reached, measured over 40,000 steps: ~80 / ~165 / ~225.
@pytest.mark.parametrize(("maze", "steps", "steps_per_goal"),
                         [("umaze", 20_000, 80), ("medium", 8000, 165), ("large", 8000, 225)])
def test_stream_physics_and_expert(maze: str, steps: int, steps_per_goal: int) -> None:
    s = rollout_stream(maze, steps, seed=1)
    spec = get_maze(maze)
    obs, act = s["observations"], s["actions"]
    assert is_free(spec, obs[:, :2]).all()  # never inside a wall square
    assert np.abs(obs[:, 2:]).max() <= 5.3  # the +-5 clip acts before each physics step
    assert np.abs(obs[:, 2:]).max() > 4.5  # ...and the expert does reach it
    assert np.abs(act).max() <= 1.0 and np.abs(act).max() == 1.0
    # Noise N(0, 0.5^2) on top of the expert: actions are far from deterministic.
    assert 0.3 < np.std(np.diff(act, axis=0)) < 1.0
    # Every row's successor is its physical next state (semi-implicit Euler): no stale rows.
    np.testing.assert_allclose(obs[1:, :2] - obs[:-1, :2], obs[1:, 2:] * DT, atol=1e-9)
    # Goals: reached many times; a done step is a reach or the max_episode_steps budget.
    reached, timeouts = s["reached"], s["timeouts"]
    assert reached.sum() >= steps / (2 * steps_per_goal), reached.sum()
    assert np.all(timeouts[reached])
    gaps = np.diff(np.flatnonzero(timeouts))
    assert gaps.max() <= spec.max_episode_steps + 1
    # The goal changes exactly after done steps, and stays put otherwise.
    changed = np.any(s["goals"][1:] != s["goals"][:-1], axis=1)
    np.testing.assert_array_equal(changed, timeouts[:-1])
    # When the expert reports done, it is at the gridified goal cell.
    at = obs[reached, :2]
    assert np.all(np.linalg.norm(at - np.round(s["goals"][reached]), axis=1) < 0.1)


def test_umaze_state_range_matches_d4rl(umaze_file: Path) -> None:
    obs = load_dataset(umaze_file)["observations"]
    # D4RL's U-Maze data spans about [0.43, 3.22] x [0.57, 3.22] (measured for 1M steps).
    assert 0.35 < obs[:, 0].min() < 0.7 and 3.0 < obs[:, 0].max() < 3.3
    assert 0.5 < obs[:, 1].min() < 0.9 and 3.0 < obs[:, 1].max() < 3.3
