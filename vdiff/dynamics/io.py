"""A dynamics model as one safetensors file: the weights and normalization buffers as
tensors, everything else as one JSON string in the header's metadata (the training
config, the architecture, the dataset's identity and maze, the code's commit). Nothing is
unpickled on load, so a model file can never run code."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from vdiff.atomic import atomic_path
from vdiff.checkpoints import DYNAMICS_FORMAT, check_release
from vdiff.models.dynamics import DynamicsEnsemble

FORMAT = DYNAMICS_FORMAT
FORMAT_VERSION = 1
_META_KEY = "vdiff"


def save_dynamics(path: str | Path, model: DynamicsEnsemble, meta: dict[str, Any]) -> Path:
    """Write ``model``'s state dict and ``meta`` (plain JSON data) atomically to ``path``."""
    path = Path(path)
    header = {"format": FORMAT, "format_version": FORMAT_VERSION,
              "architecture": {"state_dim": model.state_dim, "action_dim": model.action_dim,
                               "members": model.members, "hidden": list(model.hidden),
                               "support_shape": list(model.support.shape)},
              **meta}
    tensors = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    with atomic_path(path) as tmp:
        save_file(tensors, str(tmp), metadata={_META_KEY: json.dumps(header, sort_keys=True)})
    return path


def read_dynamics_meta(path: str | Path) -> dict[str, Any]:
    """The JSON metadata of a model file, without loading its tensors, once the file is known
    to be a dynamics model (readable, its sha256 the one its release index lists:
    ``checkpoints.check_release``)."""
    return check_release(_existing(path), formats=(FORMAT,), what="vdiff dynamics model")


def load_dynamics(path: str | Path, map_location: str = "cpu") -> DynamicsEnsemble:
    """The ensemble in eval mode; ``.meta`` holds the file's metadata."""
    meta = read_dynamics_meta(path)
    arch = meta["architecture"]
    model = DynamicsEnsemble(arch["state_dim"], arch["action_dim"], arch["members"],
                             tuple(arch["hidden"]), tuple(arch.get("support_shape", (0, 0))))
    try:
        tensors = load_file(str(path), device=map_location)
        # files written before the learned map have none: the model's empty default
        for key in ("support", "support_lo", "support_cell"):
            tensors.setdefault(key, getattr(model, key))
        model.load_state_dict(tensors)
    except (SafetensorError, RuntimeError) as err:
        raise ValueError(f"{path}: tensors do not match the stored architecture "
                         f"({str(err).splitlines()[0]})") from None
    model.meta = meta
    return model.eval().requires_grad_(False)


def _existing(path: str | Path) -> Path:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such dynamics model file")
    return path
