"""``Maze2DDataModule``: horizon-H windows of normalized ``[action, state]`` rows.

``setup()`` loads the stream once, cuts it into episodes (``segmentation``, see
``vdiff.data.windows``), splits the *episodes* into train / validation under ``seed``, fits
the normalizer on the training episodes' rows, and normalizes the whole stream once into a
flat float32 ``[N, D]`` array. A batch is then one fancy-index gather of ``[B, H]`` rows.

Batches are ``{"x": [B, H, D]}``; the trainer conditions on the window's own first and last
states (Diffuser's GoalDataset: {0: first state, H-1: last state}).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
from torch.utils.data import DataLoader

from vdiff.config.choices import Arrival, Segmentation
from vdiff.config.schema import ARRIVALS
from vdiff.data.io import load_dataset
from vdiff.data.normalizers import Normalizer, build_normalizer
from vdiff.data.windows import (
    FixedBatchSampler,
    RandomBatchSampler,
    WindowDataset,
    arrival_windows,
    arrived,
    episode_bounds,
    hold_rows,
    normalize_rows,
    segment_ends,
    transition_rows,
)

log = logging.getLogger("vdiff.data")


def split_episodes(bounds: np.ndarray, horizon: int, val_fraction: float,
                   seed: int, holds_window: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Episode ids ``(train, val)``, disjoint and sorted, deterministic under ``seed``.

    Validation episodes are drawn among those that hold a window (``holds_window [E]``; by
    default those at least ``horizon`` long), so validation is never empty when it can be
    avoided; everything else trains.
    """
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction}")
    lengths = bounds[:, 1] - bounds[:, 0]
    usable = np.flatnonzero(lengths >= horizon if holds_window is None else holds_window)
    n_val = int(round(val_fraction * len(usable)))
    if val_fraction > 0 and len(usable) >= 2:
        n_val = min(max(n_val, 1), len(usable) - 1)
    val = np.sort(np.random.default_rng(seed).permutation(usable)[:n_val])
    train = np.setdiff1d(np.arange(len(bounds)), val)
    return train, val


def _rows_of(bounds: np.ndarray, episodes: np.ndarray) -> np.ndarray:
    """Row indices of the given episodes (for fitting the normalizer on training data)."""
    if len(episodes) == 0:
        return np.zeros(0, dtype=np.int64)
    return np.concatenate([np.arange(*bounds[e]) for e in episodes])


class Maze2DDataModule(L.LightningDataModule):
    """Windows of a Maze2D stream for Lightning.

    Args:
        path: dataset file (ours, D4RL's) or Minari dataset id / folder.
        horizon: window length H.
        normalizer: "limits" (Diffuser's default, [-1, 1] per dimension) or "gaussian".
        batch_size: windows per batch.
        val_fraction: fraction of the (window-holding) episodes held out for validation.
        seed: split and sampling seed.
        num_workers: DataLoader workers (0: gather in the main process, usually fastest here).
        segmentation: "fixed_goal" (Diffuser's Maze2D default), "timeouts" or "none".
        maze: maze name, needed for "fixed_goal" when it cannot be read from the file.
        batches_per_epoch: training batches per "epoch" (training runs by steps; None: one
            pass worth, ``ceil(train windows / batch_size)``).
        batches_multiple_of: round the epoch up to a multiple of this (the trainer's
            gradient accumulation): Lightning steps on an epoch's last batch whatever the
            accumulation, so an epoch must be whole optimizer steps.
        arrival: "none" (windows inside an episode) or "hold" (trips that reach their goal
            also give windows padded with the arrival at rest; see ``vdiff.data.windows``).
    """

    def __init__(self, path: str | Path, horizon: int, normalizer: str = "limits", batch_size: int = 32,
                 val_fraction: float = 0.05, seed: int = 0, num_workers: int = 0,
                 segmentation: str = "fixed_goal", maze: str | None = None,
                 batches_per_epoch: int | None = None, batches_multiple_of: int = 1,
                 arrival: str = "none") -> None:
        super().__init__()
        self.path, self.horizon, self.normalizer_kind = path, int(horizon), normalizer
        self.batch_size, self.val_fraction, self.seed = int(batch_size), float(val_fraction), int(seed)
        self.num_workers, self.segmentation, self.maze = int(num_workers), segmentation, maze
        self.batches_per_epoch = batches_per_epoch
        self.batches_multiple_of = int(batches_multiple_of)
        if arrival not in ARRIVALS:
            raise ValueError(f"unknown arrival {arrival!r}; choose from {ARRIVALS}")
        self.arrival = arrival
        self.normalizer: Normalizer | None = None
        self.train_set: WindowDataset | None = None
        self.val_set: WindowDataset | None = None

    # ------------------------------------------------------------------ setup

    def _goal_xy(self) -> tuple[float, float] | None:
        if self.segmentation != Segmentation.fixed_goal:
            return None
        from vdiff.data.io import infer_maze
        from vdiff.envs.maps import cell_center, get_maze

        maze = self.maze or infer_maze(self.path)
        if maze is None:
            raise ValueError(f"{self.path}: cannot tell the maze for segmentation='fixed_goal'; pass maze=")
        return cell_center(*get_maze(maze).goal_cell)

    def setup(self, stage: str | None = None) -> None:
        """Build everything once; later calls (Lightning calls it per stage) are no-ops."""
        if self.train_set is not None:
            return
        if self.maze is not None:  # a dataset of another maze would train silently
            from vdiff.data.io import DatasetError, infer_maze

            found = infer_maze(self.path)
            if found is not None and found != self.maze:
                raise DatasetError(self.path, f"a {found} dataset, but the run is maze={self.maze}")
        data = load_dataset(self.path, maze=self.maze)
        ends = segment_ends(data, self.segmentation, self._goal_xy())
        self.bounds = episode_bounds(ends)
        rows = transition_rows(data["observations"], data["actions"])  # [N, D] float64
        self.action_dim, self.obs_dim = data["actions"].shape[1], data["observations"].shape[1]
        windows = self._windows(data)  # [M, 3] (start, stop, episode)
        holds_window = np.bincount(windows[:, 2], minlength=len(self.bounds)) > 0
        self.train_episodes, self.val_episodes = split_episodes(self.bounds, self.horizon, self.val_fraction,
                                                                self.seed, holds_window)
        self.normalizer = build_normalizer(self.normalizer_kind, rows[_rows_of(self.bounds, self.train_episodes)])
        if self.arrival == Arrival.hold:  # one row at rest per episode, after the stream's rows
            rows = np.concatenate([rows, hold_rows(rows, self.bounds, self.action_dim)])
        flat = normalize_rows(rows, self.normalizer)  # [N (+ E), D] float32, shared by both splits
        del rows
        self.train_set = self._split(flat, windows, self.train_episodes)
        self.val_set = self._split(flat, windows, self.val_episodes)
        if len(self.train_set) == 0:
            raise ValueError(f"{self.path}: no episode is at least {self.horizon} steps long under "
                             f"segmentation={self.segmentation!r}; use a shorter horizon or another segmentation")
        log.info("%s: %d steps, %d episodes (%s, arrival %s), %d train / %d val windows of H=%d",
                 self.path, len(data["observations"]), len(self.bounds), self.segmentation, self.arrival,
                 len(self.train_set), len(self.val_set), self.horizon)

    def _windows(self, data: dict[str, np.ndarray]) -> np.ndarray:
        """``[M, 3]`` (start, stop, episode) of every window of the stream."""
        if self.arrival == Arrival.none:  # no trip pads: every episode gives its full windows only
            return arrival_windows(self.bounds, np.zeros(len(self.bounds), dtype=bool), self.horizon)
        if "goals" not in data:
            from vdiff.data.io import DatasetError

            raise DatasetError(self.path, "has no navigation goals (infos/goal), which data.arrival=hold "
                                          "needs to tell the trips that reached their goal")
        return arrival_windows(self.bounds, arrived(data["observations"], data["goals"], self.bounds),
                               self.horizon)

    def _split(self, flat: np.ndarray, windows: np.ndarray, episodes: np.ndarray) -> WindowDataset:
        chosen = windows[np.isin(windows[:, 2], episodes)]
        if self.arrival == Arrival.none:
            return WindowDataset(flat, chosen[:, 0], self.horizon)
        n_stream = len(flat) - len(self.bounds)  # the hold rows follow the stream's rows
        return WindowDataset(flat, chosen[:, 0], self.horizon, stops=chosen[:, 1],
                             holds=n_stream + chosen[:, 2])

    @property
    def transition_dim(self) -> int:
        return self.action_dim + self.obs_dim

    # ------------------------------------------------------------------ loaders

    def _loader(self, dataset: WindowDataset, sampler: Any) -> DataLoader:
        # batch_size=None: the sampler yields whole index batches and the dataset gathers
        # them with one fancy index, so there is no per-item collation.
        return DataLoader(dataset, batch_size=None, sampler=sampler, num_workers=self.num_workers,
                          persistent_workers=self.num_workers > 0)

    def train_dataloader(self) -> DataLoader:
        if self.train_set is None:
            self.setup("fit")
        n_batches = self.batches_per_epoch or -(-len(self.train_set) // self.batch_size)
        n_batches = -(-n_batches // self.batches_multiple_of) * self.batches_multiple_of
        return self._loader(self.train_set, RandomBatchSampler(len(self.train_set), self.batch_size,
                                                               n_batches, self.seed))

    def val_dataloader(self) -> DataLoader | list:
        if self.val_set is None:
            self.setup("fit")
        if len(self.val_set) == 0:
            return []
        return self._loader(self.val_set, FixedBatchSampler(len(self.val_set), self.batch_size, self.seed))

    # ------------------------------------------------------------------ checkpoints

    def state_dict(self) -> dict[str, Any]:
        """Saved in Lightning checkpoints: enough to rebuild the normalizer without data."""
        if self.normalizer is None:
            return {}
        return {"normalizer_kind": self.normalizer_kind, "normalizer": self.normalizer.state_dict()}
