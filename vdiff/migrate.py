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
from collections.abc import Iterable
from pathlib import Path

from vdiff.atomic import write_text_atomic

#: Where the repository keeps keyed results (the planner grids under results/planners/MAZE/).
DEFAULT_PATHS = ("results/records", "results/planners")


def migrate(paths: Iterable[str | Path], dry_run: bool = False) -> list[str]:
    """Migrate every keyed result under ``paths``; the changes made (or, with
    ``dry_run``, to be made), one line each."""
    from vdiff.compare import planner_key
    from vdiff.reproduce.records import migrate_record

    changes: list[str] = []
    for root in map(Path, paths):
        files = [root] if root.is_file() else sorted(root.rglob("*.json"))
        for path in files:
            try:
                data = json.loads(path.read_text())
            except (OSError, json.JSONDecodeError):
                continue
            if not isinstance(data, dict):
                continue
            if "column" in data and "config_hash" in data:  # a table record
                new = migrate_record(data)
                if new is not data:
                    changes.append(f"{path}: record version {data.get('record_version', 1)} -> "
                                   f"{new['record_version']} (config hash "
                                   f"{data['config_hash'][:12]} -> {new['config_hash'][:12]})")
                    if not dry_run:
                        write_text_atomic(path, json.dumps(new, indent=2) + "\n")
            elif {"planner_settings", "train_seed", "label"} <= set(data):  # a compared planner
                # (a plain `vdiff eval` result has no label and keeps the name it was given)
                target = path.with_name(
                    f"{planner_key(data['planner_settings'])}-seed{data['train_seed']}.json")
                if target != path:
                    if target.exists():
                        raise FileExistsError(f"{path}: its new name {target.name} is taken")
                    changes.append(f"{path} -> {target.name}")
                    if not dry_run:
                        path.rename(target)
    return changes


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
