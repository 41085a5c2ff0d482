"""Files that appear complete or not at all.

Every file a later run trusts (checkpoints, released models, result records, eval histories,
cache entries) is written through ``atomic_path``: the bytes go to a hidden temporary name in
the same folder (unique per process, so two writers never share it) and ``os.replace`` moves
it into place, which is atomic on one filesystem. A crash removes the temporary file; a kill -9
can leave one behind, under a name no reader looks for (``*.tmp``), which the next run's
clean-up removes.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path


def temporary_name(path: Path) -> Path:
    """The hidden ``.<name>.<pid>.tmp`` beside ``path``."""
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path to write; on a clean exit it becomes ``path`` (folders made)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_name(path)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(path: str | Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def remove_leftovers(folder: Path) -> list[Path]:
    """Delete the temporary files a killed writer left in ``folder``; returns them."""
    found = sorted(folder.glob("*.tmp")) if folder.is_dir() else []
    for leftover in found:
        leftover.unlink(missing_ok=True)
    return found


def writable_file(path: str | os.PathLike, what: str) -> Path:
    """``path`` as a file this process can write, checked before any work: its folder is
    made, and a path under a file, naming a folder, or in a folder that cannot be written
    raises one line naming ``what``."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{what} {path}: is a directory, expected a file path")
    writable_dir(path.parent, what)
    return path


def writable_dir(path: str | os.PathLike, what: str) -> Path:
    """``path`` as a folder this process can write in (made if missing), checked before work."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise ValueError(f"{what} {path}: a file stands where a folder is needed") from None
    except OSError as err:
        raise ValueError(f"{what} {path}: cannot create it ({err.strerror})") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise ValueError(f"{what} {path}: not writable")
    return path
