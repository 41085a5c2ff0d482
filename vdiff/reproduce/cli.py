"""``vdiff reproduce-table``: its options and its command."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from vdiff.checkpoints import RELEASES
from vdiff.config.schema import MAZE_NAMES, ConfigError
from vdiff.reproduce import __doc__ as _DOC
from vdiff.reproduce.cells import COLUMN_KEYS, RECORDS, Options
from vdiff.reproduce.dryrun import _dry_run
from vdiff.reproduce.format import TABLE_FILES, default_out_dir, format_markdown
from vdiff.reproduce.released import from_released
from vdiff.reproduce.run import reproduce_table


def add_parser(sub: argparse._SubParsersAction, help: str) -> None:
    p = sub.add_parser("reproduce-table", help=help,
                       description=_DOC.split("\n\n")[0])
    p.add_argument("overrides", nargs="*", help="key=value for the diffusion columns' runs "
                   "(e.g. eval.final_episodes=50); baseline.KEY=VALUE for MPPI / CQL / IQL")
    p.add_argument("--mazes", nargs="+", default=list(MAZE_NAMES),
                   help="mazes (space or comma separated; default all three)")
    p.add_argument("--columns", nargs="+", default=None,
                   help=f"columns to run (default all): {', '.join(COLUMN_KEYS)}")
    p.add_argument("--budget", default="cpu", help="smoke | cpu | paper | gpu (conf/budget/)")
    p.add_argument("--seeds", type=int, default=3, help="seeds 0 .. N-1 of every column")
    p.add_argument("--run-dir", default="runs", dest="run_dir")
    p.add_argument("--records-dir", default=str(RECORDS), dest="records_dir",
                   help="the result records the table is built from (committed)")
    p.add_argument("--releases-dir", default=str(RELEASES), dest="releases_dir",
                   help="the released models (committed)")
    p.add_argument("--from-released", action="store_true", dest="from_released",
                   help="train nothing: evaluate every recorded cell's released model again "
                        "and compare with its record (table in <run-dir>/released/)")
    p.add_argument("--out-dir", default=None, dest="out_dir",
                   help="where table.md/csv/json go (default results/, results/<budget>/ "
                        "for budgets other than cpu)")
    p.add_argument("--force", action="store_true",
                   help="evaluate again whatever is cached (finished trainings are kept)")
    p.add_argument("--table-only", action="store_true", dest="table_only",
                   help="train and evaluate nothing: the table from what is there")
    p.add_argument("--dry-run", action="store_true", dest="dry_run",
                   help="print what each cell would do, write nothing")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_cmd)


def _split(values: Sequence[str]) -> list[str]:
    return [v for item in values for v in item.replace(",", " ").split()]


#: Switches that cannot both be meant, and why (refused before anything is read or run).
CONTRADICTIONS = {
    ("table_only", "from_released"): "table_only evaluates nothing, from_released evaluates "
                                     "every released model again",
    ("table_only", "force"): "table_only evaluates nothing, force evaluates every cell again",
    ("from_released", "force"): "from_released evaluates every released model again anyway "
                                "and never trains; force would retrain nothing",
    ("dry_run", "from_released"): "dry_run prints what a table run would train and evaluate, "
                                  "not what from_released re-evaluates",
    ("dry_run", "table_only"): "dry_run prints what a table run would train and evaluate; "
                               "table_only runs nothing",
}


def _cmd(args: argparse.Namespace) -> int:
    for (a, b), why in CONTRADICTIONS.items():
        if getattr(args, a) and getattr(args, b):
            raise ConfigError(f"{a}=true and {b}=true contradict each other: {why}")
    overrides = [o for o in args.overrides if not o.startswith("baseline.")]
    baseline = [o.removeprefix("baseline.") for o in args.overrides if o.startswith("baseline.")]
    opts = Options(budget=args.budget, seeds=args.seeds, run_dir=args.run_dir,
                   records_dir=args.records_dir, releases_dir=args.releases_dir,
                   overrides=tuple(overrides), baseline_overrides=tuple(baseline),
                   progress=not args.quiet)
    mazes = _split(args.mazes)
    columns = _split(args.columns) if args.columns else list(COLUMN_KEYS)
    unknown = sorted(set(columns) - set(COLUMN_KEYS)) + sorted(set(mazes) - set(MAZE_NAMES))
    if unknown:
        raise ConfigError(f"{unknown[0]}: not a column ({', '.join(COLUMN_KEYS)}) or maze "
                          f"({', '.join(MAZE_NAMES)})")
    if args.dry_run:
        return _dry_run(mazes, columns, opts, args.force)
    command = "vdiff " + " ".join(sys.argv[1:])
    if args.from_released:
        table = from_released(mazes, columns, opts, out_dir=args.out_dir, command=command,
                              include_mppi=bool(args.columns) and "mppi" in columns)
        for row in table["checks"]:
            if "now" in row:
                print(f"{row['cell']}: {row['status']} (recorded {row['recorded']:.3f} ± "
                      f"{row['recorded_se']:.3f}, now {row['now']:.3f}; "
                      f"{row['episodes_changed']} episodes changed)")
            else:
                print(f"{row['cell']}: {row['status']}")
        return 1 if any(r["status"] == "differs" for r in table["checks"]) else 0
    table = reproduce_table(mazes, columns, opts, out_dir=args.out_dir, force=args.force,
                            run=not args.table_only, command=command)
    out = Path(args.out_dir) if args.out_dir else default_out_dir(opts.budget)
    print(format_markdown(table, out).split("\n## ")[0].rstrip())
    print(f"\nwritten: {', '.join(str(out / n) for n in TABLE_FILES)}")
    failed = [c for c in table["cells"] if str(c.get("status", "")).startswith("failed")]
    return 1 if failed else 0


