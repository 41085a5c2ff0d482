"""Fixtures for the data tests: synthetic streams (no simulator) and one small generated
U-Maze dataset shared by the whole session."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

GENERATED_STEPS = 20_000


def synthetic_layout(n: int = 600, seed: int = 0, every: int = 37) -> dict[str, np.ndarray]:
    """Arrays in D4RL's layout (exact dtypes) with a timeout every ``every`` steps."""
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n, 4)).astype(np.float32)
    timeouts = np.zeros(n, dtype=bool)
    timeouts[every - 1::every] = True
    return {
        "observations": obs,
        "actions": rng.uniform(-1, 1, size=(n, 2)).astype(np.float32),
        "rewards": (rng.uniform(size=n) < 0.1).astype(np.float32),
        "terminals": np.zeros(n, dtype=bool),
        "timeouts": timeouts,
        "infos/goal": rng.normal(size=(n, 2)).astype(np.float32),
        "infos/qpos": np.ascontiguousarray(obs[:, :2]),
        "infos/qvel": np.ascontiguousarray(obs[:, 2:]),
    }


@pytest.fixture
def layout() -> dict[str, np.ndarray]:
    return synthetic_layout()


@pytest.fixture
def make_layout():
    """The synthetic-layout factory itself (tests import nothing from conftest)."""
    return synthetic_layout


@pytest.fixture(scope="session")
def umaze_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 20,000-step U-Maze dataset made with D4RL's procedure (about 1-2 s)."""
    from vdiff.data.generate import generate_dataset

    out = tmp_path_factory.mktemp("data") / "maze2d-umaze-v1.hdf5"
    return generate_dataset("umaze", steps=GENERATED_STEPS, seed=0, out=out, progress=False)
