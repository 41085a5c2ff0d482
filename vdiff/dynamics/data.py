"""Transitions ``(s_t, a_t, s_t+1)`` of a Maze2D stream, never across an episode end.

The stream is cut into episodes (``segmentation``, see ``vdiff.data.windows``) and the
episodes split into train / validation under ``seed``, as the planners' datamodule does; a
transition belongs to the episode of its first row and exists only when the next row is in
the same episode. Validation episodes are drawn among those long enough for one open-loop
rollout window, so the multi-step metrics have held-out data.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from vdiff.data.datamodule import split_episodes
from vdiff.data.io import load_dataset
from vdiff.data.windows import FixedBatchSampler, RandomBatchSampler, episode_bounds, segment_ends


@dataclass
class Transitions:
    """Raw float64 arrays of one split, plus the episodes they come from."""

    states: np.ndarray  # [M, S]
    actions: np.ndarray  # [M, A]
    next_states: np.ndarray  # [M, S]
    bounds: np.ndarray  # [E, 2] the split's episodes (stream row ranges)

    def tensors(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        return (torch.from_numpy(self.states), torch.from_numpy(self.actions),
                torch.from_numpy(self.next_states))


def episode_transitions(observations: np.ndarray, actions: np.ndarray,
                        bounds: np.ndarray) -> Transitions:
    """The transitions inside the episodes ``bounds`` ([E, 2] half-open row ranges)."""
    bounds = np.asarray(bounds, dtype=np.int64).reshape(-1, 2)
    rows = [np.arange(a, b - 1) for a, b in bounds if b - a >= 2]
    t = np.concatenate(rows) if rows else np.zeros(0, dtype=np.int64)
    obs = np.asarray(observations, dtype=np.float64)
    return Transitions(obs[t], np.asarray(actions, dtype=np.float64)[t], obs[t + 1], bounds)


def load_transitions(path: str | Path, segmentation: str, val_fraction: float, seed: int,
                     min_val_length: int, maze: str | None = None
                     ) -> tuple[Transitions, Transitions, dict, dict]:
    """(train, val, identity, stream): the dataset's transitions split by episode;
    ``identity`` names the file (its content hash, maze, size) for the model's metadata;
    ``stream`` is the loaded dataset (``load_dataset``)."""
    from vdiff.data.io import read_attrs

    data = load_dataset(path, maze=maze)
    bounds = episode_bounds(segment_ends(data, segmentation))
    train_ep, val_ep = split_episodes(bounds, min_val_length, val_fraction, seed)
    obs, act = data["observations"], data["actions"]
    try:
        attrs = read_attrs(path)
    except (OSError, ValueError):  # a Minari folder or a foreign file: no attributes
        attrs = {}
    identity = {"path": str(path), "maze": attrs.get("maze", maze), "steps": int(len(obs)),
                "content_sha256": attrs.get("content_sha256"), "segmentation": segmentation,
                "episodes": int(len(bounds)), "val_episodes": int(len(val_ep))}
    return (episode_transitions(obs, act, bounds[train_ep]),
            episode_transitions(obs, act, bounds[val_ep]), identity, data)


class TransitionDataset(Dataset):
    """``ds[index array] -> {"state", "action", "target"}`` float32 batches (one gather)."""

    def __init__(self, states: torch.Tensor, actions: torch.Tensor, targets: torch.Tensor) -> None:
        self.states, self.actions, self.targets = states.float(), actions.float(), targets.float()

    def __len__(self) -> int:
        return len(self.states)

    def __getitem__(self, index) -> dict[str, torch.Tensor]:
        idx = torch.as_tensor(np.asarray(index, dtype=np.int64))
        return {"state": self.states[idx], "action": self.actions[idx],
                "target": self.targets[idx]}


class TransitionDataModule(L.LightningDataModule):
    """Random training batches (with replacement; training runs by steps) and fixed
    validation batches of two ``TransitionDataset``s."""

    def __init__(self, train: TransitionDataset, val: TransitionDataset, batch_size: int,
                 seed: int = 0, batches_per_epoch: int = 1000) -> None:
        super().__init__()
        self.train_set, self.val_set = train, val
        self.batch_size, self.seed, self.batches_per_epoch = batch_size, seed, batches_per_epoch

    def train_dataloader(self) -> DataLoader:
        sampler = RandomBatchSampler(len(self.train_set), self.batch_size,
                                     self.batches_per_epoch, self.seed)
        return DataLoader(self.train_set, batch_size=None, sampler=sampler)

    def val_dataloader(self) -> DataLoader | list:
        if len(self.val_set) == 0:
            return []
        return DataLoader(self.val_set, batch_size=None,
                          sampler=FixedBatchSampler(len(self.val_set), self.batch_size, self.seed))
