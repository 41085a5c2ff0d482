"""The Lightning system: Diffuser's temporal U-Net trained with the diffusion loss.

Models (``vdiff.models``) and the diffusion math (``vdiff.diffusion``) are plain torch; this
module only wires them to Lightning: the optimizer and warm-up, logging, the conditioning
of each training window on its own first and last state (Diffuser's GoalDataset), and the
checkpoint metadata. The EMA of the weights is Lightning's ``EMAWeightAveraging`` callback
(see ``vdiff.training.train``), which also puts the EMA weights in every checkpoint's
``state_dict``, so whatever loads a checkpoint plans with the EMA weights.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import lightning as L
import torch
from torch import nn
from torchmetrics import MeanMetric

from vdiff import __version__
from vdiff.config import RunConfig, config_to_dict, to_run_config
from vdiff.diffusion import Conditioning, loss_weights
from vdiff.errors import NonFiniteLossError
from vdiff.planning.bundle import PlannerBundle, build_diffusion, build_model
from vdiff.provenance import git_commit


def lr_factor(step: int, warmup_steps: int, max_steps: int, schedule: str = "constant",
              min_ratio: float = 0.0) -> float:
    """The learning-rate multiplier at optimizer step ``step`` (0-based): linear warm-up to 1
    over ``warmup_steps``, then constant or a cosine decay reaching ``min_ratio`` at
    ``max_steps`` (and staying there if training runs on)."""
    if step < warmup_steps:
        return (step + 1) / warmup_steps
    if schedule == "constant":
        return 1.0
    span = max(max_steps - warmup_steps, 1)
    progress = min((step - warmup_steps) / span, 1.0)
    return min_ratio + (1.0 - min_ratio) * 0.5 * (1.0 + math.cos(math.pi * progress))


class DiffuserSystem(L.LightningModule):
    """Model + diffusion + normalizer; ``config`` is the resolved run config as plain data."""

    def __init__(self, config: dict[str, Any], action_dim: int, obs_dim: int,
                 normalizer: nn.Module) -> None:
        super().__init__()
        # Plain containers only: checkpoints must load with torch.load(weights_only=True).
        self.save_hyperparameters({"config": config, "action_dim": action_dim, "obs_dim": obs_dim})
        self.cfg = to_run_config(config)
        self.action_dim, self.obs_dim = action_dim, obs_dim
        self.transition_dim = action_dim + obs_dim
        self.horizon = self.cfg.maze.horizon
        self.model = build_model(self.cfg, self.transition_dim)
        self.diffusion = build_diffusion(self.cfg, action_dim)
        self.normalizer = normalizer
        # the start models behind this run, nearest first (vdiff.lineage; set by train)
        self.chain: list[dict[str, Any]] = []
        self.val_loss = MeanMetric()  # its states are not persistent: checkpoints are unchanged
        d = self.cfg.diffusion
        self.register_buffer(
            "loss_weights",
            loss_weights(self.horizon, action_dim, obs_dim, discount=d.discount,
                         action_weight=d.action_weight),
            persistent=False,
        )

    def as_planner(self) -> PlannerBundle:
        """Its model, diffusion and normalizer as a planner (shared, not copied): what the
        in-training evaluations plan with (the EMA weights while Lightning has them swapped in)."""
        return PlannerBundle(self.hparams["config"], self.action_dim, self.obs_dim,
                             self.normalizer, model=self.model, diffusion=self.diffusion)

    @classmethod
    def from_run_config(cls, cfg: RunConfig, action_dim: int, obs_dim: int,
                        normalizer: nn.Module) -> DiffuserSystem:
        return cls(config_to_dict(cfg), action_dim, obs_dim, normalizer)

    # ----------------------------------------------------------------- training
    def conditioning(self, x: torch.Tensor) -> Conditioning:
        """Each window is conditioned on its own first and last state: {0: s_0, H-1: s_{H-1}}."""
        return Conditioning.from_trajectory(x, self.action_dim, rows=(0, -1))

    def _loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        x = batch["x"]  # [B, H, D], normalized [action, state] rows
        return self.diffusion.loss(self.model, x, self.conditioning(x), self.loss_weights)

    def training_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        loss, info = self._loss(batch)
        if not torch.isfinite(loss):
            raise NonFiniteLossError(
                f"non-finite training loss ({loss.item()}) at step {self.global_step}; "
                "the last good checkpoint is kept; resuming with the same settings would likely "
                "diverge again: start a new run with a lower train.lr or train.grad_clip"
            )
        bs = batch["x"].shape[0]
        self.log("train/loss", loss, prog_bar=True, batch_size=bs)
        for key in ("a0_loss", "vlb"):
            if key in info:
                self.log(f"train/{key}", info[key], batch_size=bs)
        return loss

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        loss, _ = self._loss(batch)
        # the mean over every window of the validation set, weighted by batch size and
        # reduced across DDP ranks by torchmetrics (a last, smaller batch counts for less)
        self.val_loss.update(loss.detach(), weight=batch["x"].shape[0])
        self.log("val/loss", self.val_loss, prog_bar=True, on_step=False, on_epoch=True)

    def configure_optimizers(self):
        t = self.cfg.train
        opt = torch.optim.AdamW(self.model.parameters(), lr=t.lr, weight_decay=t.weight_decay)
        factor = functools.partial(lr_factor, warmup_steps=t.warmup_steps, max_steps=t.max_steps,
                                   schedule=t.lr_schedule, min_ratio=t.min_lr_ratio)
        sched = torch.optim.lr_scheduler.LambdaLR(opt, factor)
        # "name" is the TensorBoard tag LearningRateMonitor logs the rate under.
        return {"optimizer": opt,
                "lr_scheduler": {"scheduler": sched, "interval": "step", "name": "lr"}}

    # --------------------------------------------------------------- checkpoints
    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        checkpoint["vdiff"] = {
            "version": __version__,
            "commit": git_commit(),
            "config": self.hparams["config"],
            "action_dim": self.action_dim,
            "obs_dim": self.obs_dim,
            "normalizer": self.cfg.data.normalizer,
        }
        if self.chain:
            checkpoint["vdiff"]["chain"] = self.chain
