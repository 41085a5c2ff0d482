"""Fixtures for the baseline tests: small generated Maze2D datasets, one per maze, made
once per session under a temporary ``VDIFF_DATA_DIR`` (the smoke budget's 20k steps)."""

from __future__ import annotations

import pytest

SMOKE_STEPS = 20_000


@pytest.fixture(scope="session")
def data_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("baseline-data")


@pytest.fixture(scope="session")
def smoke_dataset(data_dir):
    """maze -> path of a generated 20k-step dataset (made on first use)."""
    from vdiff.data.generate import generate_dataset

    made: dict[str, object] = {}

    def get(maze: str):
        if maze not in made:
            out = data_dir / f"maze2d-{maze}-v1-{SMOKE_STEPS}steps-seed0.hdf5"
            made[maze] = generate_dataset(maze, steps=SMOKE_STEPS, seed=0, out=out, progress=False)
        return made[maze]

    return get
