"""Score against planning cost: the rows of a cost grid (conf/compare/cost_<maze>.yaml) paired
episode by episode with its preset's first row (that preset today), and the Pareto figure.

    .venv/bin/python benchmarks/planning_cost.py grid=cost_umaze out=results/planning_cost/umaze

Reads the grid's results (`vdiff compare ... grid=GRID out=OUT`), writes OUT/GRID_paired.md
(per row: score ± SE over episodes, the paired difference to row 0 ± its SE, the denoiser
rows per episode and their fraction of row 0's, wall seconds per 100 episodes) and
OUT/GRID_pareto.png (score against denoiser rows per episode, log scale). Rows of several
training seeds pair each seed with row 0's same seed and pool the differences.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
from vdiff import markdown  # noqa: E402
from vdiff.atomic import write_text_atomic  # noqa: E402
from vdiff.compare import grid_maze, load_grid  # noqa: E402
from vdiff.envs.maps import normalized_score  # noqa: E402
from vdiff.evaluation.scores import standard_error  # noqa: E402


def _results(out: Path, key: str) -> dict[int, dict]:
    found = {}
    for path in sorted(out.glob(f"{key}-seed*.json")):
        data = json.loads(path.read_text())
        found[int(data.get("train_seed", path.stem.rsplit("seed", 1)[1]))] = data
    return found


def paired_rows(grid: str, out: Path) -> list[dict]:
    folder = out / grid
    rows = load_grid(grid, maze=grid_maze([], folder))  # the rows as built on the results' maze
    firsts: dict[str, str] = {}  # a row pairs with its preset's first row (today's planner)
    table = []
    for row in rows:
        first = firsts.setdefault(row.planner.name, row.label)
        base = _results(folder, next(r.key for r in rows if r.label == first))
        mine = _results(folder, row.key)
        seeds = sorted(set(mine) & set(base))
        if not seeds:
            continue
        maze = mine[seeds[0]]["maze"]
        scores = np.concatenate([normalized_score(np.asarray(mine[s]["returns"], float), maze)
                                 for s in seeds])
        diffs = scores - np.concatenate([normalized_score(np.asarray(base[s]["returns"], float),
                                                          maze) for s in seeds])
        per_ep = [mine[s]["plan_stats"]["denoiser_rows"] / mine[s]["episodes"] for s in seeds]
        base_rows = [base[s]["plan_stats"]["denoiser_rows"] / base[s]["episodes"] for s in seeds]
        table.append({
            "label": row.label, "against": first, "seeds": seeds, "episodes": int(scores.size),
            "score": float(scores.mean()), "score_se": standard_error(scores),
            "paired": float(diffs.mean()), "paired_se": standard_error(diffs),
            "rows_per_episode": float(np.mean(per_ep)),
            "cost_fraction": float(np.mean(per_ep) / np.mean(base_rows)),
            "s_per_100": float(np.mean([mine[s]["wall_seconds"] * 100 / mine[s]["episodes"]
                                        for s in seeds])),
            "commits": sorted({mine[s].get("commit", "")[:7] for s in seeds}),
        })
    return table


def write(grid: str, out: Path) -> list[Path]:
    table = paired_rows(grid, out)
    body = [[r["label"], f"{r['score']:.3f} ± {r['score_se']:.3f}",
             f"{r['paired']:+.3f} ± {r['paired_se']:.3f}", f"{r['rows_per_episode'] / 1e3:.0f}k",
             f"{r['cost_fraction']:.2f}", f"{r['s_per_100']:.0f}",
             ", ".join(map(str, r["seeds"])), ", ".join(r["commits"])] for r in table]
    text = "\n".join([
        f"# {grid}: score against planning cost", "",
        f"Every row against its preset's first row, episode by episode "
        f"(`benchmarks/planning_cost.py "
        f"grid={grid} out={out}`; results in [{grid}/]({grid}/)). Score ± SE over episodes; "
        "paired: the row's score less that row's on the same episodes, ± the SE of "
        "that difference. Denoiser rows per episode: episodes x candidates x denoising steps "
        "x H summed over the episode's plans, the machine-free cost; its fraction of that "
        "row's; wall seconds per 100 episodes on the machine as it was (shared with a "
        "training run and other jobs, so only rough).", "",
        *markdown.table(["planner", "score", "paired", "denoiser rows / ep", "cost", "s / 100 ep",
                         "train seeds", "commit"], body), ""])
    paths = [out / f"{grid}_paired.md", out / f"{grid}_pareto.png"]
    write_text_atomic(paths[0], text)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for r in table:
        ax.errorbar(r["rows_per_episode"], r["score"], yerr=r["score_se"], fmt="o", capsize=3,
                    color="C3" if r["label"] == r["against"] else "C0")
        ax.annotate(r["label"][:38], (r["rows_per_episode"], r["score"]), fontsize=7,
                    xytext=(4, 4), textcoords="offset points")
    ax.set_xscale("log")
    ax.set_xlabel("denoiser rows per episode (log)")
    ax.set_ylabel("normalized score (± SE over episodes)")
    ax.set_title(f"{grid}: score against planning cost (red: each preset today)")
    fig.tight_layout()
    fig.savefig(paths[1], dpi=120)
    return paths


def main(argv: list[str] | None = None) -> int:
    opts = {"grid": None, "out": None}
    for word in sys.argv[1:] if argv is None else argv:
        key, eq, value = word.partition("=")
        if not eq or key not in opts:
            print(f"planning_cost: error: {word}: expected grid=NAME or out=FOLDER", file=sys.stderr)
            return 2
        opts[key] = value
    if not opts["grid"] or not opts["out"]:
        print("planning_cost: error: grid= and out= are both needed", file=sys.stderr)
        return 2
    for path in write(opts["grid"], Path(opts["out"])):
        print(f"written: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
