"""Callbacks: closed-loop evaluation of the planner during training."""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Mapping
from pathlib import Path

import lightning as L
from lightning.pytorch.utilities import rank_zero_only

from vdiff.atomic import write_text_atomic
from vdiff.config.loading import planner_preset
from vdiff.config.schema import EvalConfig, PlannerConfig, RunConfig


class PlanningEvalCallback(L.Callback):
    """At the end of each validation, plan and act in the real environment with the planner
    ``cfg.planner`` describes (open loop, or MPPI + replanning on a small budget such as
    ``planner=mppi eval.planner.k=4 eval.episodes=10``) and log eval/score, eval/success,
    eval/return and eval/decisions_per_second, plus a figure of the rollouts against the
    plans they followed. Each line of ``eval_history.jsonl`` names the planner, what it
    knows beyond the dataset and the goal (``knowledge``) and whether that is the simulator
    (``privileged``).

    Validation runs with the EMA weights swapped in by ``EMAWeightAveraging``; this callback
    must come *before* it in the trainer's callback list so that its ``on_validation_epoch_end``
    runs while those weights are still in place.
    """

    def __init__(self, cfg: EvalConfig, maze: str, task: str = "single",
                 also: Mapping[str, PlannerConfig] | None = None) -> None:
        """``also``: the planner of each preset of ``cfg.also`` on this run's maze and budget
        (``config.loading.planner_preset``; default: on the default maze)."""
        self.cfg, self.maze, self.task = cfg, maze, task
        self.also = dict(also) if also is not None else {
            name: planner_preset(name) for name in cfg.also}
        self.last: dict | None = None
        self._fit_start: float | None = None

    @classmethod
    def of_run(cls, cfg: RunConfig) -> PlanningEvalCallback:
        """The callback of a run: its evaluation, and each preset of ``eval.also`` as it
        evaluates on the run's maze and budget (a preset's per-maze entry applies)."""
        return cls(cfg.eval, cfg.maze.name, cfg.maze.task,
                   also={name: planner_preset(name, cfg) for name in cfg.eval.also})

    def on_train_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._fit_start = time.perf_counter()

    @rank_zero_only
    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking or not self.cfg.enabled:
            return
        self.last = self._evaluate(trainer, pl_module, self.cfg, prefix="eval")
        for name, planner in self.also.items():  # e.g. the mppi preset beside open loop
            also = dataclasses.replace(self.cfg, planner=planner,
                                       episodes=self.cfg.also_episodes, figure=False)
            self._evaluate(trainer, pl_module, also, prefix=f"eval/{name}")

    def _evaluate(self, trainer: L.Trainer, pl_module: L.LightningModule, cfg: EvalConfig,
                  prefix: str) -> dict:
        from vdiff.evaluation.report import evaluate_planner  # env imports stay out of startup

        result = evaluate_planner(pl_module.as_planner(), episodes=cfg.episodes, seed=cfg.seed,
                                 task=self.task, progress=False, eval_cfg=cfg,
                                 keep_paths=cfg.figure)
        summary = result.summary
        metrics = {f"{prefix}/score": float(summary["score_mean"]),
                   f"{prefix}/score_se": float(summary["score_se"]),
                   f"{prefix}/success": float(summary["success_rate"]),
                   f"{prefix}/return": float(summary["return_mean"]),
                   f"{prefix}/decisions_per_second": float(result.meta["decisions_per_second"])}
        pl_module.log_dict(metrics, rank_zero_only=True)
        elapsed = _train_seconds(trainer, self._fit_start)
        row = {"step": trainer.global_step, "train_seconds": elapsed, **summary,
               "planner": result.meta["planner"], "knowledge": result.meta["knowledge"],
               "privileged": result.meta["privileged"]}
        # One line per evaluation: the score-against-training-time curve of the run.
        append_history(Path(trainer.default_root_dir) / "eval_history.jsonl", row)
        if cfg.figure and trainer.logger is not None and hasattr(trainer.logger, "experiment"):
            fig = result.figure(title=f"step {trainer.global_step}, {result.meta['planner']}: "
                                      f"score {metrics[f'{prefix}/score']:.2f}")
            if fig is not None:
                trainer.logger.experiment.add_figure(f"{prefix}/plans", fig, trainer.global_step)
                # when the plans arrive, against the expert and the oracle on the same episodes
                from vdiff.evaluation.arrival import arrival_table, plot_arrival

                trainer.logger.experiment.add_figure(
                    f"{prefix}/arrival", plot_arrival(arrival_table(result, cfg.seed),
                                                      title=f"step {trainer.global_step}"),
                    trainer.global_step)
        return row


def append_history(path: Path, row: dict) -> None:
    """Add ``row`` to the run's eval history, dropping the rows of the same planner at its
    step and later: a run killed after an evaluation and resumed from an earlier checkpoint
    evaluates those steps again, and each (step, planner) must appear once. Atomic."""
    plain = {k: (float(v) if isinstance(v, int | float) and not isinstance(v, bool) else v)
             for k, v in row.items()}
    kept = []
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                old = json.loads(line)
                if old.get("planner") != plain.get("planner") or \
                        float(old.get("step", -1)) < plain["step"]:
                    kept.append(line)
            except (json.JSONDecodeError, AttributeError, TypeError):
                continue  # a line cut by a kill mid-write
    write_text_atomic(path, "".join(f"{line}\n" for line in [*kept, json.dumps(plain)]))


def _train_seconds(trainer: L.Trainer, fit_start: float | None) -> float:
    """Training time so far, counted across resumes when Lightning's Timer runs (max_time)."""
    from lightning.pytorch.callbacks import Timer

    for cb in trainer.callbacks:
        if isinstance(cb, Timer):
            return round(float(cb.time_elapsed("train")), 1)
    return round(time.perf_counter() - fit_start, 1) if fit_start is not None else float("nan")
