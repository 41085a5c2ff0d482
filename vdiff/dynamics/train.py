"""``train_dynamics(cfg) -> metrics``: fit the dynamics ensemble on a dataset's transitions.

The run folder ``<run_dir>/<maze>/dynamics-<budget>/seed<k>/`` gets ``dynamics.safetensors``
(the model, see ``vdiff.dynamics.io``), ``metrics.json`` (its held-out one-step, open-loop
and wall-probe errors beside the point mass's, ``vdiff.dynamics.evaluate``),
``config.yaml`` and TensorBoard logs. Nothing here is pickled.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Any

import lightning as L
import torch
from lightning.pytorch.callbacks import Timer
from lightning.pytorch.loggers import TensorBoardLogger
from omegaconf import OmegaConf

from vdiff.atomic import write_text_atomic
from vdiff.dynamics.config import DynamicsConfig, dynamics_config_to_dict
from vdiff.dynamics.data import TransitionDataModule, TransitionDataset, load_transitions
from vdiff.dynamics.io import save_dynamics
from vdiff.models.dynamics import DynamicsEnsemble
from vdiff.progress import StepProgressBar

log = logging.getLogger("vdiff.dynamics")
MODEL_FILE = "dynamics.safetensors"
METRICS_FILE = "metrics.json"


class DynamicsSystem(L.LightningModule):
    """The ensemble and its loss: per member, the mean squared error of the normalized
    residual, each sample weighted by that member's Poisson(1) draw when bootstrapping
    (members then see different resamples of the data, so they disagree where it is thin)."""

    def __init__(self, model: DynamicsEnsemble, lr: float, weight_decay: float = 0.0,
                 bootstrap: bool = True) -> None:
        super().__init__()
        self.model, self.lr, self.weight_decay, self.bootstrap = model, lr, weight_decay, bootstrap

    def _errors(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        pred = self.model(batch["state"], batch["action"])  # [E, B, S]
        return (pred - batch["target"]).pow(2).mean(-1)  # [E, B]

    def training_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        err = self._errors(batch)
        if self.bootstrap:
            w = torch.poisson(torch.ones_like(err))
            loss = ((w * err).sum(1) / w.sum(1).clamp_min(1.0)).mean()
        else:
            loss = err.mean()
        if not torch.isfinite(loss):
            raise RuntimeError(f"non-finite dynamics loss at step {self.global_step}")
        self.log("train/loss", loss, prog_bar=True, batch_size=err.shape[1])
        return loss

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        self.log("val/loss", self._errors(batch).mean(), prog_bar=True,
                 batch_size=len(batch["state"]))

    def configure_optimizers(self):
        return torch.optim.AdamW(self.model.parameters(), lr=self.lr,
                                 weight_decay=self.weight_decay)


def run_dir(cfg: DynamicsConfig) -> Path:
    return Path(cfg.run_dir) / cfg.run_name


def _dataset_path(cfg: DynamicsConfig) -> Path:
    if cfg.data.path:
        return Path(cfg.data.path)
    from vdiff.data.io import ensure_dataset

    return ensure_dataset(cfg.maze, steps=cfg.data.generate_steps, seed=cfg.data.seed,
                          progress=cfg.train.progress)


def train_dynamics(cfg: DynamicsConfig) -> dict[str, Any]:
    """Train, save and measure the model ``cfg`` describes; returns the metrics."""
    from vdiff import __version__
    from vdiff.provenance import git_commit

    out = run_dir(cfg)
    if (out / MODEL_FILE).exists():
        # ValueError: the CLI reports it in one line (exit code 2)
        raise ValueError(f"{out / MODEL_FILE} exists: choose another seed= or run_dir=")
    commit = git_commit()
    t = cfg.train
    if t.num_threads:
        torch.set_num_threads(t.num_threads)
    L.seed_everything(cfg.seed, verbose=False)
    path = _dataset_path(cfg)
    train, val, identity, stream = load_transitions(path, cfg.data.segmentation, cfg.data.val_fraction,
                                            cfg.seed, cfg.eval.rollout_steps + 1, maze=cfg.maze)
    if identity["maze"] not in (None, cfg.maze):
        raise ValueError(f"{path}: a {identity['maze']} dataset, but maze={cfg.maze}")
    model = DynamicsEnsemble(train.states.shape[1], train.actions.shape[1], cfg.model.members,
                             tuple(cfg.model.hidden))
    s, a, s1 = train.tensors()
    model.fit_normalization(s, a, s1)
    if cfg.model.support_cell > 0:  # every training position, the last rows' included
        model.fit_support(torch.cat([s[:, :2], s1[:, :2]]), cfg.model.support_cell,
                          cfg.model.support_min_count)
    vs, va, vs1 = val.tensors()
    with torch.no_grad():  # targets in float64, then stored as float32
        targets = model.double().residual_target(s, s1)
        val_targets = model.residual_target(vs, vs1)
    model.float()
    data = TransitionDataModule(TransitionDataset(s, a, targets), TransitionDataset(vs, va, val_targets),
                                t.batch_size, seed=cfg.seed)
    system = DynamicsSystem(model, t.lr, t.weight_decay, t.bootstrap)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "config.yaml", OmegaConf.to_yaml(dynamics_config_to_dict(cfg)))
    timer = Timer(duration=None if t.max_minutes is None else {"minutes": t.max_minutes},
                  interval="step", verbose=False)
    trainer = L.Trainer(
        accelerator="cpu", devices=1, max_steps=t.max_steps, val_check_interval=t.val_every,
        check_val_every_n_epoch=None, limit_val_batches=t.val_batches, num_sanity_val_steps=0,
        gradient_clip_val=t.grad_clip, log_every_n_steps=t.log_every,
        logger=TensorBoardLogger(save_dir=str(out), name="tensorboard", version="",
                                 default_hp_metric=False),
        callbacks=[timer, *([StepProgressBar()] if t.progress else [])],
        enable_checkpointing=False, enable_progress_bar=t.progress,
        enable_model_summary=False, default_root_dir=str(out))
    start = time.perf_counter()
    trainer.fit(system, datamodule=data)
    seconds = time.perf_counter() - start
    model = model.eval()
    meta = {"config": dynamics_config_to_dict(cfg), "maze": cfg.maze, "dataset": identity,
            "train_steps": trainer.global_step, "train_seconds": round(seconds, 1),
            "commit": commit, "vdiff_version": __version__}
    save_dynamics(out / MODEL_FILE, model, meta)

    from vdiff.dynamics.evaluate import evaluate_dynamics

    e = cfg.eval
    measured = evaluate_dynamics(model, cfg.maze, stream["observations"], stream["actions"],
                                 val.bounds, e.rollout_steps, e.windows, e.probe_starts, cfg.seed)
    metrics = {"model": str(out / MODEL_FILE), "train_steps": trainer.global_step,
               "train_seconds": round(seconds, 1), "val_loss": _val_loss(trainer),
               "train_transitions": len(s), "val_transitions": len(vs), **measured}
    write_text_atomic(out / METRICS_FILE, json.dumps(metrics, indent=2))
    return metrics


def _val_loss(trainer: L.Trainer) -> float | None:
    value = trainer.callback_metrics.get("val/loss")
    return None if value is None else round(float(value), 6)
