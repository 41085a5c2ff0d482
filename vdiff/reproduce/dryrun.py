"""``vdiff reproduce-table --dry-run``: what each cell would do and what it would cost here."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vdiff.lineage import chain_of, chain_text
from vdiff.locks import held_elsewhere
from vdiff.reproduce.cells import Cell, Options, config_hash, resolve_cells
from vdiff.reproduce.records import _read_json, adoptable, cached_record
from vdiff.reproduce.run import (
    MADE_ELSEWHERE,
    _dependency,
    require_gpu,
    usable_release,
    writer_elsewhere_says,
)

Estimate = tuple[float | None, float | None]  # (training, evaluation) minutes; None: unknown


def _plan(cell: Cell, opts: Options, force: bool, cost: Costs) -> tuple[str, Estimate]:
    """What ``obtain`` would do for the cell, in words, and its estimated minutes; nothing
    is written."""
    if not force and cached_record(cell) is not None:
        return "cached" + (" (model released)" if cell.release and cell.release.is_file()
                           else ""), (0.0, 0.0)
    if not force and adoptable(cell) is not None:
        return f"adopt {cell.folder / 'eval.json'}", (0.0, 0.0)
    evaluation = cost.eval_minutes(cell)
    if held_elsewhere(cell.lock):
        return f"{MADE_ELSEWHERE} (it holds the cell's lock)", (None, evaluation)
    if cell.column.depends:
        dependency = _dependency(cell, opts)
        text, (training, _) = _plan(dependency, opts, False, cost)
        if text.startswith(("cached", "adopt")):
            training = 0.0
        # the dependency's own evaluation is its own cell's estimate
        return (f"to evaluate with {' '.join(cell.evaluate)}, the model of "
                f"{dependency.column.key} ({text})"), (training, evaluation)
    busy = writer_elsewhere_says(cell.folder)
    if busy:
        return f"running elsewhere ({busy})", (None, evaluation)
    trained_here = cell.checkpoint is not None and cell.checkpoint.is_file()
    if not trained_here and usable_release(cell) is not None:
        return f"released: evaluate {cell.release}", (0.0, evaluation)
    if not cell.column.has_model:
        return f"to run in {cell.folder} (no training)", (0.0, evaluation)
    if trained_here:
        from vdiff.checkpoints import load_checkpoint_dict

        done = load_checkpoint_dict(cell.checkpoint).get(
            "step" if cell.column.is_baseline else "global_step") or 0
        total = cell.cfg.train.steps if cell.column.is_baseline else cell.cfg.train.max_steps
        if done >= total:
            return f"trained in {cell.folder} (step {done}): evaluate", (0.0, evaluation)
        minutes = cost.train_minutes(cell)
        return (f"to resume in {cell.folder} from step {done} of {total}",
                (None if minutes is None else minutes * (total - done) / total, evaluation))
    return f"to train in {cell.folder}", (cost.train_minutes(cell), evaluation)


class Costs:
    """Estimated minutes per cell. Training: seconds per step of the records of the same
    column and budget on the cell's maze (the wall time as those runs went: their threads,
    their in-training evaluations, a shared machine), else, for a diffusion model never
    trained on that maze, its step cost measured now (a few timed steps, once per model:
    optimizer steps only, so a lower bound). Evaluation: those records' wall times. A
    record that measured its machine (``machine_probe_s``) is rescaled to this one: its
    times times the probe now over the probe then."""

    def __init__(self, opts: Options) -> None:
        self.opts = opts
        self._steps: dict[str, float] = {}
        self._records: list[dict[str, Any]] = [
            r for path in sorted(Path(opts.records_dir, opts.budget).rglob("seed*.json"))
            if (r := _read_json(path)) is not None]
        self.measured = False  # whether any estimate came from timed steps, not records
        self.rescaled = False  # whether any record's times were rescaled to this machine
        self._probe: float | None = None

    def _here(self, record: dict[str, Any]) -> float:
        """How long a second of the record's work takes on this machine now."""
        then = record.get("machine_probe_s")
        if not then:
            return 1.0
        if self._probe is None:
            from vdiff.training.steptime import machine_probe_seconds

            self._probe = machine_probe_seconds()
        self.rescaled = True
        return self._probe / then

    def _similar(self, cell: Cell) -> list[dict[str, Any]]:
        """The records whose cost is the cell's: its column's on its maze; else, for a
        column not run on this maze yet, those of the same planner and scorer on this maze
        (planning, not the model, is what an evaluation costs; a maze's episodes differ in
        length by 2.7x); else its column's on the other mazes."""
        same = [r for r in self._records if r.get("column") == cell.column.key]
        here = [r for r in same if r.get("maze") == cell.maze]
        if here or cell.column.is_baseline:
            return here or same
        planner = _planner(cell.config)
        alike = [r for r in self._records if r.get("maze") == cell.maze
                 and _planner(r.get("config") or {}) == planner]
        return alike or same

    def eval_minutes(self, cell: Cell) -> float | None:
        seconds = [r["eval_seconds"] * self._here(r) for r in self._similar(cell)
                   if r.get("eval_seconds")]
        return sum(seconds) / len(seconds) / 60 if seconds else None

    def train_minutes(self, cell: Cell) -> float | None:
        if not cell.column.has_model:
            return 0.0
        steps = cell.cfg.train.steps if cell.column.is_baseline else cell.cfg.train.max_steps
        timed = [r for r in self._records if r.get("column") == cell.column.key
                 and r.get("train_seconds") and r.get("train_steps")]
        # a baseline's step costs the same on every maze (the same networks and batch); a
        # diffusion model's does not (its horizon is the maze's)
        timed = [r for r in timed if r.get("maze") == cell.maze] or (
            timed if cell.column.is_baseline else [])
        if timed:
            rate = sum(r["train_seconds"] / r["train_steps"] * self._here(r) for r in timed) / len(timed)
            return steps * rate / 60
        if cell.column.is_baseline:
            return None
        from vdiff.training.steptime import measure_step_seconds

        key = config_hash({k: v for k, v in cell.config.items() if k in ("model", "maze", "train")})
        if key not in self._steps:
            self._steps[key] = measure_step_seconds(cell.cfg)
        self.measured = True
        return steps * self._steps[key] / 60


def _planner(config: dict[str, Any]) -> tuple[Any, Any]:
    """A config's planner name and scorer kind (a record of key version 2 names it flat)."""
    planner = (config.get("eval") or {}).get("planner") or {}
    scorer = planner.get("scorer")
    return planner.get("name"), scorer.get("kind") if isinstance(scorer, dict) else scorer


def _dry_run(mazes: Sequence[str], columns: Sequence[str], opts: Options, force: bool) -> int:
    require_gpu(opts.budget)
    # a run may fill new folders, so a missing one is no error here; but a mistyped folder
    # would read as a plan to train everything, so the plan says so first
    for name in ("records_dir", "releases_dir"):
        folder = Path(getattr(opts, name))
        if not folder.is_dir():
            print(f"{name} {folder}: no such folder yet: nothing below is read from it, a "
                  "run would create it")
    cost = Costs(opts)
    total, unknown = 0.0, 0

    def minutes(value: float | None) -> str:
        return "?" if value is None else f"~{value:.0f}"

    counted: set[Path] = set()  # a training several columns evaluate is counted once
    for cell in resolve_cells(mazes, columns, opts):
        text, (training, evaluation) = _plan(cell, opts, force, cost)
        if training and cell.folder in counted:
            training = 0.0
        elif training:
            counted.add(cell.folder)
        unknown += (training is None) + (evaluation is None)
        total += (training or 0.0) + (evaluation or 0.0)
        print(f"{cell.name}: {text}  [train {minutes(training)} min, eval "
              f"{minutes(evaluation)} min; config {cell.config_hash[:12]}]")
        start = None if cell.column.is_baseline else cell.cfg.train.init_from
        if start:  # a model grown over several runs: the runs before this one
            print(f"  continues {chain_text(chain_of(start))}")
    measured = (" and, for a model not trained on its maze yet, its optimizer steps timed now"
                f"{' on a busy machine' if os.getloadavg()[0] > 1.0 else ''}"
                if cost.measured else "")
    rescaled = ("; a record that timed its machine rescaled to this one's speed now"
                if cost.rescaled else "")
    print(f"total: ~{total:.0f} min (training from the seconds per step of the committed "
          f"records of its column{measured}; evaluation from the records' wall times{rescaled})"
          + (f", plus {unknown} estimates unknown (no record of their column yet)"
             if unknown else ""))
    return 0
