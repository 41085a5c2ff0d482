"""Minari ``D4RL/pointmaze/*`` datasets, converted into one D4RL-frame stream.

With the ``minari`` extra installed (``pip install -e '.[minari]'``) a dataset folder is read
through Minari itself (``minari.MinariDataset``), so every storage format Minari writes
(HDF5, Arrow) loads; without it, and for a bare ``main_data.hdf5``, our h5py reader of
Minari's HDF5 storage does (an Arrow dataset then asks for the extra, in one line).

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

from vdiff.data.errors import DatasetError, check_kind
from vdiff.data.paths import maze_from_name

MINARI_DIR_ENV = "MINARI_DATASETS_PATH"

_EPISODE = re.compile(r"episode_(\d+)$")
_MAIN_FILE = "main_data.hdf5"
_METADATA = "metadata.json"  # written by Minari beside its storage, whatever the format
# Tolerance for "episode k+1 starts at episode k's final state" (float32 storage).
_CONTINUITY_ATOL = 1e-5


def minari_root() -> Path:
    """Where Minari keeps local datasets: ``$MINARI_DATASETS_PATH`` or ``~/.minari/datasets``."""
    root = os.environ.get(MINARI_DIR_ENV)
    return Path(root) if root else Path.home() / ".minari" / "datasets"


def resolve_minari(path: str | Path) -> Path | None:
    """What holds a Minari dataset named by an id or a folder: its ``data`` folder (the one
    with Minari's ``metadata.json``), else its ``main_data.hdf5``; None for a plain file."""
    p = Path(path)
    if p.is_file():
        return None
    folders = [p / "data", p]
    if not p.is_absolute() and not p.exists():
        folders.insert(0, minari_root() / p / "data")
    for folder in folders:
        if (folder / _METADATA).is_file():
            return folder
    for folder in folders:
        if (folder / _MAIN_FILE).is_file():
            return folder / _MAIN_FILE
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
    """One episode of Minari's HDF5 storage, read with h5py (``_checked_episode``)."""
    return _checked_episode(lambda key: _read(group, path, key), path, group.name)


def _checked_episode(read, path: Path, name: str) -> dict[str, np.ndarray]:
    """One episode's arrays (Minari's keys, Minari's frame; ``read(key)`` gives one), shapes
    and types checked in the order read."""
    obs, goal, actions = (read(k) for k in ("observations/observation", "observations/desired_goal", "actions"))
    t = actions.shape[0]
    expected = {"observations/observation": (obs, (t + 1, 4)), "observations/desired_goal": (goal, (t + 1, 2)),
                "actions": (actions, (t, 2))}
    for key, (arr, shape) in expected.items():
        if arr.shape != shape:
            raise DatasetError(path, f"'{name}/{key}' has shape {list(arr.shape)}, expected {list(shape)}")
        check_kind(path, f"{name}/{key}", arr)
    out = {"obs": obs, "goal": goal, "actions": actions}
    for key in ("rewards", "terminations", "truncations"):
        arr = read(key)
        if arr.shape != (t,):
            raise DatasetError(path, f"'{name}/{key}' has shape {list(arr.shape)}, expected [{t}]")
        check_kind(path, f"{name}/{key}", arr)
        out[key] = arr
    return out


def _episodes_from_hdf5(path: Path) -> list[dict[str, np.ndarray]]:
    try:
        with h5py.File(path, "r") as f:
            if not is_minari(f):
                raise DatasetError(path, "not a Minari storage file (no episode_<k> groups)")
            return [_read_episode(f[k], path) for k in _episode_keys(f)]
    except OSError as err:
        raise DatasetError(path, f"not a readable HDF5 file ({err})") from None


def _episodes_from_minari(folder: Path) -> list[dict[str, np.ndarray]]:
    """Every episode of the Minari dataset in ``folder`` (its ``data`` folder), read by Minari;
    where Minari is missing or refuses it (a version it does not support, say), its HDF5
    storage is read by our h5py reader, and only when that fails too is it an error."""
    try:
        import minari

        dataset = minari.MinariDataset(folder)
        episodes = list(dataset.iterate_episodes())
    except Exception as err:  # not installed, or Minari raises many kinds for a dataset
        if (folder / _MAIN_FILE).is_file():
            return _episodes_from_hdf5(folder / _MAIN_FILE)
        if isinstance(err, ImportError):
            raise DatasetError(folder, "not a readable Minari dataset: no main_data.hdf5 (an "
                                       "Arrow dataset needs the minari extra: pip install -e "
                                       "'.[minari]')") from None
        raise DatasetError(folder, f"Minari cannot read it ({type(err).__name__}: "
                                   f"{str(err) or 'no message'})") from None
    out = []
    for ep in episodes:
        if not isinstance(ep.observations, dict) or not {"observation", "desired_goal"} <= set(ep.observations):
            raise DatasetError(folder, "not a pointmaze dataset: its observations have no "
                                       "'observation' and 'desired_goal'")
        arrays = {"observations/observation": np.asarray(ep.observations["observation"]),
                  "observations/desired_goal": np.asarray(ep.observations["desired_goal"]),
                  "actions": np.asarray(ep.actions), "rewards": np.asarray(ep.rewards),
                  "terminations": np.asarray(ep.terminations), "truncations": np.asarray(ep.truncations)}
        out.append(_checked_episode(arrays.__getitem__, folder, f"episode_{ep.id}"))
    return out


def load_minari(path: str | Path, maze: str | None = None) -> dict[str, np.ndarray]:
    """A Minari pointmaze dataset (its ``data`` folder, read by Minari when installed, or a
    ``main_data.hdf5``) -> the flat D4RL-frame stream of ``load_dataset``."""
    from vdiff.envs.frame import MazeFrame
    from vdiff.envs.maps import get_maze

    path = Path(path)
    maze = maze or maze_from_name(path)
    if maze is None:
        raise DatasetError(path, "cannot tell which maze this Minari dataset is; pass maze=")
    try:
        frame = MazeFrame.for_spec(get_maze(maze))
    except ValueError as err:
        raise DatasetError(path, str(err)) from None
    episodes = _episodes_from_minari(path) if path.is_dir() else _episodes_from_hdf5(path)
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
