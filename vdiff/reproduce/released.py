"""Re-evaluating the released models against their records (``from_released``): nothing
trains, the committed records are only read."""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from vdiff.atomic import existing_dir
from vdiff.config.schema import MAZE_NAMES
from vdiff.reproduce.cells import Cell, Options, resolve_cells
from vdiff.reproduce.format import build_table, write_table
from vdiff.reproduce.records import cached_record, check_records, make_record
from vdiff.reproduce.run import _dependency, _keep, evaluate_model, release_differs

log = logging.getLogger("vdiff.reproduce")


def from_released(mazes: Sequence[str], columns: Sequence[str], opts: Options,
                  out_dir: str | Path | None = None, command: str = "",
                  include_mppi: bool = False) -> dict[str, Any]:
    """Evaluate the released model of every recorded cell again, with the record's own
    settings (evaluation seed, episodes, planner), and compare with the record: the same
    returns on the machine that recorded them, within the cell's SE elsewhere. Nothing
    trains. MPPI has no model (it plans on the simulator): ``include_mppi`` runs it again.
    New records go to ``<run_dir>/released/records``, their table to ``out_dir`` (default
    ``<run_dir>/released``); the committed records are only read."""
    start = time.perf_counter()
    existing_dir(opts.records_dir, "records_dir")
    existing_dir(opts.releases_dir, "releases_dir")
    cells = resolve_cells(mazes, columns, opts)
    check_records(cells, opts.records_dir, opts.budget)
    recorded = {cell.name: cached_record(cell) for cell in cells}
    for cell in cells:  # every model checked before the first evaluation
        if recorded[cell.name] is not None and cell.column.has_model:
            _check_released(cell, recorded[cell.name], opts)
    check = Path(opts.run_dir) / "released"
    checks: list[dict[str, Any]] = []
    for cell in cells:
        row: dict[str, Any] = {"cell": cell.name}
        model = cell.release if cell.column.has_model else None
        if recorded[cell.name] is None:
            row["status"] = "no record"
        elif not cell.column.has_model and not include_mppi:
            row["status"] = "no model (plans on the simulator; columns=mppi runs it again)"
        else:
            data = evaluate_model(cell, model) if model is not None else evaluate_model(
                cell, Path("simulator"))
            cell.cache = check / "records" / cell.cache.relative_to(opts.records_dir)
            fresh = make_record(cell, data, source=str(model or "simulator"))
            _keep(cell, fresh, "re-evaluated")
            row.update(compare_records(recorded[cell.name], fresh))
        checks.append(row)
        log.info("%s: %s", cell.name, row["status"])
    table = build_table(cells, MAZE_NAMES, opts, command, time.perf_counter() - start)
    table["checks"] = checks
    write_table(table, Path(out_dir) if out_dir is not None else check)
    return table


def _check_released(cell: Cell, recorded: Mapping[str, Any], opts: Options) -> None:
    """Refuse, in one line before any evaluation, a recorded cell's release that is missing,
    unreadable, not what its index lists, not the file its record was made with, or of
    another model than the cell's (``checkpoints.check_release``)."""
    from vdiff.checkpoints import check_release, sha256

    model = cell.release
    assert model is not None  # a column with a model has a release path
    if not model.is_file():
        raise FileNotFoundError(f"{model}: no such release, and {cell.cache} was made with it")
    trained = _dependency(cell, opts) if cell.column.depends else cell
    check_release(model, expect=lambda meta: release_differs(trained, meta))
    if recorded.get("model_sha256") not in (None, got := sha256(model)):
        raise ValueError(f"{model}: its sha256 {got[:12]}... is not the "
                         f"{recorded['model_sha256'][:12]}... {cell.cache} was made with: refused")


def compare_records(recorded: Mapping[str, Any], fresh: Mapping[str, Any]) -> dict[str, Any]:
    """How a re-evaluation agrees with its record: ``identical`` (every return), ``within
    SE`` (the score moved by at most the record's SE) or ``differs``."""
    same = list(recorded["returns"]) == list(fresh["returns"])
    delta = float(fresh["score_mean"]) - float(recorded["score_mean"])
    status = "identical" if same else ("within SE" if abs(delta) <= recorded["score_se"]
                                       else "differs")
    changed = sum(a != b for a, b in zip(recorded["returns"], fresh["returns"], strict=False))
    return {"status": status, "recorded": recorded["score_mean"], "recorded_se":
            recorded["score_se"], "now": fresh["score_mean"], "delta": delta,
            "episodes_changed": changed, "recorded_host": recorded.get("host")}


