"""What identifies a trained model, a run folder and a result: selections of one resolved config
by the roles its schema declares on every field (``vdiff.config.roles``). The run folder, the
sweeps' model cache and the planner comparison key trained models by ``training_hash``; a
run folder is named by ``folder_hash``, the same less what a resumed run may change, so that
training longer continues its run; a result (a table cell, a compared planner) is keyed by
``result_config``: what the model is and how it is evaluated."""

from __future__ import annotations

import hashlib
import json
from typing import Any

from vdiff.config.loading import config_to_dict
from vdiff.config.roles import EVALUATION, KEY_VERSION, MODEL, not_kept, select
from vdiff.config.schema import RunConfig

__all__ = ["KEY_VERSION", "RESUMABLE", "digest", "folder_config", "folder_hash", "result_config",
           "training_config", "training_hash"]


def _plain(cfg: RunConfig | dict[str, Any]) -> dict[str, Any]:
    return cfg if isinstance(cfg, dict) else config_to_dict(cfg)


def training_config(cfg: RunConfig | dict[str, Any], schema: type = RunConfig) -> dict[str, Any]:
    """The settings that change the trained weights (role ``model``): the resolved config
    less evaluation, labels and the machine. ``diffusion.eta`` is one while
    ``diffusion.vlb_term`` is on: the paper's VLB weights
    w_t = beta_t^2 / (2 sigma_t^2 (1 - abar_t) alpha_t) depend on it through sigma_t."""
    return select(_plain(cfg), schema, {MODEL})


def folder_config(cfg: RunConfig | dict[str, Any], schema: type = RunConfig) -> dict[str, Any]:
    """``training_config`` less what a resumed run may change (how long it trains, where):
    the identity of a run folder, and of a training checkpoint that may be continued."""
    return select(_plain(cfg), schema, {MODEL}, resumable=False)


def result_config(cfg: RunConfig | dict[str, Any], schema: type = RunConfig) -> dict[str, Any]:
    """What a result depends on: the model and how it is evaluated (roles ``model`` and
    ``evaluation``), not labels or the machine."""
    return select(_plain(cfg), schema, {MODEL, EVALUATION})


def training_hash(cfg: RunConfig, seed: bool = True) -> str:
    """The hash of ``training_config(cfg)``; ``seed=False``: the same for every training
    seed of one model (what a folder of per-seed results may hold)."""
    d = training_config(cfg)
    if not seed:
        d.pop("seed", None)
    return digest(d)


def digest(obj: Any, length: int | None = 16) -> str:
    """The one content hash of every key vdiff derives (run folders, trained models, table
    records, compared planners): sha256 of the canonical JSON (sorted keys, no spaces), hex,
    its first ``length`` characters (all 64 with ``None``)."""
    blob = json.dumps(obj, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:length]


#: What ``resume=true`` may change: how long, where, how fast and how a run is watched or
#: evaluated. Any other difference from the run's stored config is refused (it would not be
#: the same model).
RESUMABLE: tuple[str, ...] = not_kept(RunConfig, {MODEL}, resumable=False)


def folder_hash(cfg: RunConfig) -> str:
    """The identity a run folder is named by: ``folder_config`` without the seed
    (``train.max_steps=20000 resume=true`` continues the 13k run)."""
    d = folder_config(cfg)
    d.pop("seed", None)
    return digest(d)
