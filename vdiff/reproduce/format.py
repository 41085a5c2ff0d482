"""The table from its cells' records: a row per (maze, column), the average over mazes, and
its markdown, CSV and JSON forms. A function of the records alone."""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from vdiff import markdown
from vdiff.atomic import write_text_atomic
from vdiff.config.table import Column
from vdiff.reproduce.cells import COLUMNS, MAZE_LABELS, Cell, Options

#: Files written by the table, in the output folder.
TABLE_FILES = ("table.md", "table.csv", "table.json")




def _short(commit: str | None) -> str:
    if not commit:
        return "unknown"
    return commit[:7] + ("+dirty" if commit.endswith("+dirty") else "")


def summarize_column(maze: str, column: Column, cells: Sequence[Cell], seeds: int) -> dict[str, Any]:
    """One (maze, column) entry of the table from its cells."""
    from vdiff.evaluation.scores import summarize_runs

    recorded = [c for c in cells if c.record is not None]
    done = [c.record for c in recorded]
    row: dict[str, Any] = {
        "maze": maze, "column": column.key, "label": column.label,
        "paper": column.paper.get(maze), "seeds": seeds, "seeds_done": len(done),
        "statuses": {f"seed{c.seed}": c.status for c in cells},
    }
    if not done:
        problems = sorted({c.status for c in cells if c.status not in ("not run", "pending")})
        row["status"] = problems[0] if problems else "not run"
        return row
    s = summarize_runs([r["returns"] for r in done], maze)
    se_over = s["se_over"]
    row.update({
        "status": "ok" if len(done) == seeds else f"{len(done)} of {seeds} seeds",
        "score_mean": s["score_mean"], "score_se": s["score_se"], "se_over": se_over,
        "episode_se": s["episode_se"],
        "return_mean": s["return_mean"], "success_rate": s["success_rate"],
        "episodes_per_seed": sorted({r["episodes"] for r in done}),
        "budget": sorted({r["budget"] for r in done}),
        "privileged": any(r.get("privileged") for r in done),
        "commits": sorted({_short(r.get("commit")) for r in done}),
        "checkpoint_steps": [r.get("checkpoint_step") for r in done],
        "train_seconds": _total(r.get("train_seconds") for r in done),
        "eval_seconds": _total(r.get("eval_seconds") for r in done),
        "records": [str(c.cache) for c in recorded],
        "models": [r.get("model") for r in done],
        # records made before planners declared it know what their column says
        "knowledge": sorted({str(r.get("knowledge") or column.knows) for r in done}),
        "per_seed": [{"seed": r["seed"], "score_mean": r["score_mean"],
                      "score_se": r["score_se"]} for r in done],
    })
    return row


def _total(values) -> float | None:
    values = [v for v in values if v is not None]
    return round(sum(values), 1) if values else None


def score_text(row: Mapping[str, Any]) -> str:
    """A cell's score as the table writes it, "mean ± SE between seeds / SE over episodes"
    ("mean ± SE over episodes" for one seed), or its status when it has none."""
    if "score_mean" not in row:
        return row["status"].split(":")[0]
    text = f"{row['score_mean']:.3f} ± {row['score_se']:.3f}"
    if row.get("se_over") != "episodes" and row.get("episode_se") is not None:
        text += f" / {row['episode_se']:.3f}"
    return text


def _cell_text(row: Mapping[str, Any]) -> str:
    text = score_text(row)
    return text if "score_mean" not in row or row["status"] == "ok" else f"{text} ({row['status']})"


def _se_words(row: Mapping[str, Any]) -> str:
    both = row.get("se_over") != "episodes" and row.get("episode_se") is not None
    return f"{row['se_over']} / episodes" if both else row["se_over"]


def _paper(row: Mapping[str, Any]) -> str:
    return "—" if row["paper"] is None else f"{row['paper']:.3f}"


def _minutes(seconds: float | None) -> str:
    return "" if seconds is None else f"{seconds / 60:.1f}"


def format_markdown(table: Mapping[str, Any], out_dir: Path) -> str:
    rows, made = table["rows"], table["made_by"]
    budget, seeds = table["budget"], table["seeds"]
    lines = [
        f"# Table I, reproduced: `{budget}` budget, {seeds} seed{'s' if seeds != 1 else ''}",
        "",
        "Normalized score (1.0 = D4RL's expert), ours as mean ± standard error between seeds / "
        "over episodes (the seeds of a cell play the same episodes, so the second does not "
        "shrink with more seeds; one seed: over episodes alone), the paper's Table I beside "
        "it; a comparison with another system takes the larger. Every number is a run of "
        "vdiff; a cell we did not run says so.",
        "",
    ]
    by_key = {(r["maze"], r["column"]): r for r in rows}
    body = [[MAZE_LABELS[maze], *(f"{_cell_text(by_key[(maze, c.key)])} (paper {_paper(by_key[(maze, c.key)])})"
                                  for c in COLUMNS)] for maze in table["mazes"]]
    avg = {r["column"]: r for r in table.get("average", ())}
    if avg:
        body.append(["Single-task Avg", *(
            (score_text(avg[c.key]) if "score_mean" in avg[c.key] else avg[c.key]["status"])
            + f" (paper {_paper(avg[c.key])})" for c in COLUMNS)])
    lines += markdown.table(["maze", *(c.heading for c in COLUMNS)], body)
    every = []
    for r in rows:
        if "score_mean" not in r:
            status = r["status"].split(" (")[0][:100]  # the full one is in table.json
            every.append([r["maze"], r["label"], status, _paper(r), f"0 of {r['seeds']}", *[""] * 8])
            continue
        links = ", ".join(f"[seed{s['seed']}]({os.path.relpath(p, out_dir)})"
                          for s, p in zip(r["per_seed"], r["records"], strict=True))
        every.append([
            r["maze"], r["label"], f"{_cell_text(r)} (SE over {_se_words(r)})", _paper(r),
            f"{r['seeds_done']} of {r['seeds']}", ", ".join(map(str, r["episodes_per_seed"])),
            ", ".join(r["budget"]), ", ".join(r["knowledge"]),
            ", ".join(sorted({str(s) for s in r["checkpoint_steps"] if s is not None})),
            _minutes(r["train_seconds"]), _minutes(r["eval_seconds"]), ", ".join(r["commits"]), links])
    lines += ["", "## Every column", "",
              *markdown.table(["maze", "column", "ours", "paper", "seeds", "episodes / seed", "budget",
                               "knows", "train steps", "train min", "eval min", "commit", "records"], every)]
    lines += [
        "",
        "- \"knows\": what a column's planner uses beyond the dataset and the goal: "
        "`simulator` (†: it plans on the true MuJoCo simulator), `dynamics+map` (a "
        "hand-written copy of the point mass's equations and the wall map), `none`.",
        "- MPPI plans on the true simulator; CQL and IQL are d3rlpy on our generated datasets. "
        "VD eta=0.5 is the VD eta=0 model sampled with eta=0.5 (eta is read by the sampler "
        "only). VD+MPPI+Replan is the VD eta=0 model under the paper's procedure (the `paper` "
        "preset, conf/planner/paper.yaml: 16 candidates rolled out H-1 steps in the "
        "simulator, weights exp(normalized score / 4), their weighted mean followed, "
        "anchored replanning every H/4 steps while t < H), so it is marked † as the paper's "
        "MPPI is. VD+MPPI (dynamics+map) is ours, not the paper's: the `mppi` preset "
        "(conf/planner/mppi.yaml: 16 candidates arriving on rows (1, 3/4, 1/2, 1/4) x (H-1), "
        "scored on the point mass's equations and the wall map, the best followed, receding "
        "replanning).",
        "- Train and eval minutes are wall time summed over seeds, on whatever machine ran them "
        "(training: Lightning's Timer / d3rlpy's clock; MPPI has no training). The columns "
        "that evaluate the VD eta=0 model have no training time of their own.",
        *([f"- Where our numbers differ from the paper's, and what we believe causes it: "
           f"[{NOTES.name}]({os.path.relpath(NOTES, out_dir)})."]
          if budget == "cpu" and NOTES.is_file() else []),
        f"- Records: `{table['records_dir']}` (one JSON per cell: config, commit, seeds, "
        f"every episode's return); released models: `{table['releases_dir']}`.",
        f"- Made by `{made['command']}` at commit {_short(made['commit'])}; "
        f"this invocation took {made['wall_seconds'] / 60:.1f} minutes.",
    ]
    return "\n".join(lines) + "\n"


CSV_FIELDS = ("maze", "column", "label", "score_mean", "score_se", "se_over", "episode_se", "paper",
              "seeds_done", "seeds", "episodes_per_seed", "budget", "privileged", "knowledge", "status",
              "train_seconds", "eval_seconds", "commits", "records")


def format_csv(rows: Sequence[Mapping[str, Any]]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CSV_FIELDS, lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: (";".join(map(str, v)) if isinstance(v, list) else v)
                         for k, v in r.items() if k in CSV_FIELDS})
    return buf.getvalue()


def average_row(column: Column, rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The mean over the mazes of one column's cells, with SE sqrt(sum SE^2) / n (the
    mazes are independent runs); filled only when every maze has the column."""
    row: dict[str, Any] = {"maze": "avg", "column": column.key, "label": column.label,
                           "paper": column.paper_average, "mazes": [r["maze"] for r in rows]}
    if not rows or any("score_mean" not in r for r in rows):
        missing = [r["maze"] for r in rows if "score_mean" not in r]
        row["status"] = f"needs {', '.join(missing)}" if missing else "not run"
        return row
    n = len(rows)
    row.update({
        "status": "ok" if all(r["status"] == "ok" for r in rows) else "partial seeds",
        "score_mean": sum(r["score_mean"] for r in rows) / n,
        "score_se": math.sqrt(sum(r["score_se"] ** 2 for r in rows)) / n,
        "se_over": "mazes",
    })
    if all(r.get("episode_se") is not None for r in rows):
        row["episode_se"] = math.sqrt(sum(r["episode_se"] ** 2 for r in rows)) / n
    return row


def build_table(cells: Sequence[Cell], mazes: Sequence[str], opts: Options, command: str,
                wall_seconds: float) -> dict[str, Any]:
    """The table as data: a row per (maze, column), the average over mazes, and each cell's
    record file. Only ``made_by`` depends on the invocation: the rest is a function of the
    records."""
    from vdiff.provenance import git_commit

    rows = []
    for maze in mazes:
        for column in COLUMNS:
            mine = [c for c in cells if c.maze == maze and c.column.key == column.key]
            rows.append(summarize_column(maze, column, mine, opts.seeds))
    averages = [average_row(c, [r for r in rows if r["column"] == c.key]) for c in COLUMNS]
    return {
        "budget": opts.budget, "seeds": opts.seeds, "mazes": list(mazes),
        "overrides": list(opts.overrides), "baseline_overrides": list(opts.baseline_overrides),
        "records_dir": str(opts.records_dir), "releases_dir": str(opts.releases_dir),
        "rows": rows, "average": averages,
        "cells": [{"column": c.column.key, "maze": c.maze, "seed": c.seed,
                   "status": c.status, "record": str(c.cache) if c.record else None}
                  for c in cells],
        "made_by": {"command": command, "commit": git_commit(),
                    "wall_seconds": round(wall_seconds, 1)},
    }


def write_table(table: Mapping[str, Any], out_dir: Path) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    texts = (format_markdown(table, out_dir), format_csv(table["rows"]),
             json.dumps(table, indent=2) + "\n")
    paths = [out_dir / name for name in TABLE_FILES]
    for path, text in zip(paths, texts, strict=True):
        write_text_atomic(path, text)
    return paths


# hand-written, about the committed `cpu` table: why our numbers differ from the paper's
NOTES = Path(__file__).resolve().parents[2] / "results" / "table_notes.md"


def default_out_dir(budget: str) -> Path:
    """``results/`` for the committed `cpu` table, ``results/<budget>/`` for the others."""
    return Path("results") if budget == "cpu" else Path("results") / budget


