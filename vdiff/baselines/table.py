"""The baselines' results beside the paper's Table I, as markdown.

    python -m vdiff.baselines.table [RUN_DIR]     # every runs/<maze>/<baseline>-*/seed*/eval.json

One row per (maze, baseline run folder): our normalized score (mean over training seeds,
with the standard error between seeds when there are several, else over episodes), the
paper's score, episodes, seeds and whether the baseline used the true dynamics.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vdiff import markdown
from vdiff.baselines.config import BASELINE_NAMES

TAGS = tuple(f"{n}-" for n in BASELINE_NAMES)


def collect_results(run_dir: str | Path = "runs") -> list[dict[str, Any]]:
    """Every baseline ``eval.json`` below ``run_dir`` (planner runs are skipped)."""
    out = []
    for path in sorted(Path(run_dir).glob("*/*/seed*/eval.json")):
        if path.parent.parent.name.startswith(TAGS):
            out.append(json.loads(path.read_text()))
    return out


def _row(results: list[dict[str, Any]]) -> dict[str, Any]:
    from vdiff.evaluation.scores import summarize_runs

    first = results[0]
    return {**summarize_runs([r["returns"] for r in results], first["maze"]), "first": first}


def format_table(results: Sequence[dict[str, Any]]) -> str:
    """Markdown: maze, baseline, budget, ours +- SE, paper, episodes, seeds, privileged."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in results:
        groups[(r["maze"], Path(r["run_dir"]).parent.name)].append(r)
    body = []
    for (maze, tag), rs in sorted(groups.items()):
        row = _row(rs)
        paper = rs[0].get("paper_score")
        body.append([maze, tag, f"{row['score_mean']:.3f} +- {row['score_se']:.3f}",
                     "" if paper is None else f"{paper:.3f}", row["episodes"], row["seeds"],
                     "yes" if rs[0].get("privileged") else "no"])
    return "\n".join(markdown.table(["maze", "baseline", "ours (score +- SE)", "paper", "episodes", "seeds",
                                      "true dynamics"], body))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", nargs="?", default="runs")
    args = parser.parse_args(argv)
    print(format_table(collect_results(args.run_dir)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
