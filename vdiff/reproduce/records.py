"""A cell's committed record (``results/records/<budget>/<maze>/<column>/seed<k>.json``): made
from one evaluation, served again while the cell's config hash is unchanged, or adopted from
the ``eval.json`` a finished run left in its folder."""

from __future__ import annotations

import json
import math
import os
import socket
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from vdiff.config.choices import privileged
from vdiff.config.schema import MAZE_NAMES
from vdiff.provenance import repo_relative
from vdiff.reproduce.cells import BY_KEY, RECORD_VERSION, Cell, comparable, config_hash


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


#: What every record holds, whatever its version: its cell, its key and what it scored.
_FIELDS: dict[str, type | tuple[type, ...]] = {
    "column": str, "maze": str, "seed": int, "budget": str, "config_hash": str,
    "config": dict, "returns": list, "episodes": int, "score_mean": (int, float),
    "score_se": (int, float), "return_mean": (int, float), "return_se": (int, float),
    "success_rate": (int, float)}


def read_json_object(path: Path, what: str) -> dict[str, Any]:
    """The JSON object in ``path``; ValueError naming the file when it is empty, not JSON or
    not an object (a list, say)."""
    text = path.read_text()
    if not text.strip():
        raise ValueError(f"{path}: not a {what} (an empty file)")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not a {what} (invalid JSON: {err})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: not a {what} (a JSON {type(data).__name__}, not an object)")
    return data


def read_record(path: Path, cell: Cell | None = None) -> dict[str, Any]:
    """The record at ``path``, once it is known to be a whole record of a known version and
    column whose summary is that of its own per-episode returns (and, given ``cell``,
    the record of that cell); else ValueError naming the file and what is wrong: a bad
    record is never dropped (its cell would silently lose a seed) nor used as it is."""
    record = read_json_object(path, "record")
    version = record.get("record_version", 1)
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise ValueError(f"{path}: not a known record version ({version!r})")
    if version > RECORD_VERSION:
        raise ValueError(f"{path}: record version {version} is newer than this checkout's "
                         f"{RECORD_VERSION}: update vdiff")
    if record.get("column") not in BY_KEY:
        raise ValueError(f"{path}: its column {record.get('column')!r} is not a column of the "
                         f"table ({', '.join(BY_KEY)})")
    for key, kind in _FIELDS.items():
        if key not in record:
            raise ValueError(f"{path}: not a whole record (no {key!r})")
        if not isinstance(record[key], kind) or isinstance(record[key], bool):
            raise ValueError(f"{path}: {key} is {record[key]!r}, not a record's")
    _check_knowledge(path, record)
    if record["maze"] not in MAZE_NAMES:
        raise ValueError(f"{path}: its maze {record['maze']!r} is not one of {', '.join(MAZE_NAMES)}")
    returns = record["returns"]
    if not all(isinstance(r, (int, float)) and not isinstance(r, bool) and math.isfinite(r)
               for r in returns):
        raise ValueError(f"{path}: returns holds a value that is not a finite number")
    if len(returns) != record["episodes"]:
        raise ValueError(f"{path}: {len(returns)} returns for {record['episodes']} episodes")
    from vdiff.evaluation.scores import summarize

    summary = summarize(returns, record["maze"]) if returns else {}
    for key in ("return_mean", "return_se", "score_mean", "score_se", "success_rate"):
        if key not in summary or not math.isclose(record[key], summary[key], rel_tol=1e-9,
                                                  abs_tol=1e-12):
            raise ValueError(f"{path}: its {key} {record[key]!r} is not that of its own "
                             f"returns ({summary.get(key, 'none')!r})")
    if cell is not None:
        where = (cell.column.key, cell.maze, cell.seed, _budget(cell))
        says = tuple(record[k] for k in ("column", "maze", "seed", "budget"))
        if says != where:
            raise ValueError(f"{path}: the record of {' '.join(map(str, says))}, in the place "
                             f"of {' '.join(map(str, where))}")
    return record


def _check_knowledge(path: Path, record: dict[str, Any]) -> None:
    """A record's knowledge, when it says one, is its column's declared ``knows``, and its
    ``privileged`` flag is that label's; else ValueError naming the file. (Records written
    before they said it get their column's, ``vdiff migrate``.)"""
    knows = record.get("knowledge")
    if knows is None:
        return
    column = BY_KEY[record["column"]]
    if knows != column.knows:
        raise ValueError(f"{path}: it knows {knows!r}, but its column {column.key} knows "
                         f"{column.knows!r} (conf/table/paper.yaml)")
    if privileged(knows) != bool(record.get("privileged")):
        raise ValueError(f"{path}: it knows {knows!r}, but says privileged="
                         f"{record.get('privileged')}")


def _budget(cell: Cell) -> str:
    """The budget's name (a baseline's config names it, a planner's holds its section)."""
    return cell.cfg.budget if cell.column.is_baseline else cell.cfg.budget.name


def check_records(cells: Sequence[Cell], records_dir: str | Path, budget: str) -> None:
    """Every record the table reads, read once before any work (``read_record``): the
    cells' own and any other under ``records_dir/budget`` (one of a column the table does
    not have, say), so that a bad one is named instead of left out."""
    own = {cell.cache: cell for cell in cells}
    for path in sorted(Path(records_dir, budget).glob("*/*/*.json")):
        read_record(path, own.get(path))


def migrate_record(record: dict[str, Any]) -> dict[str, Any]:
    """``record`` in the current ``RECORD_VERSION`` (a new dict when it was older; the
    returns, times and provenance untouched). Version 1 kept its config less a hand-kept
    list of machine keys; version 2 keys it by the schema's declared roles, which also
    leave out labels (``budget``, ``variant``, ``param``, a preset's name),
    ``train.val_batches`` and the other baselines' sections; version 5 holds the planner in
    parts (``config.planner.parts``: each flat setting moved to its part, the recorded
    dynamics sha256 with it, nothing read again). The hash is made again from the stored
    config, nothing is evaluated."""
    from vdiff.config.loading import stored

    version = record.get("record_version", 1)
    if version >= RECORD_VERSION:
        return record
    column = BY_KEY.get(str(record.get("column")))
    kind = "baseline" if column is not None and column.is_baseline else "planner"
    config = stored(record.get("config") or {}) if kind == "planner" else record.get("config") or {}
    # a version-4 config is comparable already: its keys move, its values stay
    config = config if version == 4 else comparable(config, kind)
    out = dict(record, record_version=RECORD_VERSION, config_hash=config_hash(config))
    out["config"] = config  # last, as make_record writes it
    return out


def newer_record(cell: Cell) -> int | None:
    """The version of the cell's committed record when it is newer than this code's
    ``RECORD_VERSION`` (keyed in a way this checkout cannot compute: never served, adopted
    over or replaced), else None."""
    record = _read_json(cell.cache) if cell.cache.is_file() else None
    version = record.get("record_version", 1) if isinstance(record, dict) else None
    return version if isinstance(version, int) and version > RECORD_VERSION else None


def cached_record(cell: Cell) -> dict[str, Any] | None:
    """The cell's cached result when it was made with the same resolved config (records of
    an older version are migrated first; a bad record file is a ValueError, ``read_record``)."""
    record = read_record(cell.cache, cell) if cell.cache.is_file() else None
    record = migrate_record(record) if record is not None else None
    if record is not None and record.get("config_hash") == cell.config_hash:
        return record
    return None


def _train_seconds(folder: Path) -> float | None:
    """Training wall time of a diffusion run: Lightning's Timer in its last checkpoint
    (summed across resumes), else the last line of eval_history.jsonl."""
    ckpt = folder / "checkpoints" / "last.ckpt"
    if ckpt.is_file():
        from vdiff.checkpoints import load_checkpoint_dict

        for key, state in load_checkpoint_dict(ckpt).get("callbacks", {}).items():
            if key.startswith("Timer") and "time_elapsed" in state:
                return round(float(state["time_elapsed"].get("train", 0.0)), 1)
    lines = (folder / "eval_history.jsonl").read_text().splitlines() \
        if (folder / "eval_history.jsonl").is_file() else []
    return json.loads(lines[-1]).get("train_seconds") if lines else None


def make_record(cell: Cell, data: Mapping[str, Any], source: str) -> dict[str, Any]:
    """The committed form of one evaluation (an EvalReport JSON) of a cell: what it scored
    (every episode's return), what produced it (the resolved config and its hash, the
    commit, the seeds, the model) and what it cost (wall times, threads)."""
    import torch

    from vdiff.training.steptime import machine_probe_seconds

    budget = _budget(cell)
    if cell.column.is_baseline:
        train_seconds = data.get("train_wall_seconds")
    elif cell.column.depends:  # an evaluation of another column's training has none of its own
        train_seconds = None
    else:
        train_seconds = data.get("train_seconds") or _train_seconds(cell.folder)
    keys = ("score_mean", "score_se", "return_mean", "return_se", "success_rate", "episodes",
            "returns", "privileged", "knowledge", "reads", "planner", "checkpoint_step", "train_steps",
            "train_finished", "decisions_per_second", "commit", "checkpoint_commit", "eval_seed")
    run_config = data.get("config") or {}
    return {
        "record_version": RECORD_VERSION,
        "column": cell.column.key, "label": cell.column.label, "maze": cell.maze,
        "seed": cell.seed, "budget": budget, "config_hash": cell.config_hash,
        **{k: data.get(k) for k in keys},
        "train_seconds": train_seconds, "eval_seconds": data.get("wall_seconds"),
        # the training's threads are its own config's (not part of the hash); the evaluation's
        # are this process's
        "threads": {"train": (run_config.get("train") or {}).get("num_threads"),
                    "eval": torch.get_num_threads(), "cpu_count": os.cpu_count()},
        "host": socket.gethostname(),
        # this machine's speed when the record was made (dry runs rescale its times by it)
        "machine_probe_s": round(machine_probe_seconds(), 5),
        "run_folder": repo_relative(cell.folder), "source": repo_relative(source),
        "model": repo_relative(cell.release) if cell.release is not None and cell.release.is_file()
        else None,
        "config": cell.config,
    }


def adoptable(cell: Cell) -> dict[str, Any] | None:
    """The ``eval.json`` a finished run left in its folder, when made with the cell's config
    (only for the columns whose result that file is)."""
    if cell.column.depends is not None:
        return None
    path = cell.folder / "eval.json"
    data = _read_json(path) if path.is_file() else None
    if data is None or "returns" not in data:
        return None
    kind = "baseline" if cell.column.is_baseline else "planner"
    if comparable(data.get("config", {}), kind) != cell.config:
        return None
    return make_record(cell, data, source=str(path))


