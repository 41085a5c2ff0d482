"""Who is writing a run folder: the process that holds its writer lock.

A training (``vdiff train``, a baseline's run) holds ``<folder>/.writer.lock`` for as long as
it writes the folder. The lock is the operating system's (``filelock``: ``flock`` on Linux),
so it is released the moment its process ends, however it ends (kill -9 included): a
stale lock file never says "busy". Another writer of the same folder is refused in one line,
and the table's runner leaves a folder whose lock is held for a later invocation.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

from filelock import FileLock, Timeout

from vdiff.errors import RunBusyError

LOCK_NAME = ".writer.lock"

def _lock(folder: Path) -> FileLock:
    return FileLock(str(Path(folder) / LOCK_NAME), timeout=0, is_singleton=False)


@contextlib.contextmanager
def writer_lock(folder: str | os.PathLike) -> Iterator[Path]:
    """Hold ``folder``'s writer lock for the block; RunBusyError at once when another
    process holds it. The folder is made if missing, and removed again (with the parents
    made for it) when the block leaves nothing but the lock in it: a refused run leaves
    no trace."""
    folder = Path(folder)
    made = [p for p in (folder, *folder.parents) if not p.exists()]
    folder.mkdir(parents=True, exist_ok=True)
    lock = _lock(folder)
    try:
        lock.acquire()
    except Timeout:
        raise RunBusyError(f"{folder}: another process is writing this run (it holds "
                           f"{LOCK_NAME}); wait for it or use another run_dir / seed") from None
    try:
        yield folder
    finally:
        lock.release()
        if made and [p.name for p in folder.iterdir()] == [LOCK_NAME]:
            (folder / LOCK_NAME).unlink(missing_ok=True)
            for path in made:  # innermost first
                with contextlib.suppress(OSError):  # not empty: something else lives there
                    path.rmdir()


def writer_elsewhere(folder: str | os.PathLike) -> bool:
    """Whether another process holds ``folder``'s writer lock now (never waits)."""
    return held_elsewhere(Path(folder) / LOCK_NAME)


class LockHeld(RuntimeError):
    """``exclusive(path, wait=False)``: another process holds the lock now."""


@contextlib.contextmanager
def exclusive(path: str | os.PathLike, wait: bool = True) -> Iterator[None]:
    """Hold an exclusive lock on the file ``path`` for the block, waiting for it as long as
    another process holds it (a cell's record, a sweep's model being trained); released when
    the process ends, however it ends. ``wait=False``: LockHeld at once instead."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    lock = FileLock(str(path), timeout=-1 if wait else 0, is_singleton=False)
    try:
        lock.acquire()
    except Timeout:
        raise LockHeld(str(path)) from None
    try:
        yield
    finally:
        lock.release()


def held_elsewhere(path: str | os.PathLike) -> bool:
    """Whether another process holds the exclusive lock on ``path`` now (never waits; a
    missing lock file is not held, and nothing is made)."""
    if not Path(path).is_file():
        return False
    try:
        with exclusive(path, wait=False):
            return False
    except LockHeld:
        return True
