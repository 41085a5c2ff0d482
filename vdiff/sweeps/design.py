"""The study's designs: the grid and cross cells, the cross design's bookkeeping across
workers (enqueue the missing cells, drop a trial without a cell of its own), the samplers."""

from __future__ import annotations

import contextlib
import itertools
import logging
from collections.abc import Sequence
from typing import Any

import optuna
from optuna.trial import TrialState

log = logging.getLogger("vdiff.sweeps")

FINISHED = (TrialState.COMPLETE, TrialState.PRUNED)


def grid_space(space: dict[str, Any]) -> dict[str, list]:
    """The cells of ``--sampler grid``: eta takes the values of ``--eta-grid``."""
    grid = {"parameterization": space["parameterization"], "T": space["T"], "H": space["H"],
            "eta": space["eta_grid"]}
    if len(space["sampling_fraction"]) > 1:
        grid["sampling_fraction"] = space["sampling_fraction"]
    return grid


def cross_cells(space: dict[str, Any]) -> list[dict[str, Any]]:
    """The cells of ``--sampler cross``: the grid's cells on the two lines through the full
    budget (every T at the largest H, every H at the largest T), which are all that the
    "smallest T and H" answer reads; the full-budget cell once."""
    grid = grid_space(space)
    t_full, h_full = max(space["T"]), max(space["H"])
    # the full budget first (every answer is measured against it), then the dearest cells;
    # every parameterization at each before the next, so a cut-short study still compares
    lines = sorted({(t, h_full) for t in space["T"]} | {(t_full, h) for h in space["H"]},
                   key=lambda th: (-th[0] * th[1], th))
    rest = {k: v for k, v in grid.items() if k not in ("T", "H", "parameterization")}
    return [{"parameterization": p, **dict(zip(rest, values, strict=True)), "T": t, "H": h}
            for values in itertools.product(*rest.values()) for t, h in lines
            for p in grid["parameterization"]]


def _same_cell(params: dict[str, Any], cell: dict[str, Any]) -> bool:
    return all(params.get(k) == v for k, v in cell.items())


LIVE = (*FINISHED, TrialState.RUNNING, TrialState.WAITING)


def _cell_params(trial: optuna.trial.FrozenTrial) -> dict[str, Any]:
    return {**trial.system_attrs.get("fixed_params", {}), **trial.params}


def enqueue_cross(study: optuna.Study, space: dict[str, Any]) -> int:
    """Enqueue every cross cell that no trial (finished, running or waiting) has; return the
    number of waiting cells. A failed trial's cell is enqueued again, and so is the cell of a
    trial whose worker died (no heartbeat for 3 beats: ``fail_stale_trials``)."""
    optuna.storages.fail_stale_trials(study)
    have = [_cell_params(t) for t in study.get_trials(deepcopy=False, states=LIVE)]
    for cell in cross_cells(space):
        if not any(_same_cell(params, cell) for params in have):
            study.enqueue_trial(cell)
    return len(study.get_trials(deepcopy=False, states=(TrialState.WAITING,)))


class NoCellLeft(Exception):
    """A cross-design trial that has no cell of its own: sampled because another worker took
    the last waiting cell, or a duplicate that two workers enqueued at the same moment."""


def check_cross_cell(study: optuna.Study, number: int, values: dict[str, Any],
                     cells: Sequence[dict[str, Any]]) -> None:
    """Raise NoCellLeft unless ``values`` is a cross cell that no earlier live trial has."""
    cell = next((c for c in cells if _same_cell(values, c)), None)
    if cell is None:
        raise NoCellLeft("every cross cell is taken")
    for t in study.get_trials(deepcopy=False, states=LIVE):
        if t.number < number and _same_cell(_cell_params(t), cell):
            raise NoCellLeft(f"trial {t.number} has this cell")


class _QuietNoCellLeft(logging.Filter):
    """Optuna logs a caught exception with its traceback; a NoCellLeft is routine."""

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        if isinstance(exc, NoCellLeft):
            log.info("a trial without a cell of its own was dropped: %s", exc)
            return False
        return True


@contextlib.contextmanager
def quiet_no_cell_left():
    """Optuna's report of a dropped NoCellLeft trial as one info line of ours, not its
    warning with a traceback: a filter on the handlers of Optuna's library logger
    ("optuna", where ``optuna.logging`` puts its default handler), which see the records of
    all its modules."""
    quiet = _QuietNoCellLeft()
    handlers = list(logging.getLogger("optuna").handlers)
    for handler in handlers:
        handler.addFilter(quiet)
    try:
        yield
    finally:
        for handler in handlers:
            handler.removeFilter(quiet)


def stop_when_no_cell_waits(study: optuna.Study, _trial) -> None:
    """A cross-design worker stops once no cell waits (the others are running elsewhere),
    instead of starting trials that could only fail. A dead worker's trial is retried by
    the next run of the command (``enqueue_cross``)."""
    optuna.storages.fail_stale_trials(study)
    if not study.get_trials(deepcopy=False, states=(TrialState.WAITING,)):
        study.stop()


def make_sampler(kind: str, space: dict[str, Any], seed: int | None) -> optuna.samplers.BaseSampler:
    if kind == "grid":
        return optuna.samplers.GridSampler(grid_space(space), seed=seed)
    if kind in ("random", "cross"):  # cross: every trial is an enqueued cell
        return optuna.samplers.RandomSampler(seed=seed)
    return optuna.samplers.TPESampler(seed=seed, multivariate=True)
