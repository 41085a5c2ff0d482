"""What every dataset reader refuses, in one place below the readers: ``DatasetError`` (a file
that cannot be used, named with its problem) and ``check_kind`` (an array of the wrong type)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: Keys whose values are flags: bool, or integers holding only 0 and 1 (D4RL's own files).
FLAG_KEYS = frozenset({"terminals", "timeouts", "terminations", "truncations"})


class DatasetError(ValueError):
    """A dataset file that cannot be used; the message names the file and the problem."""

    def __init__(self, path: str | Path, problem: str) -> None:
        super().__init__(f"{path}: {problem}")
        self.path, self.problem = str(path), problem


def check_kind(path: Path, key: str, arr: np.ndarray) -> None:
    """Refuse an array whose type says it is not what ``key`` holds: measured quantities
    must be floating point (integer observations or boolean actions would train after a
    silent cast), flags bool or 0/1 integers."""
    name = key.rsplit("/", 1)[-1]
    if name in FLAG_KEYS:
        if arr.dtype.kind == "b":
            return
        if arr.dtype.kind in "iu" and np.isin(arr, (0, 1)).all():
            return
        raise DatasetError(path, f"{key!r} holds {arr.dtype} values, expected flags (bool, or 0/1 integers)")
    if arr.dtype.kind != "f":
        raise DatasetError(path, f"{key!r} holds {arr.dtype} values, expected floating point")
