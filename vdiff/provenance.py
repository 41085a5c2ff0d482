"""What produced a result: the code's commit. Plain Python, imported by every layer that
writes a checkpoint, a release, a record or a report."""

from __future__ import annotations

import functools
import subprocess
from pathlib import Path


def repo_relative(path: str | Path) -> str:
    """``path`` relative to the repository (the nearest folder above it with a ``.git``)
    that holds it, so that what a committed file names resolves in any clone; unchanged when
    no repository holds it."""
    p = Path(path).absolute()
    root = next((q for q in p.parents if (q / ".git").exists()), None)
    return str(p.relative_to(root)) if root is not None else str(path)


@functools.cache
def git_commit(cwd: Path | None = None) -> str:
    """The commit of the working tree (``+dirty`` when it has uncommitted changes), or
    'unknown'. Cached: the answer of the first call in a process, so a long run that asks
    again after someone commits still names the code it started with (`train` asks first)."""
    cwd = cwd or Path(__file__).resolve().parents[1]
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True,
                             text=True, check=True, timeout=5).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=cwd,
                               capture_output=True, text=True, check=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return sha + ("+dirty" if dirty else "")
