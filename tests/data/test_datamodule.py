"""Maze2DDataModule on a generated U-Maze stream: shapes, normalization, episode split,
determinism, workers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from vdiff.data.datamodule import Maze2DDataModule, split_episodes
from vdiff.data.io import load_dataset
from vdiff.data.windows import transition_rows

H = 32


def _module(path: Path, **kw) -> Maze2DDataModule:
    dm = Maze2DDataModule(path, horizon=kw.pop("horizon", H), batch_size=kw.pop("batch_size", 16), **kw)
    dm.setup("fit")
    return dm


def _episode_of(dm: Maze2DDataModule, rows: np.ndarray) -> np.ndarray:
    return np.searchsorted(dm.bounds[:, 1], rows, side="right")


def test_dimensions_and_batches(umaze_file: Path) -> None:
    dm = _module(umaze_file)
    assert (dm.action_dim, dm.obs_dim, dm.transition_dim) == (2, 4, 6)
    batch = next(iter(dm.train_dataloader()))
    assert set(batch) == {"x"}
    assert batch["x"].shape == (16, H, 6) and batch["x"].dtype == torch.float32
    assert len(dm.train_dataloader()) == -(-len(dm.train_set) // 16)
    val = next(iter(dm.val_dataloader()))
    assert val["x"].shape[1:] == (H, 6)


def test_an_epoch_is_whole_accumulated_steps(umaze_file: Path) -> None:
    """With gradient accumulation an epoch holds a multiple of the accumulated batches, so
    Lightning never steps on a lone last batch."""
    one = len(_module(umaze_file).train_dataloader())
    for k in (2, 3, 4):
        n = len(_module(umaze_file, batches_multiple_of=k).train_dataloader())
        assert n % k == 0 and one <= n < one + k
    assert len(_module(umaze_file, batches_per_epoch=5, batches_multiple_of=2).train_dataloader()) == 6


def test_windows_are_normalized_rows_of_the_stream(umaze_file: Path) -> None:
    dm = _module(umaze_file)
    rows = transition_rows(**{k: load_dataset(umaze_file)[k] for k in ("observations", "actions")})
    idx = np.arange(0, len(dm.train_set), 97)
    x = dm.train_set[idx]["x"]  # [B, H, D]
    raw = dm.normalizer.unnormalize(x.double()).numpy()
    starts = dm.train_set.starts[idx]
    np.testing.assert_allclose(raw, rows[starts[:, None] + np.arange(H)], atol=1e-5)
    # Limits fitted on the training rows: every training window lies in [-1, 1].
    assert dm.train_set.rows[dm.train_set.starts[:, None] + np.arange(H)].min() >= -1 - 1e-6
    assert np.abs(dm.train_set.rows).max() <= 1.05


def test_split_is_by_episode_disjoint_and_deterministic(umaze_file: Path) -> None:
    a, b = _module(umaze_file, seed=3, val_fraction=0.2), _module(umaze_file, seed=3, val_fraction=0.2)
    assert len(np.intersect1d(a.train_episodes, a.val_episodes)) == 0
    assert len(a.train_episodes) + len(a.val_episodes) == len(a.bounds)
    assert len(a.val_episodes) >= 2
    # Each window belongs wholly to one episode of its own split.
    for ds, episodes in ((a.train_set, a.train_episodes), (a.val_set, a.val_episodes)):
        first, last = _episode_of(a, ds.starts), _episode_of(a, ds.starts + H - 1)
        np.testing.assert_array_equal(first, last)
        assert np.isin(first, episodes).all()
    np.testing.assert_array_equal(a.val_episodes, b.val_episodes)
    for x, y in zip(a.train_dataloader(), b.train_dataloader(), strict=True):
        assert torch.equal(x["x"], y["x"])
        break
    c = _module(umaze_file, seed=4, val_fraction=0.2)
    assert not np.array_equal(a.val_episodes, c.val_episodes)


def test_split_keeps_validation_non_empty() -> None:
    bounds = np.array([[0, 10], [10, 50], [50, 55], [55, 100]])
    train, val = split_episodes(bounds, horizon=20, val_fraction=0.01, seed=0)
    assert len(val) == 1 and val[0] in (1, 3)  # only episodes that hold a window
    np.testing.assert_array_equal(np.sort(np.concatenate([train, val])), np.arange(4))
    train, val = split_episodes(bounds, horizon=20, val_fraction=0.0, seed=0)
    assert len(val) == 0 and len(train) == 4


def test_segmentation_options(umaze_file: Path) -> None:
    fixed = _module(umaze_file, horizon=128)
    by_timeouts = _module(umaze_file, horizon=128, segmentation="timeouts")
    # D4RL's timeouts cut at every goal reached (~80 steps on U-Maze); Diffuser's fixed-goal
    # segments are long, so most of the stream is usable at H = 128.
    assert len(by_timeouts.bounds) > 4 * len(fixed.bounds)
    fixed_windows = len(fixed.train_set) + len(fixed.val_set)
    timeout_windows = len(by_timeouts.train_set) + len(by_timeouts.val_set)
    assert fixed_windows > 0.6 * 20_000 and timeout_windows < 0.3 * fixed_windows


def test_gaussian_normalizer_and_checkpoint_state(umaze_file: Path) -> None:
    dm = _module(umaze_file, normalizer="gaussian")
    state = dm.state_dict()
    assert state["normalizer_kind"] == "gaussian" and set(state["normalizer"]) == {"center", "scale", "fitted"}
    train_rows = dm.train_set.rows[np.isin(_episode_of(dm, np.arange(len(dm.train_set.rows))), dm.train_episodes)]
    np.testing.assert_allclose(train_rows.mean(0), 0.0, atol=1e-4)


def test_workers_give_the_same_batches(umaze_file: Path) -> None:
    serial = _module(umaze_file, batches_per_epoch=3)
    parallel = _module(umaze_file, batches_per_epoch=3, num_workers=1)
    loader = parallel.train_dataloader()
    assert loader.persistent_workers and loader.num_workers == 1
    for x, y in zip(serial.train_dataloader(), loader, strict=True):
        assert torch.equal(x["x"], y["x"])


def test_too_long_horizon_is_a_clear_error(umaze_file: Path) -> None:
    with pytest.raises(ValueError, match="no episode is at least"):
        _module(umaze_file, horizon=100_000)


def test_arrival_hold_trains_trips_that_end_at_rest(umaze_file: Path) -> None:
    plain = Maze2DDataModule(umaze_file, horizon=64, segmentation="timeouts", maze="umaze")
    hold = Maze2DDataModule(umaze_file, horizon=64, segmentation="timeouts", maze="umaze", arrival="hold")
    plain.setup(), hold.setup()
    # U-Maze trips last ~80 steps: most never hold a full 64-step window, every reached one pads.
    assert len(hold.train_set) > 2 * len(plain.train_set)
    x = hold.normalizer.unnormalize(hold.train_set[np.arange(len(hold.train_set))]["x"].double())
    last = x[:, -1]
    # The last row of every padded window is a state at rest with no action.
    padded = torch.as_tensor(hold.train_set.stops < hold.train_set.starts + 64)
    assert padded.float().mean() > 0.5
    torch.testing.assert_close(last[padded][:, [0, 1, 4, 5]], torch.zeros(int(padded.sum()), 4, dtype=torch.float64),
                               atol=1e-6, rtol=0)
    # ... at the position where its trip arrived (the last stream row of the window).
    ts = hold.train_set
    arrival_row = torch.as_tensor(ts.stops - ts.starts - 1)[padded]
    torch.testing.assert_close(last[padded][:, 2:4], x[padded][torch.arange(int(padded.sum())), arrival_row][:, 2:4],
                               atol=1e-5, rtol=0)
    with pytest.raises(ValueError, match="arrival"):
        Maze2DDataModule(umaze_file, horizon=64, arrival="stay")
