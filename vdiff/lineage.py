"""Models that grow over several runs: ``train.init_from`` starts a training from another
model's planning weights (a release's EMA weights, or a checkpoint's).

One training run here is at most about an hour; a model that needs more is trained as a
chain of runs, each starting from the last one's release (the seed paper's VD itself was
fine-tuned from Diffuser's released weights). A start is identified by its content, not its
path: ``train.init_sha256`` (filled in by ``resolve_init`` before any work) enters the
model's keys, so a release replaced at the same path is another start, and a release moved
on disk is the same one. What may differ from the start model: the horizon (the U-Net is
fully convolutional, so a curriculum H = 128 -> 256 keeps every weight), the
parameterization, T and the training recipe. What may not: the maze and the network's
shape; both are refused in one line naming ``train.init_from``.

Each checkpoint and release of a continued run carries its ``chain``: the start models
behind it, nearest first, each with its sha256, steps and training seconds, so the total
training a model had is read from its release alone.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import torch

from vdiff.checkpoints import load_checkpoint_dict, planning_weights, sha256
from vdiff.config.schema import ConfigError, RunConfig

__all__ = ["chain_of", "chain_text", "resolve_init", "start_weights", "total_training"]

#: What a start model must share with the run it starts: the network's shape and the maze.
_SHAPE = (("maze", "name"), ("model", "dim"), ("model", "dim_mults"))


def _start(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise ConfigError(f"train.init_from: {path}: no such file")
    try:
        ckpt = load_checkpoint_dict(path)
    except ValueError as err:
        raise ConfigError(f"train.init_from: {err}") from None
    if "vdiff" not in ckpt or "state_dict" not in ckpt:
        raise ConfigError(f"train.init_from: {path}: not a vdiff diffusion model (a baseline's "
                          "policy cannot start a planner)")
    return ckpt


def resolve_init(cfg: RunConfig) -> RunConfig:
    """``cfg`` with ``train.init_sha256`` set to the start model's (checked against a given
    one); refuses in one line a start that cannot be read, of another maze or of another
    network shape. Without ``train.init_from`` it returns ``cfg`` unchanged."""
    t = cfg.train
    if t.init_from is None:
        return cfg
    path = Path(t.init_from)
    meta = _start(path)["vdiff"]
    start = meta["config"]
    for section, key in _SHAPE:
        ours, theirs = getattr(getattr(cfg, section), key), start[section][key]
        if (list(ours) if isinstance(ours, list) else ours) != theirs:
            raise ConfigError(f"train.init_from: {path} is a model of {section}.{key}="
                              f"{theirs!r}, this run has {section}.{key}={ours!r} (a start "
                              "model must share the maze and the network's shape)")
    digest = sha256(path)
    if t.init_sha256 is not None and t.init_sha256 != digest:
        raise ConfigError(f"train.init_sha256: {path} has sha256 {digest}, not the "
                          f"{t.init_sha256} asked for (the start model was replaced?)")
    return dataclasses.replace(cfg, train=dataclasses.replace(t, init_sha256=digest))


def start_weights(path: str | Path) -> dict[str, torch.Tensor]:
    """The network's weights (``model.*``) the start model plans with: the EMA weights.
    The diffusion's buffers and the normalizer are the new run's own (T and the data may
    differ)."""
    state = planning_weights(_start(Path(path)))
    return {k.removeprefix("model."): v for k, v in state.items() if k.startswith("model.")}


def chain_of(path: str | Path) -> list[dict[str, Any]]:
    """The chain of the run that starts from ``path``: ``path`` itself (its sha256, steps,
    training seconds, horizon, parameterization), then the start models behind it as
    ``path`` records them, nearest first."""
    path = Path(path)
    ckpt = _start(path)
    meta = ckpt["vdiff"]
    cfg = meta["config"]
    seconds = meta.get("train_seconds")
    if seconds is None:  # a training checkpoint: Lightning's Timer holds it
        timer = next((s for k, s in ckpt.get("callbacks", {}).items() if k.startswith("Timer")), {})
        seconds = round(float(timer.get("time_elapsed", {}).get("train", 0.0)), 1) or None
    link = {"path": str(path), "sha256": sha256(path), "global_step": ckpt.get("global_step"),
            "train_seconds": seconds, "horizon": cfg["maze"]["horizon"],
            "parameterization": cfg["diffusion"]["parameterization"],
            "n_timesteps": cfg["diffusion"]["n_timesteps"]}
    return [link, *meta.get("chain", [])]


def total_training(meta: dict[str, Any]) -> tuple[int, float | None]:
    """(steps, seconds) of training behind a model, its chain's included; seconds None when
    a link did not record them."""
    own = {"global_step": meta.get("global_step"), "train_seconds": meta.get("train_seconds")}
    return _summed([own, *meta.get("chain", [])])


def _summed(links: list[dict[str, Any]]) -> tuple[int, float | None]:
    steps = sum(int(link.get("global_step") or 0) for link in links)
    seconds = [link.get("train_seconds") for link in links]
    return steps, None if any(s is None for s in seconds) else round(sum(seconds), 1)


def chain_text(chain: list[dict[str, Any]]) -> str:
    """A chain in words, nearest start first: where each link is, its steps, horizon,
    parameterization and training minutes, and the total."""
    def one(link: dict[str, Any]) -> str:
        minutes = link.get("train_seconds")
        spent = "" if minutes is None else f", {minutes / 60:.0f} min"
        return (f"{link['path']} (sha256 {link['sha256'][:12]}, {link.get('global_step')} steps at "
                f"H = {link['horizon']}, {link['parameterization']}, T = {link['n_timesteps']}{spent})")
    steps, seconds = _summed(chain)
    spent = "" if seconds is None else f", {seconds / 60:.0f} min"
    return f"{' <- '.join(one(link) for link in chain)}; {steps} steps before this run{spent}"
