"""Checkpoints that are written atomically and can never run code when loaded.

Lightning writes the checkpoint dict; :class:`AtomicCheckpointIO` puts it in place with a
rename, so a run killed mid-write leaves the previous checkpoint intact, and loads with
``torch.load(weights_only=True)``, so only tensors and plain containers are accepted.
Everything vdiff stores in a checkpoint (resolved config, commit, normalizer statistics)
is therefore plain data.
"""

from __future__ import annotations

from typing import Any

from lightning.fabric.plugins.io.torch_io import TorchCheckpointIO

from vdiff.atomic import atomic_path
from vdiff.checkpoints import load_checkpoint_dict


class AtomicCheckpointIO(TorchCheckpointIO):
    """Checkpoints written through ``vdiff.atomic``: complete or absent."""

    def save_checkpoint(self, checkpoint: dict[str, Any], path, storage_options=None) -> None:
        with atomic_path(path) as tmp:
            super().save_checkpoint(checkpoint, tmp, storage_options)

    def load_checkpoint(self, path, map_location=None, weights_only=None) -> dict[str, Any]:
        return load_checkpoint_dict(path, map_location=map_location)
