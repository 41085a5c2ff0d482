"""``vdiff migrate [PATH ...]``: committed results rewritten to the current key version.

A cache key is a selection of a config by the roles its schema declares
(``vdiff.config.roles``); when a declaration changes a committed key, ``KEY_VERSION`` goes
up and this rewrites what was keyed the old way from what the files themselves store,
evaluating nothing: table records get the hash of their config by the new selection
(``reproduce.records.migrate_record``), the planner comparison's results are renamed to
their settings' new key. Returns, seeds, times and provenance stay as they were.
"""

from __future__ import annotations

import argparse
import json
import re
from collections.abc import Iterable
from pathlib import Path

from vdiff.atomic import existing_dir, write_text_atomic
from vdiff.config.roles import KEY_VERSION

#: Where the repository keeps results: the table's records (results/records/), the planner
#: grids' (results/planners/MAZE/, results/planning_cost/MAZE/), the studies' `vdiff eval`
#: results and records beside their READMEs, and the benchmarks' evaluations.
DEFAULT_PATHS = ("results", "benchmarks/results")

#: A JSON file found in a folder is a result when it has one of these keys; one with none
#: (an audit's output, a baseline's eval.json, the table) is another output and is left
#: alone. A file named on the command line must be a result.
RESULT_KEYS = frozenset({"column", "config_hash", "record_version", "planner_settings"})


def migrate(paths: Iterable[str | Path], dry_run: bool = False) -> list[str]:
    """Migrate every keyed result under ``paths``; the changes made (or, with
    ``dry_run``, to be made), one line each."""
    from vdiff.compare import planner_key
    from vdiff.reproduce.records import migrate_record, read_json_object

    changes: list[str] = []
    labels = grid_labels()
    files: list[tuple[Path, bool]] = []  # each with whether it was named
    for root in map(Path, paths):
        files += [(root, True)] if root.is_file() else [
            (path, False) for path in sorted(existing_dir(root, "migrate").rglob("*.json"))]
    # every file read before any is rewritten; a named one that is not a result, or a found
    # one that looks like one but is not (it may be a damaged one), is named, never skipped
    read = []
    for path, named in files:
        data = read_json_object(path, "result") if named else _found(path)
        if data is not None:
            read.append((path, _result(path, data)))
    for path, data in read:
        if _is_record(data):  # a table record, whole, of a version this checkout knows
            # recorded before records said what the planner knew
            known = _known(path, data) if data.get("knowledge") is None else data
            new = migrate_record(known)
            if new is not known:
                changes.append(f"{path}: record version {data.get('record_version', 1)} -> "
                               f"{new['record_version']} (config hash "
                               f"{data['config_hash'][:12]} -> {new['config_hash'][:12]})")
            if known is not data:
                changes.append(f"{path}: knowledge None -> {known['knowledge']!r} (its column's)")
            if new is not data:
                if not dry_run:
                    write_text_atomic(path, json.dumps(new, indent=2) + "\n")
        elif not {"train_seed", "label"} <= set(data):  # a plain `vdiff eval` result: its
            # planner's settings in parts, under the name it was given
            new = _in_parts(path, data)
            if new is not data:
                changes.append(f"{path}: its planner in parts (key version {KEY_VERSION})")
                if not dry_run:
                    _rewrite(path, new)
        else:  # a compared planner
            moved = _in_parts(path, data)
            key = planner_key(moved["planner_settings"]) + _sampling(path)  # its row's key
            new = _described(path, moved, _label(labels, path, key))
            if new is not data:
                changes.append(f"{path}: " + ", ".join(
                    [*([f"its planner in parts (key version {KEY_VERSION})"]
                       if moved is not data else []),
                     *(f"{field} {data.get(field)!r} -> {new[field]!r}"
                       for field in ("label", "knowledge") if new[field] != data.get(field))]))
                if not dry_run:
                    _rewrite(path, new)
            target = path.with_name(f"{key}-seed{data['train_seed']}.json")
            if target != path:
                if target.exists():
                    raise FileExistsError(f"{path}: its new name {target.name} is taken")
                changes.append(f"{path} -> {target.name}")
                if not dry_run:
                    path.rename(target)
    return changes


#: A compared planner's file name: its planner key (``compare.planner_key``), the digest
#: of its row's sampling settings when the row gives any (``compare.Row.key``), its seed.
_NAME = re.compile(r"^.+?-[0-9a-f]{10}(?P<sampling>(?:-[0-9a-f]{8})?)-seed\d+\.json$")


def _sampling(path: Path) -> str:
    """The sampling part of a compared planner's file name (``-e556d0f2``), kept by a new
    planner key; '' when it has none."""
    match = _NAME.match(path.name)
    return match.group("sampling") if match else ""


def _rewrite(path: Path, data: dict) -> None:
    """``data`` written over the result at ``path`` as it was laid out (its indent, its last
    newline), so that a migration's diff is the settings it moved."""
    text = path.read_text()
    lines = text.splitlines()
    indent = len(lines[1]) - len(lines[1].lstrip(" ")) if len(lines) > 1 else None
    end = "\n" if text.endswith("\n") else ""
    write_text_atomic(path, json.dumps(data, indent=indent) + end)


def _in_parts(path: Path, data: dict) -> dict:
    """A planner result with its ``planner_settings`` and the run config it stores (the
    model's, ``config``) in parts (``config.planner.parts``: the flat settings of key
    version 2 moved, their values as they were); ``data`` when they are already."""
    from vdiff.config.loading import stored
    from vdiff.config.planner import parts
    from vdiff.config.schema import ConfigError

    new = dict(data)
    try:
        new["planner_settings"] = parts(dict(data["planner_settings"]))
        if isinstance(data.get("config"), dict):
            new["config"] = stored(data["config"])
    except ConfigError as err:  # a retired setting
        raise ValueError(f"{path}: its planner's settings cannot be moved to parts "
                         f"({err})") from None
    return data if new == data else new


def _found(path: Path) -> dict | None:
    """A JSON file found in a folder: its object when it may be a result (``RESULT_KEYS``),
    None when it is another output (a list, an object with none of them); an empty or
    invalid file is named (``read_json_object``)."""
    from vdiff.reproduce.records import read_json_object

    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError:
        data = None
    if isinstance(data, list) or (isinstance(data, dict) and not RESULT_KEYS & set(data)):
        return None
    return read_json_object(path, "result")


def _is_record(data: dict) -> bool:
    return "column" in data and "config_hash" in data


def _result(path: Path, data: dict) -> dict:
    """``data`` read from ``path`` when it is a result: a table record ``read_record``
    accepts, or a planner result (a compared one, or a plain ``vdiff eval`` one)."""
    from vdiff.reproduce.records import read_record

    if _is_record(data):
        return read_record(path)
    if "planner_settings" not in data:
        raise ValueError(f"{path}: neither a table record nor a planner result")
    return data


def _known(path: Path, record: dict) -> dict:
    """A table record written before records said what the planner knew, with its column's
    declared knowledge (conf/table, checked against the baselines' registry), which must
    agree with the record's own ``privileged``."""
    from vdiff.reproduce.cells import BY_KEY

    column = BY_KEY[record["column"]]  # a known column: read_record checked it
    return dict(record, knowledge=_agreeing(path, str(column.knows), "its column", record))


def _agreeing(path: Path, knows: str, whose: str, result: dict) -> str:
    """``knows``, when it agrees with the result's own ``privileged`` flag; else ValueError."""
    from vdiff.config.choices import privileged

    if privileged(knows) != bool(result.get("privileged")):
        raise ValueError(f"{path}: {whose} knows {knows}, but the "
                         f"{'record' if 'column' in result else 'result'} says "
                         f"privileged={result.get('privileged')}")
    return knows


def grid_labels() -> dict[str, dict[str, str]]:
    """The label of every row of each planner grid (conf/compare/NAME.yaml), by grid and key,
    as composed on each maze (a preset's per-maze settings are part of the key); a grid that
    does not compose on a maze has no rows there."""
    from vdiff.compare import load_grid
    from vdiff.config import ConfigError
    from vdiff.config.loading import conf_dir
    from vdiff.config.schema import MAZE_NAMES

    labels: dict[str, dict[str, str]] = {}
    for grid in sorted((conf_dir() / "compare").glob("*.yaml")):
        for maze in MAZE_NAMES:
            try:
                labels.setdefault(grid.stem, {}).update(
                    (row.key, row.label) for row in load_grid(grid.stem, maze=maze))
            except ConfigError:
                continue
    return labels


def _label(labels: dict[str, dict[str, str]], path: Path, key: str) -> str | None:
    """The label of the row ``key`` of the grid a compared result was written for: ``vdiff
    compare`` writes a grid's results to a folder of its name; elsewhere any grid's row."""
    if path.parent.name in labels:
        return labels[path.parent.name].get(key)
    return next((rows[key] for rows in labels.values() if key in rows), None)


def _described(path: Path, data: dict, label: str | None) -> dict:
    """A compared planner's result with its grid row's label (a row relabelled since it was
    measured) and, written before results declared it, the knowledge its planner's parts
    declare (``planning.build.declared_knowledge`` of its stored settings), which a result
    that says one must say; ``data`` when unchanged."""
    from vdiff.config.loading import to_validated
    from vdiff.config.planner import PlannerConfig
    from vdiff.planning.build import declared_knowledge

    new = dict(data)
    if label is not None:
        new["label"] = label
    says = data.get("knowledge")
    try:
        knows = str(declared_knowledge(to_validated(data["planner_settings"], PlannerConfig)))
    except (TypeError, ValueError) as err:  # a retired setting
        raise ValueError(f"{path}: its planner's knowledge cannot be told from its settings "
                         f"({type(err).__name__}: {err})") from None
    if says is not None and says != knows:
        raise ValueError(f"{path}: it knows {says!r}, but its planner's parts read {knows!r}")
    new["knowledge"] = _agreeing(path, knows, "its planner", data)
    return data if new == data else new


def add_parser(sub: argparse._SubParsersAction, help: str) -> None:
    p = sub.add_parser("migrate", help=help)
    p.add_argument("paths", nargs="*", default=list(DEFAULT_PATHS),
                   help=f"folders or files of results (default: {' '.join(DEFAULT_PATHS)})")
    p.add_argument("--check", action="store_true",
                   help="change nothing; exit 1 when something would be migrated")
    p.set_defaults(func=_cmd_migrate)


def _cmd_migrate(args: argparse.Namespace) -> int:
    changes = migrate(args.paths, dry_run=args.check)
    for line in changes:
        print(line)
    print(f"{len(changes)} result(s) {'to migrate' if args.check else 'migrated'}")
    return 1 if args.check and changes else 0
