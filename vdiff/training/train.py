"""``train(cfg) -> metrics``: the one entry point the CLI, the Makefile and sweeps call."""

from __future__ import annotations

import contextlib
import itertools
import json
import logging
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import lightning as L
import torch
from lightning.pytorch.callbacks import (
    EMAWeightAveraging,
    LearningRateMonitor,
    ModelCheckpoint,
    Timer,
)
from lightning.pytorch.loggers import TensorBoardLogger

from vdiff.atomic import remove_leftovers, write_text_atomic
from vdiff.config import RunConfig, config_to_yaml
from vdiff.config.identity import RESUMABLE
from vdiff.data.datamodule import Maze2DDataModule
from vdiff.data.io import ensure_dataset
from vdiff.errors import RunExistsError
from vdiff.lineage import chain_of, resolve_init, start_weights
from vdiff.locks import writer_lock
from vdiff.progress import StepProgressBar
from vdiff.provenance import git_commit
from vdiff.training.callbacks import PlanningEvalCallback
from vdiff.training.checkpoint import AtomicCheckpointIO
from vdiff.training.system import DiffuserSystem

log = logging.getLogger("vdiff.train")


def run_dir(cfg: RunConfig) -> Path:
    return Path(cfg.run_dir) / cfg.run_name


def dataset_path(cfg: RunConfig) -> Path:
    """The configured dataset, or the generated default for the maze (made if missing)."""
    if cfg.data.path:
        return Path(cfg.data.path)
    return ensure_dataset(cfg.maze.name, steps=cfg.data.generate_steps, seed=cfg.data.seed,
                          progress=cfg.train.progress)


class _EMA(EMAWeightAveraging):
    """Lightning's EMA with two changes.

    - Until its first update (at ``train.ema_start``) the average follows the live weights,
      as Diffuser's EMA does (it copies the weights in until its start step). Lightning
      makes its averaged copy at setup and first updates it at ema_start, so a validation
      or a checkpoint before then would plan with the untrained initial weights.
    - No copy of the average into the module when fit ends: the checkpoint saved after fit
      (the final step, or where ``train.max_minutes`` stopped) then holds the EMA weights
      as ``state_dict`` (what planning loads) and the raw weights as
      ``current_model_state``, so a resumed run trains on from the raw weights as it does
      from any periodic checkpoint, instead of from the average.
    """

    def _follow_live(self, pl_module: L.LightningModule) -> None:
        # n_averaged counts updates; the first one copies the weights in anyway
        average = self._average_model
        if average is not None and int(average.n_averaged) == 0:
            self._copy_current_to_average(pl_module)

    def _copy_current_to_average(self, pl_module: L.LightningModule) -> None:
        assert self._average_model is not None
        module = self._average_model.module
        average = itertools.chain(module.parameters(), module.buffers())
        current = itertools.chain(pl_module.parameters(), pl_module.buffers())
        with torch.no_grad():
            for avg, cur in zip(average, current, strict=True):
                avg.copy_(cur)

    def on_validation_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._follow_live(pl_module)
        super().on_validation_epoch_start(trainer, pl_module)

    def on_save_checkpoint(self, trainer: L.Trainer, pl_module: L.LightningModule,
                           checkpoint: dict[str, Any]) -> None:
        self._follow_live(pl_module)
        super().on_save_checkpoint(trainer, pl_module, checkpoint)

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        pass


def _ema_callback(cfg: RunConfig) -> EMAWeightAveraging:
    t = cfg.train
    # Diffuser: EMA 0.995 updated every 10 steps from step 2000, the weights copied in
    # before that (_EMA follows the live weights until its first update).
    return _EMA(decay=t.ema_decay, update_every_n_steps=t.ema_every,
                update_starting_at_step=t.ema_start)


#: What a resumed run may set differently from the run it continues: how long it trains,
#: where and how fast it runs, and how it is evaluated. Anything else (the model, the data,
#: the optimizer, the diffusion) would make the files say something the weights did not do.
def check_resumable(stored: Path, cfg: RunConfig) -> None:
    """Refuse, in one line naming the keys, to resume the run whose config is ``stored``
    with settings of its ``folder_config`` changed (only ``RESUMABLE`` may change)."""
    if not stored.is_file():
        return
    from omegaconf import OmegaConf

    from vdiff.config import ConfigError, differences
    from vdiff.config.identity import folder_config

    old = folder_config(OmegaConf.to_container(OmegaConf.load(stored)))  # type: ignore[arg-type]
    changed = [f"{key} ({a!r} -> {b!r})"
               for key, a, b in differences(old, folder_config(cfg))]
    if changed:
        raise ConfigError(f"resume=true: {stored.parent} was trained with other settings: "
                          f"{', '.join(changed[:6])}; only {', '.join(RESUMABLE)} may change "
                          "on resume (start a new run_dir or seed for the others)")


def newest_checkpoint(ckpt_dir: Path) -> Path | None:
    """The checkpoint of the furthest step in ``ckpt_dir`` (``last.ckpt`` on a tie), so a
    folder holding an older ``last.ckpt`` beside newer files resumes from the newest. One
    that cannot be loaded is never resumed from: the fall-back to an older one is said in
    one line naming both (its own last.ckpt is then overwritten), and a folder whose
    checkpoints all fail is refused instead of silently started over."""
    from vdiff.checkpoints import load_checkpoint_dict

    best: tuple[int, bool, Path] | None = None
    unloadable: list[str] = []
    for path in sorted(ckpt_dir.glob("*.ckpt")):
        try:
            step = int(load_checkpoint_dict(path).get("global_step", -1))
        except (ValueError, FileNotFoundError) as err:
            unloadable.append(str(err))
            continue
        rank = (step, path.name == "last.ckpt", path)
        if best is None or rank[:2] > best[:2]:
            best = rank
    if unloadable and best is None:
        raise ValueError(f"resume=true: no checkpoint of {ckpt_dir} can be loaded "
                         f"({'; '.join(unloadable)})")
    if unloadable:
        assert best is not None
        log.warning("resume=true: resuming from %s (step %d), the newest checkpoint that loads: "
                    "%s", best[2], best[0], "; ".join(unloadable))
    return None if best is None else best[2]


def _timer(minutes: float | None) -> Timer:
    """Always present, so the training time it saves in checkpoints adds up across resumes
    (eval_history's train_seconds); it stops the run only when ``train.max_minutes`` is set."""
    return Timer(duration=None if minutes is None else {"minutes": minutes}, interval="step",
                 verbose=False)


def train(cfg: RunConfig, extra_callbacks: Sequence[L.Callback] = ()) -> dict[str, Any]:
    """Train (or resume) the run described by ``cfg``; returns the final metrics.
    ``extra_callbacks`` run after vdiff's own (e.g. a sweep's pruning callback, which reads
    the eval/score that ``PlanningEvalCallback`` logs at each validation)."""
    git_commit()  # pins the commit this process records to the code it started with
    cfg = resolve_init(cfg)  # the start model's sha256 is part of the run's identity
    out = run_dir(cfg)
    # one writer per run folder, held for the whole run (the OS releases it however the
    # process ends); DDP's other ranks write nothing of their own here
    rank = os.environ.get("LOCAL_RANK", "0")
    with writer_lock(out) if rank == "0" else contextlib.nullcontext():
        return _train(cfg, out, extra_callbacks)


def _train(cfg: RunConfig, out: Path, extra_callbacks: Sequence[L.Callback]) -> dict[str, Any]:
    ckpt_dir = out / "checkpoints"
    remove_leftovers(ckpt_dir)  # writes a kill interrupted: never complete
    if any(ckpt_dir.glob("*.ckpt")) and not cfg.resume:
        raise RunExistsError(f"{out} already has a checkpoint: pass resume=true to continue it, "
                             "or choose another seed= or run_dir=")
    resume_from = newest_checkpoint(ckpt_dir)
    if resume_from is not None:
        check_resumable(out / "config.yaml", cfg)  # before anything is written
    last = ckpt_dir / "last.ckpt"
    if cfg.train.num_threads:
        torch.set_num_threads(cfg.train.num_threads)
    L.seed_everything(cfg.seed, workers=True, verbose=False)

    data = Maze2DDataModule(
        path=dataset_path(cfg), horizon=cfg.maze.horizon, normalizer=cfg.data.normalizer,
        batch_size=cfg.train.batch_size, val_fraction=cfg.data.val_fraction, seed=cfg.seed,
        num_workers=cfg.data.num_workers, maze=cfg.maze.name,
        segmentation=cfg.data.segmentation, batches_multiple_of=cfg.train.accumulate_grad_batches,
        arrival=cfg.data.arrival,
    )
    data.setup("fit")
    system = DiffuserSystem.from_run_config(cfg, data.action_dim, data.obs_dim, data.normalizer)
    if cfg.train.init_from is not None:
        system.chain = chain_of(cfg.train.init_from)
        if resume_from is None:  # a resumed run has its own weights in its checkpoint
            system.model.load_state_dict(start_weights(cfg.train.init_from))
            log.info("starting from %s (step %s, sha256 %s)", cfg.train.init_from,
                     system.chain[0]["global_step"], system.chain[0]["sha256"][:12])

    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "config.yaml", config_to_yaml(cfg))
    t = cfg.train
    checkpointing = ModelCheckpoint(dirpath=ckpt_dir, filename="step{step:08d}",
                                    auto_insert_metric_name=False, every_n_train_steps=t.ckpt_every,
                                    save_top_k=1, monitor=None, save_last=True,
                                    # a copied or moved run overwrites its own last.ckpt
                                    # instead of writing last-v1.ckpt beside a stale one
                                    enable_version_counter=False)
    callbacks: list[L.Callback] = [
        # Before the EMA callback: it must see the EMA weights swapped in for validation.
        PlanningEvalCallback.of_run(cfg),
        _ema_callback(cfg),
        checkpointing,
        LearningRateMonitor(logging_interval="step"),
        _timer(t.max_minutes),
        *([StepProgressBar()] if t.progress else []),
        *extra_callbacks,
    ]
    trainer = L.Trainer(
        accelerator=t.accelerator, devices=t.devices, strategy=t.strategy, precision=t.precision,
        # val_check_interval counts batches; val_every counts optimizer steps
        max_steps=t.max_steps, accumulate_grad_batches=t.accumulate_grad_batches,
        val_check_interval=t.val_every * t.accumulate_grad_batches, check_val_every_n_epoch=None,
        limit_val_batches=t.val_batches, num_sanity_val_steps=0,
        gradient_clip_val=t.grad_clip, log_every_n_steps=t.log_every,
        logger=TensorBoardLogger(save_dir=str(out), name="tensorboard", version="",
                                 default_hp_metric=False),
        callbacks=callbacks, plugins=[AtomicCheckpointIO()],
        enable_progress_bar=t.progress, enable_model_summary=False, default_root_dir=str(out),
    )
    ckpt_path = str(resume_from) if cfg.resume and resume_from is not None else None
    if cfg.resume and ckpt_path is None:
        log.info("resume=true but %s has no checkpoint: starting a new run", out)
    start = time.perf_counter()
    trainer.fit(system, datamodule=data, ckpt_path=ckpt_path, weights_only=True)
    train_seconds = time.perf_counter() - start
    trainer.save_checkpoint(last, weights_only=False)  # the final step, whatever ckpt_every was

    metrics: dict[str, Any] = {
        "run_dir": str(out), "checkpoint": str(last), "global_step": trainer.global_step,
        "train_seconds": round(train_seconds, 1), "commit": git_commit(), "seed": cfg.seed,
    }
    if cfg.eval.final_episodes > 0 and trainer.is_global_zero:
        from vdiff.evaluation.report import evaluate_checkpoint

        result = evaluate_checkpoint(last, episodes=cfg.eval.final_episodes, seed=cfg.eval.seed,
                                     task=cfg.maze.task, progress=t.progress)
        # the training's own cost beside the evaluation's: Timer sums over resumed segments
        timer = next((c for c in trainer.callbacks if isinstance(c, Timer)), None)
        metrics["eval"] = {**result.to_json(), "train_steps": trainer.global_step,
                           "train_seconds": round(timer.time_elapsed("train"), 1) if timer
                           else metrics["train_seconds"]}
        write_text_atomic(out / "eval.json", json.dumps(metrics["eval"], indent=2))
    return metrics
