"""Checkpoints that are written atomically and can never run code when loaded.

Lightning writes the checkpoint dict; :class:`AtomicCheckpointIO` puts it in place with a
rename, so a run killed mid-write leaves the previous checkpoint intact, and loads with
``torch.load(weights_only=True)``, so only tensors and plain containers are accepted.
Everything vdiff stores in a checkpoint (resolved config, commit, normalizer statistics)
is therefore plain data.
"""

from __future__ import annotations

import functools
import re
import subprocess
from pathlib import Path
from typing import Any

import torch
from lightning.fabric.plugins.io.torch_io import TorchCheckpointIO

from vdiff.atomic import atomic_path


class AtomicCheckpointIO(TorchCheckpointIO):
    """Checkpoints written through ``vdiff.atomic``: complete or absent."""

    def save_checkpoint(self, checkpoint: dict[str, Any], path, storage_options=None) -> None:
        with atomic_path(path) as tmp:
            super().save_checkpoint(checkpoint, tmp, storage_options)

    def load_checkpoint(self, path, map_location=None, weights_only=None) -> dict[str, Any]:
        return load_checkpoint_dict(path, map_location=map_location)


def load_checkpoint_dict(path, map_location="cpu") -> dict[str, Any]:
    """``torch.load(weights_only=True)``: a checkpoint is data, never code. A released model
    (``.safetensors``, ``vdiff.release``) is read back in its checkpoint's shape."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such checkpoint")
    from vdiff.release import is_release, read_release

    if is_release(path):
        return read_release(path, map_location=map_location)
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:  # unpickling errors of every kind: name the file
        blocked = re.search(r"Unsupported global: GLOBAL ([\w.]+)", str(err))
        if blocked:  # not torch's advice to load it unsafely: vdiff never does
            raise ValueError(f"{path}: holds objects vdiff does not load (a checkpoint is data "
                             f"only; blocked global: {blocked.group(1)})") from None
        raise ValueError(f"{path}: not a loadable vdiff checkpoint ({err.__class__.__name__}: "
                         f"{str(err).splitlines()[0] if str(err) else ''})") from None


@functools.cache
def git_commit(cwd: Path | None = None) -> str:
    """The commit of the working tree (``+dirty`` when it has uncommitted changes), or
    'unknown'. Cached: the answer of the first call in a process, so a long run that asks
    again after someone commits still names the code it started with (`train` asks first)."""
    cwd = cwd or Path(__file__).resolve().parents[2]
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True,
                             text=True, check=True, timeout=5).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=cwd,
                               capture_output=True, text=True, check=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return sha + ("+dirty" if dirty else "")
