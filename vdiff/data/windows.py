"""Horizon-H windows over a flat stream, never crossing an episode boundary.

Storage is flat: one ``[N, D]`` float32 array of normalized ``[action, state]`` rows for the
whole stream plus an int64 array of window start offsets. A window is the slice
``rows[s : s + H]``; nothing is padded to the longest episode, so memory grows with N.

Where the stream is cut into episodes is a choice (``segmentation``):

- ``"fixed_goal"`` (Diffuser's ``maze2d_set_terminals``, its Maze2D default): an episode ends
  at step t when the agent is within 0.5 of the maze's fixed evaluation goal at t and not at
  t + 1. Segments span many of the stream's random goals (hundreds to thousands of steps),
  long enough for Diffuser's horizons (128 / 256 / 384).
- ``"timeouts"``: the file's own ``timeouts`` flags. In D4RL's maze2d files (and ours)
  these mark every step where the random navigation goal was reached or its
  ``max_episode_steps`` budget ran out, so segments are short (~80 steps on U-Maze).
- ``"none"``: the whole stream is one episode.

Arrivals (``arrival="hold"``, with ``"timeouts"``): every trip that ends at its navigation
goal also yields the windows that run past its end, padded after the arrival with the arrival
position at rest (zero velocity, zero action). The expert never stops at a goal, so without
them every window is a trip that lasts the whole horizon, and a plan conditioned on the goal
at row H - 1 arrives near row H - 1 whatever the distance; with them the data holds trips of
every length that end at rest, which is what a goal-reaching plan is.

Every mode also cuts at ``terminals`` (always False in Maze2D) and ``resets`` (physical
discontinuities, e.g. between Minari episodes recorded across an env reset).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence

import numpy as np
import torch
from torch.utils.data import Dataset, Sampler

from vdiff.config.choices import Segmentation
from vdiff.config.schema import SEGMENTATIONS
from vdiff.data.normalizers import Normalizer, build_normalizer

# The generator's (and D4RL's) "goal reached" test on the recorded observation.
ARRIVAL_RADIUS = 0.5

# Diffuser's maze2d_set_terminals uses a strict "< 0.5" distance to the fixed goal.
FIXED_GOAL_THRESHOLD = 0.5


def episode_bounds(ends: np.ndarray) -> np.ndarray:
    """``ends [N] bool`` (True on the last row of an episode) -> ``[E, 2]`` int64
    ``(start, stop)`` half-open row ranges covering the stream. The final row always closes
    an episode, so a stream that does not end on a flag keeps its tail."""
    flags = np.asarray(ends, dtype=bool).reshape(-1)
    n = flags.shape[0]
    if n == 0:
        return np.zeros((0, 2), dtype=np.int64)
    stops = np.flatnonzero(flags[:-1]) + 1
    stops = np.append(stops, n).astype(np.int64)
    starts = np.concatenate([[0], stops[:-1]]).astype(np.int64)
    return np.stack([starts, stops], axis=1)


def window_index(bounds: np.ndarray, horizon: int) -> np.ndarray:
    """``[E, 2]`` episode ranges -> ``[M, 2]`` int64 ``(start, stop)`` of every horizon-H
    window inside one episode (``stop = start + H``). Episodes shorter than H contribute
    none. Unlike Diffuser's ``make_indices`` the last valid start is included."""
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    bounds = np.asarray(bounds, dtype=np.int64).reshape(-1, 2)
    counts = np.maximum(bounds[:, 1] - bounds[:, 0] - horizon + 1, 0)
    total = int(counts.sum())
    # Vectorised ranges: each window's start is its episode start plus its rank within it.
    first = np.repeat(bounds[:, 0], counts)
    offset_in_episode = np.arange(total, dtype=np.int64) - np.repeat(np.cumsum(counts) - counts, counts)
    starts = first + offset_in_episode
    return np.stack([starts, starts + horizon], axis=1)


def arrived(observations: np.ndarray, goals: np.ndarray, bounds: np.ndarray,
            radius: float = ARRIVAL_RADIUS) -> np.ndarray:
    """``[E] bool``: episode e ends within ``radius`` of the goal its last row pursues (a trip
    that reached its goal, not one cut by the goal's step budget or the stream's end)."""
    last = np.asarray(bounds, dtype=np.int64).reshape(-1, 2)[:, 1] - 1
    xy = np.asarray(observations)[last, :2].astype(np.float64)
    return np.linalg.norm(xy - np.asarray(goals)[last, :2], axis=-1) <= radius


def arrival_windows(bounds: np.ndarray, reached: np.ndarray, horizon: int) -> np.ndarray:
    """``[M, 3]`` int64 ``(start, stop, episode)``: the rows ``start:stop`` of a window come
    from the stream and its remaining ``start + H - stop`` rows hold episode ``episode``'s
    arrival (``hold_rows``). A trip that reached its goal gives a window at every one of its
    rows (the ones near its end mostly hold); any other episode only its full windows."""
    bounds = np.asarray(bounds, dtype=np.int64).reshape(-1, 2)
    reached = np.asarray(reached, dtype=bool).reshape(-1)
    lengths = bounds[:, 1] - bounds[:, 0]
    counts = np.where(reached, lengths, np.maximum(lengths - horizon + 1, 0))
    episode = np.repeat(np.arange(len(bounds), dtype=np.int64), counts)
    rank = np.arange(int(counts.sum()), dtype=np.int64) - np.repeat(np.cumsum(counts) - counts, counts)
    starts = bounds[episode, 0] + rank
    stops = np.minimum(starts + horizon, bounds[episode, 1])
    return np.stack([starts, stops, episode], axis=1)


def hold_rows(rows: np.ndarray, bounds: np.ndarray, action_dim: int) -> np.ndarray:
    """``[E, D]``: each episode's last ``[action, state]`` row at rest: zero action, Maze2D's
    velocity (observation entries 2 and 3 of ``[x, y, vx, vy]``) zero, the position kept."""
    last = np.asarray(bounds, dtype=np.int64).reshape(-1, 2)[:, 1] - 1
    held = np.array(np.asarray(rows)[last], dtype=np.float64)
    held[:, :action_dim] = 0.0
    held[:, action_dim + 2:action_dim + 4] = 0.0
    return held


def fixed_goal_ends(observations: np.ndarray, goal_xy: Sequence[float] | np.ndarray,
                    threshold: float = FIXED_GOAL_THRESHOLD) -> np.ndarray:
    """Diffuser's ``maze2d_set_terminals``: True at t iff the agent is within ``threshold``
    of ``goal_xy`` at t and not at t + 1 (the moment it leaves the evaluation goal)."""
    xy = np.asarray(observations)[:, :2]
    at_goal = np.linalg.norm(xy - np.asarray(goal_xy, dtype=xy.dtype), axis=-1) < threshold
    ends = np.zeros(xy.shape[0], dtype=bool)
    ends[:-1] = at_goal[:-1] & ~at_goal[1:]
    return ends


def segment_ends(data: Mapping[str, np.ndarray], segmentation: str = "fixed_goal",
                 goal_xy: Sequence[float] | np.ndarray | None = None) -> np.ndarray:
    """Episode-end flags ``[N] bool`` for a loaded stream under one of ``SEGMENTATIONS``."""
    n = data["observations"].shape[0]
    ends = np.zeros(n, dtype=bool)
    for key in ("terminals", "resets"):
        if key in data:
            ends |= np.asarray(data[key], dtype=bool)
    if segmentation == Segmentation.timeouts:
        ends |= np.asarray(data["timeouts"], dtype=bool)
    elif segmentation == Segmentation.fixed_goal:
        if goal_xy is None:
            raise ValueError("segmentation='fixed_goal' needs the maze's goal_xy")
        ends |= fixed_goal_ends(data["observations"], goal_xy)
    elif segmentation != Segmentation.none:
        raise ValueError(f"unknown segmentation {segmentation!r}; choose from {SEGMENTATIONS}")
    return ends


def transition_rows(observations: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """Diffuser's row layout ``[action, state]``: ``[N, A + O]`` float64 (normalize, then
    store as float32)."""
    obs = np.asarray(observations, dtype=np.float64)
    act = np.asarray(actions, dtype=np.float64)
    if obs.shape[0] != act.shape[0]:
        raise ValueError(f"observations ({obs.shape[0]}) and actions ({act.shape[0]}) differ in length")
    return np.concatenate([act, obs], axis=1)


def normalize_rows(rows: np.ndarray, normalizer: Normalizer) -> np.ndarray:
    """Normalize ``[N, D]`` rows once, in float64, and keep them as contiguous float32:
    every window is then a plain slice."""
    out = normalizer.normalize(torch.from_numpy(np.asarray(rows, dtype=np.float64)))
    return np.ascontiguousarray(out.numpy(), dtype=np.float32)


class WindowDataset(Dataset):
    """Horizon-H windows of a preprocessed, normalized ``rows [N, D]`` float32 array.

    ``ds[i] -> {"x": [H, D]}``; ``ds[indices] -> {"x": [B, H, D]}`` with one fancy index, so
    a batch sampler that yields index arrays skips per-item collation entirely.

    Padded windows (``arrival_windows``): ``stops [M]`` ends each window's stream rows and
    ``holds [M]`` is the row (of ``rows``) repeated from there to the window's end.
    """

    def __init__(self, rows: np.ndarray, starts: np.ndarray, horizon: int,
                 stops: np.ndarray | None = None, holds: np.ndarray | None = None) -> None:
        self.rows = np.ascontiguousarray(rows, dtype=np.float32)
        self.starts = np.ascontiguousarray(starts, dtype=np.int64).reshape(-1)
        self.horizon = int(horizon)
        self._steps = np.arange(self.horizon, dtype=np.int64)
        if (stops is None) != (holds is None):
            raise ValueError("padded windows need both stops and holds")
        self.stops = None if stops is None else np.ascontiguousarray(stops, dtype=np.int64).reshape(-1)
        self.holds = None if holds is None else np.ascontiguousarray(holds, dtype=np.int64).reshape(-1)
        if self.stops is None:
            ends = self.starts + self.horizon
        else:
            if not (self.stops.shape == self.holds.shape == self.starts.shape):
                raise ValueError("starts, stops and holds differ in length")
            if self.starts.size and (np.any(self.stops <= self.starts) or self.holds.min() < 0
                                     or self.holds.max() >= len(self.rows)):
                raise ValueError("a padded window has no stream row, or its hold row is outside the rows array")
            ends = self.stops
        if self.starts.size and (self.starts.min() < 0 or ends.max() > len(self.rows)
                                 or np.any(ends > self.starts + self.horizon)):
            raise ValueError("window starts fall outside the rows array")

    def __len__(self) -> int:
        return int(self.starts.shape[0])

    def __getitem__(self, index: int | Sequence[int] | np.ndarray | torch.Tensor) -> dict[str, torch.Tensor]:
        if isinstance(index, (int, np.integer)):
            return {"x": self[np.array([index])]["x"][0]}
        idx = np.asarray(index, dtype=np.int64)
        gather = self.starts[idx][:, None] + self._steps  # [B, H]
        if self.stops is not None:
            gather = np.where(gather < self.stops[idx][:, None], gather, self.holds[idx][:, None])
        return {"x": torch.from_numpy(self.rows[gather])}  # [B, H, D]


class SequenceDataset(WindowDataset):
    """Windows of ``[action, state]`` rows straight from raw stream arrays (all episodes).

    ``timeouts [N] bool`` are the episode ends (see ``segment_ends`` to derive them);
    ``normalizer`` is a fitted ``Normalizer`` or a kind ("limits", "gaussian") to fit here.
    """

    def __init__(self, observations: np.ndarray, actions: np.ndarray, timeouts: np.ndarray,
                 horizon: int, normalizer: Normalizer | str = "limits") -> None:
        rows = transition_rows(observations, actions)
        if isinstance(normalizer, str):
            normalizer = build_normalizer(normalizer, rows)
        self.normalizer = normalizer
        self.action_dim = int(np.asarray(actions).shape[1])
        self.obs_dim = int(np.asarray(observations).shape[1])
        self.bounds = episode_bounds(timeouts)
        super().__init__(normalize_rows(rows, normalizer), window_index(self.bounds, horizon)[:, 0], horizon)


class RandomBatchSampler(Sampler[np.ndarray]):
    """Batches of window indices drawn uniformly *with replacement* (Diffuser samples random
    windows; training runs by steps, so an "epoch" is just ``num_batches`` draws).

    Epoch e uses the generator seeded by ``(seed, e)``: reproducible and independent of how
    many workers consume the batches.
    """

    def __init__(self, num_items: int, batch_size: int, num_batches: int, seed: int = 0) -> None:
        if num_items < 1:
            raise ValueError("cannot sample batches from an empty dataset")
        self.num_items, self.batch_size, self.num_batches = int(num_items), int(batch_size), int(num_batches)
        self.seed = int(seed)
        self.epoch = 0

    def __len__(self) -> int:
        return self.num_batches

    def __iter__(self) -> Iterator[np.ndarray]:
        rng = np.random.default_rng([self.seed, self.epoch])
        self.epoch += 1
        for _ in range(self.num_batches):
            yield rng.integers(0, self.num_items, size=self.batch_size, dtype=np.int64)


class FixedBatchSampler(Sampler[np.ndarray]):
    """The same batches every epoch: consecutive slices of one seeded permutation, so any
    prefix (e.g. Lightning's ``limit_val_batches``) is a spread-out sample, not the first
    episode's overlapping windows."""

    def __init__(self, num_items: int, batch_size: int, seed: int = 0) -> None:
        self.order = np.random.default_rng(seed).permutation(int(num_items)).astype(np.int64)
        self.batch_size = int(batch_size)

    def __len__(self) -> int:
        return -(-len(self.order) // self.batch_size)

    def __iter__(self) -> Iterator[np.ndarray]:
        for i in range(0, len(self.order), self.batch_size):
            yield self.order[i:i + self.batch_size]
