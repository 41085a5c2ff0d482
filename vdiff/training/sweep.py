"""What a hyper-parameter sweep needs from training (``sweeps/horizon.py`` uses it).

- ``training_hash(cfg)``: the hash of the config sections that change the trained weights,
  so that trials which differ only in how they sample (eta, sampling steps, the planner,
  evaluation episodes) share one trained model.
- ``ModelCache``: trained models under ``<root>/<hash>/``, trained on first use (a file lock
  makes several workers on one machine wait for each other instead of training twice).
- ``OptunaPruning``: reports the in-training evaluation score to an Optuna trial at each
  validation and stops the run when the trial's pruner says so.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import lightning as L
import optuna

from vdiff.atomic import write_text_atomic
from vdiff.config import RunConfig
from vdiff.config.identity import training_config, training_hash  # noqa: F401 (re-exported)
from vdiff.locks import exclusive

MODEL_RECORD = "model.json"


@dataclass
class CachedModel:
    key: str
    checkpoint: Path
    trained: bool  # True: this call trained it; False: an earlier trial's model was reused
    record: dict[str, Any]


class ModelCache:
    """Trained models by training hash: ``<root>/<hash>/model.json`` marks a finished run
    (it holds the hashed config, the training metrics and the checkpoint's relative path).
    A folder without it is a run that was pruned or killed: the next trial that needs the
    same model resumes it from its last checkpoint."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def folder(self, cfg: RunConfig) -> Path:
        return self.root / training_hash(cfg)

    def lookup(self, cfg: RunConfig) -> CachedModel | None:
        folder = self.folder(cfg)
        record_path = folder / MODEL_RECORD
        if not record_path.is_file():
            return None
        record = json.loads(record_path.read_text())
        return CachedModel(folder.name, folder / record["checkpoint"], False, record)

    def get(self, cfg: RunConfig, extra_callbacks: Sequence[L.Callback] = ()) -> CachedModel:
        """The trained model of ``cfg``: found, or trained now (``extra_callbacks`` go to
        ``train``; an exception from them, such as ``optuna.TrialPruned``, leaves the folder
        unfinished)."""
        from vdiff.training.train import train

        folder = self.folder(cfg)
        with exclusive(self.root / f"{folder.name}.lock"):
            found = self.lookup(cfg)
            if found is not None:
                return found
            run_cfg = copy.deepcopy(cfg)
            run_cfg.run_dir, run_cfg.resume = str(folder), True
            if not cfg.diffusion.vlb_term:
                # eta does not change the weights: one run folder (eta 0) per model, so that a
                # killed or pruned run is resumed by the next trial whatever its eta
                run_cfg.diffusion.eta = 0.0
            run_cfg.eval.final_episodes = 0  # the sweep evaluates with each trial's settings
            metrics = train(run_cfg, extra_callbacks=extra_callbacks)
            checkpoint = Path(metrics["checkpoint"])
            record = {"key": folder.name, "checkpoint": str(checkpoint.relative_to(folder)),
                      "training_config": training_config(cfg),
                      "metrics": {k: v for k, v in metrics.items() if k != "eval"}}
            write_text_atomic(folder / MODEL_RECORD, json.dumps(record, indent=2))
            return CachedModel(folder.name, checkpoint, True, record)


class OptunaPruning(L.Callback):
    """Report ``monitor`` (``eval/score``, which ``PlanningEvalCallback`` logs at the end of
    each validation) to ``trial`` at the current training step, and raise
    ``optuna.TrialPruned`` when the trial's pruner prunes it.

    optuna-integration's ``PyTorchLightningPruningCallback`` (5.0.0 installs beside optuna
    5.1.0 and lightning 2.6.6) reports at ``step=current_epoch``; vdiff validates every
    ``train.val_every`` optimizer steps, often several times in one epoch, and Optuna keeps
    only the first value reported for a step. Single process only (no DDP).
    """

    def __init__(self, trial: optuna.Trial, monitor: str = "eval/score") -> None:
        self.trial, self.monitor = trial, monitor
        self.reported: list[tuple[int, float]] = []

    def on_validation_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking:
            return
        value = trainer.callback_metrics.get(self.monitor)
        if value is None:
            return
        step, score = trainer.global_step, float(value)
        self.trial.report(score, step=step)
        self.reported.append((step, score))
        if self.trial.should_prune():
            raise optuna.TrialPruned(f"pruned at step {step}: {self.monitor} = {score:.3f}")

