"""Loading a Maze2D dataset whatever its format (ours, D4RL's, Minari's), and the default
dataset of a maze, generated when missing. The formats: ``hdf5`` (ours and D4RL's layout,
written atomically and validated), ``minari`` (Minari's episodes); where files live:
``paths``. Every reader returns one flat stream in D4RL's qpos frame (``hdf5``'s docstring
lists its keys).
"""

from __future__ import annotations

import contextlib
import logging
from pathlib import Path

import numpy as np

from vdiff.data.errors import DatasetError, check_kind  # noqa: F401 (imported from here by callers)
from vdiff.data.hdf5 import (  # noqa: F401 (the readers' names, imported from here by callers)
    HASH_ATTR,
    LAYOUT,
    _check_finite,
    _load_d4rl_layout,
    _open,
    content_hash,
    partial_path,
    read_attrs,
    remove_stale_partials,
    write_dataset,
)
from vdiff.data.paths import DATA_DIR_ENV, default_dataset_path, default_steps, maze_from_name  # noqa: F401

log = logging.getLogger("vdiff.data")


def load_dataset(path: str | Path, maze: str | None = None) -> dict[str, np.ndarray]:
    """Load one Maze2D stream (see the module docstring for the keys) from our file, a D4RL
    ``maze2d-*-v1.hdf5``, or a Minari ``D4RL/pointmaze/*`` dataset (a dataset id such as
    ``D4RL/pointmaze/umaze-v2``, its folder, or its ``main_data.hdf5``).

    ``maze`` is needed only for Minari data whose maze cannot be told from its path.
    Raises ``DatasetError`` naming the file and the problem.
    """
    from vdiff.data.minari import is_minari, load_minari, resolve_minari

    minari_file = resolve_minari(path)
    if minari_file is not None:
        return load_minari(minari_file, maze)
    path = Path(path)
    with _open(path) as f:
        if is_minari(f):
            return load_minari(path, maze)
        if "observations" not in f:
            raise DatasetError(path, "missing key 'observations' (neither a D4RL-layout nor a Minari file)")
        data = _load_d4rl_layout(path, f)
    _check_finite(path, data)
    return data


def infer_maze(path: str | Path) -> str | None:
    """The maze ("umaze", "medium", "large") of a dataset: our ``maze`` attribute, else the
    name in the path (``paths.maze_from_name``), else None."""
    if Path(path).is_file():
        with contextlib.suppress(DatasetError, OSError):
            maze = read_attrs(path).get("maze")
            if maze:
                return str(maze)
    return maze_from_name(path)


def ensure_dataset(maze: str, steps: int | None = None, seed: int = 0, progress: bool = True) -> Path:
    """The generated dataset of ``maze`` with ``steps`` (None: D4RL's 1M / 2M / 4M) and
    ``seed``, generated first (D4RL's procedure) when it does not exist yet."""
    path = default_dataset_path(maze, steps, seed)
    if path.exists():
        log.info("using dataset %s", path)
        return path
    from vdiff.data.generate import generate_dataset

    log.info("dataset %s is missing: generating it (maze %s, steps %s, seed %d)",
             path, maze, steps if steps is not None else "default", seed)
    return generate_dataset(maze, steps=steps, seed=seed, out=path, progress=progress)
