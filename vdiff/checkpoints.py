"""Reading checkpoints and released models as data, without Lightning: what planning,
evaluation and the baselines load. (Writing them is the trainers' job: Lightning's
checkpoints through ``vdiff.training.checkpoint``, releases through ``vdiff.release``.)"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import torch

SUFFIX = ".safetensors"  # a released model (vdiff.release)
DIFFUSION_FORMAT = "vdiff-release-diffusion/1"
BASELINE_FORMAT = "vdiff-release-baseline/1"
BASELINE_CHECKPOINT = "vdiff-baseline/1"  # a CQL / IQL training checkpoint (vdiff.baselines)

#: Where the table's releases live: ``<RELEASES>/<budget>/<maze>/<column>/seed<k>.safetensors``.
RELEASES = Path("releases")


def release_path(budget: str, maze: str, column: str, seed: int,
                 root: str | Path = RELEASES) -> Path:
    return Path(root) / budget / maze / column / f"seed{seed}{SUFFIX}"


def dynamics_release(budget: str, maze: str, root: str | Path = RELEASES) -> Path:
    """The released dynamics model of the learned scorer on ``maze`` (one per maze and
    budget: it depends on the dataset only, not on a training seed)."""
    return release_path(budget, maze, "dynamics", 0, root)


def is_release(path: str | Path) -> bool:
    return str(path).endswith(SUFFIX)


def load_checkpoint_dict(path, map_location="cpu") -> dict[str, Any]:
    """``torch.load(weights_only=True)``: a checkpoint is data, never code. A released model
    (``.safetensors``, ``vdiff.release``) is read back in its checkpoint's shape."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such checkpoint")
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


def planning_weights(ckpt: dict) -> dict:
    """The weights a checkpoint plans with: the EMA weights (Lightning's EMA callback stores
    them as ``state_dict``; the raw training weights sit in ``current_model_state``), or
    the raw weights when the average was never updated (a checkpoint from before
    ``train.ema_start``): checkpoints written before the EMA followed the live weights
    hold the untrained initial weights there."""
    never_averaged = int(ckpt.get("averaging_state", {}).get("n_averaged", 1)) == 0
    if never_averaged and "current_model_state" in ckpt:
        return ckpt["current_model_state"]
    return ckpt["state_dict"]


def read_release(path: str | Path, map_location: str = "cpu") -> dict[str, Any]:
    """A release in the shape of the checkpoint it was made from: ``{"state_dict", "vdiff",
    "global_step"}`` for a diffusion model, ``{"format", "states", "config", ...}`` (the
    policy's modules only, ``released=True``) for a baseline."""
    from safetensors import safe_open

    path = Path(path)
    try:
        with safe_open(str(path), framework="pt", device=str(map_location)) as fh:
            meta = json.loads((fh.metadata() or {}).get("vdiff", "null"))
            tensors = {k: fh.get_tensor(k) for k in fh.keys()}  # noqa: SIM118 (not a dict)
    except (OSError, ValueError, json.JSONDecodeError) as err:
        raise ValueError(f"{path}: not a readable vdiff release ({err})") from None
    fmt = meta.get("format") if isinstance(meta, dict) else None
    if fmt == DIFFUSION_FORMAT:
        return {"state_dict": tensors, "vdiff": meta, "global_step": meta.get("global_step"),
                "released": True}
    if fmt == BASELINE_FORMAT:
        states: dict[str, dict[str, torch.Tensor]] = {}
        for key, value in tensors.items():
            module, _, name = key.partition(".")
            states.setdefault(module, {})[name] = value
        return {**meta, "format": BASELINE_CHECKPOINT, "states": states, "released": True}
    raise ValueError(f"{path}: not a vdiff release (format {fmt!r})")
