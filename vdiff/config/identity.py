"""What identifies a trained model: the resolved config less what only sampling, evaluation or
bookkeeping reads. The run folder, the sweeps' model cache and the planner comparison all key
trained models by ``training_hash``; a run folder is named by ``folder_hash``, the same less
what a resumed run may change (``RESUMABLE``), so that training longer continues its run."""

from __future__ import annotations

import hashlib
import json
from typing import Any

from vdiff.config.loading import config_to_dict
from vdiff.config.schema import RunConfig

# Resolved-config keys that do not change the trained weights: evaluation and sampling, labels
# whose values are already resolved elsewhere (variant's T table into diffusion.n_timesteps,
# param into diffusion.parameterization, budget's values into train/model/data) and
# bookkeeping. None drops the whole section. Everything else is hashed.
UNHASHED: dict[str, tuple[str, ...] | None] = {
    "eval": None,
    "variant": None,
    "param": None,
    "budget": None,
    "resume": None,
    "run_dir": None,
    "maze": ("task",),  # training windows come from the dataset, whatever the eval task
    "train": ("progress", "num_threads", "log_every", "ckpt_every", "val_batches"),
    "data": ("num_workers",),
}


def training_config(cfg: RunConfig) -> dict[str, Any]:
    """The resolved config less what only sampling, evaluation or bookkeeping reads.
    ``diffusion.eta`` stays when ``diffusion.vlb_term`` is on: the paper's VLB weights
    w_t = beta_t^2 / (2 sigma_t^2 (1 - abar_t) alpha_t) depend on it through sigma_t."""
    d = config_to_dict(cfg)
    for section, keys in UNHASHED.items():
        if keys is None:
            d.pop(section, None)
        else:
            for key in keys:
                d[section].pop(key, None)
    if not cfg.diffusion.vlb_term:
        d["diffusion"].pop("eta")
    return d


def training_hash(cfg: RunConfig, seed: bool = True) -> str:
    """The hash of ``training_config(cfg)``; ``seed=False``: the same for every training
    seed of one model (what a folder of per-seed results may hold)."""
    d = training_config(cfg)
    if not seed:
        d.pop("seed", None)
    return _digest(d)


def _digest(d: dict[str, Any]) -> str:
    blob = json.dumps(d, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


#: What ``resume=true`` may change: how long, where, how fast and how a run is watched. Any
#: other difference from the run's stored config is refused (it would not be the same model).
RESUMABLE = ("run_dir", "resume", "train.max_steps", "train.max_minutes", "train.num_threads",
             "train.progress", "train.log_every", "train.ckpt_every", "train.val_every",
             "train.devices", "train.accelerator", "data.num_workers", "eval")


def folder_hash(cfg: RunConfig) -> str:
    """The identity a run folder is named by: ``training_hash`` without the seed and the
    ``RESUMABLE`` settings (``train.max_steps=20000 resume=true`` continues the 13k run)."""
    d = training_config(cfg)
    d.pop("seed", None)
    for dotted in RESUMABLE:
        section, _, key = dotted.partition(".")
        if key and isinstance(d.get(section), dict):
            d[section].pop(key, None)
    return _digest(d)
