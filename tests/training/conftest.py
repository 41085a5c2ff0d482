"""The dataset the training tests share."""

from __future__ import annotations

import os
from pathlib import Path

import pytest


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory) -> Path:
    """One small generated dataset shared by the training tests (made on first use)."""
    path = tmp_path_factory.mktemp("data")
    os.environ["VDIFF_DATA_DIR"] = str(path)
    return path
