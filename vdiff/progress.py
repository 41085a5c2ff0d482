"""The progress bar of vdiff's Lightning trainings (the planners', the dynamics models')."""

from __future__ import annotations

import lightning as L
from lightning.pytorch.callbacks import TQDMProgressBar


class StepProgressBar(TQDMProgressBar):
    """Lightning's tqdm bar counting optimizer steps to ``max_steps``: a run trains in one
    endless epoch, where Lightning's own line reads "Epoch 0/-2" and counts batches (two per
    step when batches are accumulated); a resumed run starts the bar at its step."""

    def on_train_epoch_start(self, trainer: L.Trainer, *_) -> None:
        super().on_train_epoch_start(trainer, *_)
        bar = self.train_progress_bar
        bar.set_description("train steps")
        bar.total = trainer.max_steps if trainer.max_steps and trainer.max_steps > 0 else None
        bar.n = bar.initial = trainer.global_step

    def on_train_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule, *_) -> None:
        bar = self.train_progress_bar
        step = trainer.global_step
        if bar is None or bar.disable or step == bar.n:
            return
        if step % self.refresh_rate == 0 or step == bar.total:
            bar.n = step
            bar.set_postfix(self.get_metrics(trainer, pl_module))
