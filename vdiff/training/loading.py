"""Rebuild a trained system from a checkpoint alone (no dataset needed)."""

from __future__ import annotations

from pathlib import Path

from vdiff.data.normalizers import normalizer_from_state
from vdiff.training.checkpoint import load_checkpoint_dict
from vdiff.training.system import DiffuserSystem


def load_system(path: str | Path, map_location: str = "cpu") -> DiffuserSystem:
    """The system in eval mode with the EMA weights (Lightning's EMA callback stores them as
    the checkpoint's ``state_dict``; the raw training weights sit in ``current_model_state``)."""
    ckpt = load_checkpoint_dict(path, map_location=map_location)
    meta = ckpt.get("vdiff")
    if meta is None or "state_dict" not in ckpt:
        raise ValueError(f"{path}: not a vdiff training checkpoint (no 'vdiff' metadata)")
    state = ckpt["state_dict"]
    norm_state = {k.removeprefix("normalizer."): v for k, v in state.items()
                  if k.startswith("normalizer.")}
    normalizer = normalizer_from_state(meta["normalizer"], norm_state)
    system = DiffuserSystem(meta["config"], meta["action_dim"], meta["obs_dim"], normalizer)
    system.load_state_dict(state)
    system.checkpoint_meta = {**meta, "global_step": ckpt.get("global_step"), "path": str(path)}
    return system.eval().requires_grad_(False)
