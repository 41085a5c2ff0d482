"""Minari ``D4RL/pointmaze/*`` datasets, read with h5py (the ``minari`` package is not
needed) and converted into one D4RL-frame stream.

Minari's HDF5 storage (``<dataset>/data/main_data.hdf5``) holds one group per episode,
``episode_<k>``, with ``observations/{observation [T+1, 4], desired_goal [T+1, 2],
achieved_goal}``, ``actions [T, 2]``, ``rewards``, ``terminations``, ``truncations`` ``[T]``.
Its pointmaze datasets were recorded like D4RL's: one continuing run, an episode cut
(truncation) each time the random goal is reached, so episode k+1 starts where episode k
ended. We keep the first T observations of each episode, mark its last row a timeout, and
flag a reset only where the next episode does not start at the previous one's final state.

Positions, velocities, actions and goals are in gymnasium-robotics' centred frame
(x = column, y = up); ``vdiff.envs.frame.MazeFrame`` maps them into D4RL's qpos frame.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import h5py
import numpy as np

from vdiff.data.hdf5 import DatasetError, check_kind
from vdiff.data.paths import infer_maze

MINARI_DIR_ENV = "MINARI_DATASETS_PATH"

_EPISODE = re.compile(r"episode_(\d+)$")
_MAIN_FILE = "main_data.hdf5"
# Tolerance for "episode k+1 starts at episode k's final state" (float32 storage).
_CONTINUITY_ATOL = 1e-5


def minari_root() -> Path:
    """Where Minari keeps local datasets: ``$MINARI_DATASETS_PATH`` or ``~/.minari/datasets``."""
    root = os.environ.get(MINARI_DIR_ENV)
    return Path(root) if root else Path.home() / ".minari" / "datasets"


def resolve_minari(path: str | Path) -> Path | None:
    """The ``main_data.hdf5`` behind a Minari dataset id or folder; None for a plain file."""
    p = Path(path)
    candidates = [p / "data" / _MAIN_FILE, p / _MAIN_FILE]
    if not p.is_absolute() and not p.exists():
        candidates.append(minari_root() / p / "data" / _MAIN_FILE)
    if p.is_file():
        return None
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    return None


def is_minari(f: h5py.File) -> bool:
    """A Minari storage file has only ``episode_<k>`` groups at its root."""
    keys = list(f.keys())
    return bool(keys) and all(_EPISODE.match(k) for k in keys)


def _episode_keys(f: h5py.File) -> list[str]:
    return sorted(f.keys(), key=lambda k: int(_EPISODE.match(k).group(1)))


def _read(group: h5py.Group, path: Path, key: str) -> np.ndarray:
    if key not in group:
        raise DatasetError(path, f"missing key '{group.name}/{key}'")
    return np.asarray(group[key][()])


def _read_episode(group: h5py.Group, path: Path) -> dict[str, np.ndarray]:
    """One episode's arrays, shapes checked, still in Minari's frame."""
    obs = _read(group, path, "observations/observation")
    goal = _read(group, path, "observations/desired_goal")
    actions = _read(group, path, "actions")
    t = actions.shape[0]
    expected = {"observations/observation": (obs, (t + 1, 4)), "observations/desired_goal": (goal, (t + 1, 2)),
                "actions": (actions, (t, 2))}
    for key, (arr, shape) in expected.items():
        if arr.shape != shape:
            raise DatasetError(path, f"'{group.name}/{key}' has shape {list(arr.shape)}, expected {list(shape)}")
        check_kind(path, f"{group.name}/{key}", arr)
    out = {"obs": obs, "goal": goal, "actions": actions}
    for key in ("rewards", "terminations", "truncations"):
        arr = _read(group, path, key)
        if arr.shape != (t,):
            raise DatasetError(path, f"'{group.name}/{key}' has shape {list(arr.shape)}, expected [{t}]")
        check_kind(path, f"{group.name}/{key}", arr)
        out[key] = arr
    return out


def load_minari(path: str | Path, maze: str | None = None) -> dict[str, np.ndarray]:
    """A Minari pointmaze ``main_data.hdf5`` -> the flat D4RL-frame stream of ``load_dataset``."""
    from vdiff.envs.frame import MazeFrame
    from vdiff.envs.maps import get_maze

    path = Path(path)
    maze = maze or infer_maze(path)
    if maze is None:
        raise DatasetError(path, "cannot tell which maze this Minari dataset is; pass maze=")
    try:
        frame = MazeFrame.for_spec(get_maze(maze))
    except ValueError as err:
        raise DatasetError(path, str(err)) from None
    try:
        with h5py.File(path, "r") as f:
            if not is_minari(f):
                raise DatasetError(path, "not a Minari storage file (no episode_<k> groups)")
            episodes = [_read_episode(f[k], path) for k in _episode_keys(f)]
    except OSError as err:
        raise DatasetError(path, f"not a readable HDF5 file ({err})") from None
    episodes = [ep for ep in episodes if ep["actions"].shape[0] > 0]
    if not episodes:
        raise DatasetError(path, "the dataset has no steps")

    obs = np.concatenate([ep["obs"][:-1] for ep in episodes]).astype(np.float64)
    goals = np.concatenate([ep["goal"][:-1] for ep in episodes]).astype(np.float64)
    actions = np.concatenate([ep["actions"] for ep in episodes]).astype(np.float64)
    lengths = np.array([ep["actions"].shape[0] for ep in episodes])
    last_rows = np.cumsum(lengths) - 1
    n = int(lengths.sum())
    timeouts = np.zeros(n, dtype=bool)
    timeouts[last_rows] = True
    resets = np.zeros(n, dtype=bool)
    for k in range(len(episodes) - 1):
        resets[last_rows[k]] = not np.allclose(episodes[k]["obs"][-1], episodes[k + 1]["obs"][0],
                                               atol=_CONTINUITY_ATOL)
    observations = np.concatenate([frame.pos_from_sim(obs[:, :2]), frame.vec_from_sim(obs[:, 2:])], axis=1)
    data = {
        "observations": observations.astype(np.float32),
        "actions": frame.vec_from_sim(actions).astype(np.float32),
        "rewards": np.concatenate([ep["rewards"] for ep in episodes]).astype(np.float32),
        "terminals": np.concatenate([ep["terminations"] for ep in episodes]).astype(bool),
        "timeouts": timeouts,
        "resets": resets,
        "goals": frame.pos_from_sim(goals).astype(np.float32),
    }
    for key in ("observations", "actions", "goals"):
        if not np.isfinite(data[key]).all():
            raise DatasetError(path, f"{key!r} contains NaN/inf values")
    return data
