"""Files that appear complete or not at all.

Every file a later run trusts (checkpoints, released models, result records, eval histories,
cache entries) is written through ``atomic_path``: the bytes go to a hidden temporary name in
the same folder (unique per process, so two writers never share it) and ``os.replace`` moves
it into place, which is atomic on one filesystem. A crash removes the temporary file; a kill -9
can leave one behind, under a name no reader looks for (``*.tmp``; a dataset's ``*.partial``),
which the next write of the same file removes (``remove_stale``: the temporaries of writers
no longer running).
"""

from __future__ import annotations

import contextlib
import glob
import os
import re
from collections.abc import Iterator
from pathlib import Path


def temporary_name(path: Path, suffix: str = ".tmp", pid: int | None = None) -> Path:
    """The hidden ``.<name>.<pid><suffix>`` beside ``path`` (pid: this process's)."""
    return path.with_name(f".{path.name}.{os.getpid() if pid is None else pid}{suffix}")


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` runs on this machine."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def remove_stale(path: str | Path, suffix: str = ".tmp") -> list[Path]:
    """Remove the temporaries of ``path`` (``temporary_name``) that a killed writer left: those
    of a process that no longer runs, and one named by this process (its pid reused since).
    A writer still running keeps its file. Returns the removed paths."""
    path = Path(path)
    pattern = re.compile(rf"\.{re.escape(path.name)}\.(\d+){re.escape(suffix)}")
    removed = []
    for tmp in path.parent.glob(f".{glob.escape(path.name)}.*{glob.escape(suffix)}"):
        match = pattern.fullmatch(tmp.name)
        if match is None:
            continue
        pid = int(match.group(1))
        if pid == os.getpid() or not pid_alive(pid):
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
                removed.append(tmp)
    return removed


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path to write; on a clean exit it becomes ``path`` (folders made).
    A killed writer's temporary of the same path is removed first, so none accumulate."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale(path, suffix)
    tmp = temporary_name(path, suffix)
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


def existing_dir(path: str | os.PathLike, what: str) -> Path:
    """``path`` as a folder given as input (what a command reads from): one line naming
    ``what`` when it is missing or a file, instead of an empty result."""
    path = Path(path)
    if not path.is_dir():
        raise ValueError(f"{what} {path}: " + ("a file, not a folder" if path.exists()
                                               else "no such folder"))
    return path


def writable_file(path: str | os.PathLike, what: str) -> Path:
    """``path`` as a file this process can write, checked before any work (its folder is
    made when the file is written: a refused command leaves no folder behind); a path
    under a file, naming a folder, or in a folder that cannot be written raises one line
    naming ``what``."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{what} {path}: is a directory, expected a file path")
    writable_dir(path.parent, what, make=False)
    return path


def writable_dir(path: str | os.PathLike, what: str, make: bool = True) -> Path:
    """``path`` as a folder this process can write in, checked before work: made if missing,
    or with ``make=False`` only known to be makeable (its nearest existing folder writable),
    for whoever writes in it later to make, so that nothing is left when the work is
    refused afterwards."""
    path = Path(path)
    if not make:
        existing = next(p for p in (path, *path.parents) if p.exists() or p == Path(p.anchor))
        if not existing.is_dir():
            raise ValueError(f"{what} {path}: a file stands where a folder is needed")
        if not os.access(existing, os.W_OK | os.X_OK):
            raise ValueError(f"{what} {path}: " + ("not writable" if existing == path
                                                   else f"cannot create it in {existing}"))
        return path
    try:
        path.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise ValueError(f"{what} {path}: a file stands where a folder is needed") from None
    except OSError as err:
        raise ValueError(f"{what} {path}: cannot create it ({err.strerror})") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise ValueError(f"{what} {path}: not writable")
    return path
