"""Episode bounds, horizon windows (checked window by window), segmentation and samplers."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vdiff.data.normalizers import build_normalizer
from vdiff.data.windows import (
    FixedBatchSampler,
    RandomBatchSampler,
    SequenceDataset,
    WindowDataset,
    arrival_windows,
    arrived,
    episode_bounds,
    fixed_goal_ends,
    hold_rows,
    segment_ends,
    transition_rows,
    window_index,
)


def _episode_of(bounds: np.ndarray, rows: np.ndarray) -> np.ndarray:
    return np.searchsorted(bounds[:, 1], rows, side="right")


def test_episode_bounds_cover_the_stream() -> None:
    ends = np.array([0, 0, 1, 0, 1, 1, 0, 0], dtype=bool)
    np.testing.assert_array_equal(episode_bounds(ends), [[0, 3], [3, 5], [5, 6], [6, 8]])
    assert episode_bounds(np.zeros(0, bool)).shape == (0, 2)
    np.testing.assert_array_equal(episode_bounds(np.zeros(4, bool)), [[0, 4]])


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("horizon", [1, 4, 32])
def test_every_window_stays_inside_one_episode(seed: int, horizon: int) -> None:
    rng = np.random.default_rng(seed)
    ends = rng.uniform(size=3000) < rng.uniform(0.005, 0.2)
    bounds = episode_bounds(ends)
    windows = window_index(bounds, horizon)
    lengths = bounds[:, 1] - bounds[:, 0]
    assert len(windows) == np.maximum(lengths - horizon + 1, 0).sum()
    assert np.all(windows[:, 1] - windows[:, 0] == horizon)
    # Every window, first row and last row in the same episode, and no flag before its end.
    np.testing.assert_array_equal(_episode_of(bounds, windows[:, 0]), _episode_of(bounds, windows[:, 1] - 1))
    flag_rows = np.flatnonzero(ends)
    inside = np.searchsorted(flag_rows, windows[:, 0]) != np.searchsorted(flag_rows, windows[:, 1] - 1)
    assert not inside.any()
    # Every valid start is present exactly once (including each episode's last one).
    expected = np.concatenate([np.arange(a, b - horizon + 1) for a, b in bounds if b - a >= horizon] or [[]])
    np.testing.assert_array_equal(windows[:, 0], expected)


def test_fixed_goal_ends_is_diffusers_rule() -> None:
    # x positions: outside, inside, inside, outside, inside, outside; goal at x = 0.
    obs = np.zeros((6, 4))
    obs[:, 0] = [2.0, 0.1, 0.4, 0.6, 0.0, 3.0]
    np.testing.assert_array_equal(fixed_goal_ends(obs, (0.0, 0.0)), [0, 0, 1, 0, 1, 0])


def test_segment_ends_modes() -> None:
    n = 10
    data = {"observations": np.full((n, 4), 5.0), "timeouts": np.zeros(n, bool),
            "terminals": np.zeros(n, bool), "resets": np.zeros(n, bool)}
    data["timeouts"][[2, 6]] = True
    data["resets"][4] = True
    np.testing.assert_array_equal(np.flatnonzero(segment_ends(data, "timeouts")), [2, 4, 6])
    np.testing.assert_array_equal(np.flatnonzero(segment_ends(data, "none")), [4])
    np.testing.assert_array_equal(np.flatnonzero(segment_ends(data, "fixed_goal", (0.0, 0.0))), [4])
    with pytest.raises(ValueError, match="goal_xy"):
        segment_ends(data, "fixed_goal")
    with pytest.raises(ValueError, match="unknown segmentation"):
        segment_ends(data, "episodes")


def test_sequence_dataset_items_are_normalized_slices() -> None:
    rng = np.random.default_rng(1)
    obs, act = rng.normal(size=(500, 4)), rng.uniform(-1, 1, (500, 2))
    ends = np.zeros(500, bool)
    ends[[99, 250, 260]] = True
    ds = SequenceDataset(obs, act, ends, horizon=16, normalizer="limits")
    assert len(ds) == (100 - 15) + (151 - 15) + 0 + (239 - 15)
    rows = transition_rows(obs, act)  # [action, state]
    norm = build_normalizer("limits", rows)
    start = int(ds.starts[123])
    item = ds[123]["x"]
    assert item.dtype == torch.float32 and item.shape == (16, 6)
    expected = norm.normalize(torch.from_numpy(rows[start:start + 16])).float()
    assert torch.allclose(item, expected, atol=1e-6)
    assert torch.allclose(ds.normalizer.unnormalize(item.double()), torch.from_numpy(rows[start:start + 16]), atol=1e-5)
    batch = ds[np.array([5, 123, 7])]["x"]
    assert batch.shape == (3, 16, 6) and torch.equal(batch[1], item)


def test_random_batch_sampler_is_reproducible() -> None:
    a, b = RandomBatchSampler(1000, 8, 5, seed=3), RandomBatchSampler(1000, 8, 5, seed=3)
    first_a, first_b = [x.copy() for x in a], [x.copy() for x in b]
    assert len(first_a) == len(a) == 5 and all(x.shape == (8,) for x in first_a)
    assert all(np.array_equal(x, y) for x, y in zip(first_a, first_b, strict=True))
    second_a = list(a)  # the next epoch draws new batches
    assert not all(np.array_equal(x, y) for x, y in zip(first_a, second_a, strict=True))
    assert max(x.max() for x in first_a) < 1000


def test_fixed_batch_sampler_covers_each_item_once() -> None:
    batches = list(FixedBatchSampler(103, 10, seed=0))
    assert len(batches) == 11
    np.testing.assert_array_equal(np.sort(np.concatenate(batches)), np.arange(103))
    assert all(np.array_equal(x, y) for x, y in zip(batches, FixedBatchSampler(103, 10, seed=0), strict=True))


def test_arrived_is_the_goal_radius_on_each_episodes_last_row() -> None:
    obs = np.zeros((6, 4))
    obs[:, 0] = [0.0, 0.0, 0.49, 0.0, 0.0, 0.51]
    goals = np.zeros((6, 2))
    bounds = np.array([[0, 3], [3, 6]])
    np.testing.assert_array_equal(arrived(obs, goals, bounds), [True, False])


def test_arrival_windows_pad_only_trips_that_reached_their_goal() -> None:
    bounds = np.array([[0, 5], [5, 7], [7, 17]])
    windows = arrival_windows(bounds, np.array([True, True, False]), horizon=4)
    # Reached: a window at each of the trip's rows, its stream rows stopping at the trip's end.
    np.testing.assert_array_equal(windows[windows[:, 2] == 0], [[0, 4, 0], [1, 5, 0], [2, 5, 0], [3, 5, 0],
                                                                [4, 5, 0]])
    np.testing.assert_array_equal(windows[windows[:, 2] == 1], [[5, 7, 1], [6, 7, 1]])
    # Not reached (cut by the goal's step budget): its full windows only, as window_index.
    np.testing.assert_array_equal(windows[windows[:, 2] == 2][:, :2], window_index(bounds[2:], 4))


def test_padded_windows_hold_the_arrival_at_rest() -> None:
    rng = np.random.default_rng(0)
    rows = rng.normal(size=(7, 6))  # [action 2, x, y, vx, vy]
    bounds = np.array([[0, 5], [5, 7]])
    held = hold_rows(rows, bounds, action_dim=2)
    np.testing.assert_array_equal(held[:, :2], 0.0)
    np.testing.assert_array_equal(held[:, 4:], 0.0)
    np.testing.assert_array_equal(held[:, 2:4], rows[[4, 6], 2:4])
    flat = np.concatenate([rows, held]).astype(np.float32)
    windows = arrival_windows(bounds, np.array([True, True]), horizon=4)
    ds = WindowDataset(flat, windows[:, 0], 4, stops=windows[:, 1], holds=7 + windows[:, 2])
    x = ds[np.arange(len(ds))]["x"].numpy()  # [7, 4, 6]
    np.testing.assert_allclose(x[0], flat[0:4])  # a full window is the stream's rows
    np.testing.assert_allclose(x[3], np.stack([flat[3], flat[4], flat[7], flat[7]]))  # 2 rows, 2 held
    np.testing.assert_allclose(x[6], np.stack([flat[6], flat[8], flat[8], flat[8]]))  # trip 2's last row
    np.testing.assert_allclose(ds[3]["x"].numpy(), x[3])
    with pytest.raises(ValueError, match="hold row"):
        WindowDataset(flat, windows[:, 0], 4, stops=windows[:, 1], holds=np.full(len(windows), 9))
