"""Where datasets live: ``$VDIFF_DATA_DIR`` (else ``./data``), D4RL's file names and sizes,
the maze a dataset's name says it is. Reads no file (the readers sit above it)."""

from __future__ import annotations

import os
import re
from pathlib import Path

DATA_DIR_ENV = "VDIFF_DATA_DIR"
#: D4RL's dataset sizes.
DEFAULT_STEPS = {"umaze": 1_000_000, "medium": 2_000_000, "large": 4_000_000}


def default_steps(maze: str) -> int:
    """D4RL's size for ``maze``: 1M (umaze), 2M (medium), 4M (large) steps."""
    from vdiff.envs.maps import get_maze

    return DEFAULT_STEPS[get_maze(maze).name]


def maze_from_name(path: str | Path) -> str | None:
    """The maze a dataset's path names (``maze2d-umaze-v1.hdf5``, ``D4RL/pointmaze/umaze-v2``),
    else None."""
    match = re.search(r"(?:maze2d|pointmaze)[-/_](umaze|medium|large)", str(path))
    return match.group(1) if match else None


def default_dataset_path(maze: str, steps: int | None = None, seed: int = 0) -> Path:
    """``$VDIFF_DATA_DIR/maze2d-<maze>-v1.hdf5`` (or ``./data/...`` when the variable is
    unset) for D4RL's default size and seed 0; other sizes and seeds get their own file,
    ``maze2d-<maze>-v1-<steps>steps-seed<seed>.hdf5``, so a small test dataset never takes
    the place of the full one."""
    from vdiff.envs.maps import get_maze

    spec = get_maze(maze)
    root = os.environ.get(DATA_DIR_ENV)
    base = Path(root) if root else Path.cwd() / "data"
    steps = default_steps(spec.name) if steps is None else int(steps)
    if steps == default_steps(spec.name) and seed == 0:
        return base / f"{spec.env_id}.hdf5"
    return base / f"{spec.env_id}-{steps}steps-seed{seed}.hdf5"
