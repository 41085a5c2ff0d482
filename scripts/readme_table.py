"""README's Table I rows, written from results/table.json (what `vdiff reproduce-table` makes).

    python scripts/readme_table.py            # rewrite README.md's "ours" rows in place
    python scripts/readme_table.py --check    # exit 1 when README.md differs from the table

The README keeps its own layout (one block per maze with the paper's row under ours, a
"knows" row, bold for the best column); only the numbers in the "ours" rows come from here,
so they cannot drift from the committed records. A cell with fewer seeds than the table's
says how many; a few cells carry a fixed note on how they were made (`NOTES`).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from vdiff.reproduce.format import score_text  # noqa: E402

# README row prefix -> maze (None: the Single-task Avg row)
ROWS = {"| ours |": "umaze", "| **Medium** ours |": "medium", "| **Large** ours |": "large",
        "| **Single-task Avg** ours |": None}
NOTES = {("medium", "mppi"): "16 samples", ("large", "mppi"): "12 samples",
         ("medium", "diffuser"): "H = 256", ("large", "diffuser"): "H = 384"}


def _cells(table: Mapping, maze: str | None) -> list[str]:
    if maze is None:
        return [score_text(a) for a in table["average"]]
    out = []
    for r in (r for r in table["rows"] if r["maze"] == maze):
        notes = [f"{r['seeds_done']} seed" + ("s" if r["seeds_done"] > 1 else "")
                 ] if r["seeds_done"] < table["seeds"] else []
        notes += [NOTES[maze, r["column"]]] if (maze, r["column"]) in NOTES else []
        out.append(score_text(r) + (f" ({', '.join(notes)})" if notes else ""))
    return out


def _labels(table: Mapping) -> list[str]:
    maze = table["rows"][0]["maze"]
    return [r["label"] for r in table["rows"] if r["maze"] == maze]


def _header(lines: list[str], i: int) -> list[str]:
    """The column names of the markdown table that holds line ``i`` (marks like † dropped)."""
    j = i
    while j > 0 and not lines[j].startswith("|---"):
        j -= 1
    if j == 0:
        raise ValueError(f"README line {i + 1} is in no markdown table")
    return [c.replace("†", "").strip() for c in lines[j - 1].strip().strip("|").split("|")[1:]]


def refresh(readme: str, table: Mapping) -> str:
    """`readme` with every "ours" row's cells written from `table` (bold kept where it was).

    Cells are matched to columns by position, so the table the row sits in must name the
    table's columns in their order: a README column added, moved or renamed is refused."""
    lines = readme.split("\n")
    labels = _labels(table)
    for i, line in enumerate(lines):
        for prefix, maze in ROWS.items():
            if not line.startswith(prefix):
                continue
            if _header(lines, i) != labels:
                raise ValueError(f"README row {prefix!r}: its table's columns "
                                 f"{_header(lines, i)} are not the table's {labels}")
            old = [c.strip() for c in line[len(prefix):].strip().strip("|").split("|")]
            new = _cells(table, maze)
            if len(old) != len(new):
                raise ValueError(f"README row {prefix!r} has {len(old)} cells, the table "
                                 f"{len(new)} columns")
            new = [f"**{c}**" if o.startswith("**") else c for c, o in zip(new, old, strict=True)]
            lines[i] = f"{prefix} {' | '.join(new)} |"
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true", help="only say whether README.md is current")
    args = p.parse_args(argv)
    readme = ROOT / "README.md"
    text = readme.read_text()
    new = refresh(text, json.loads((ROOT / "results" / "table.json").read_text()))
    if args.check:
        if new != text:
            print("README.md's table differs from results/table.json: "
                  "python scripts/readme_table.py", file=sys.stderr)
            return 1
        return 0
    readme.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
