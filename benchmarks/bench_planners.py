"""What planning costs, per Table I planner column and maze, on the released models.

    .venv/bin/python benchmarks/bench_planners.py [mazes=umaze,medium,large]
        [columns=vd_mppi_model,vd_mppi_learned,vdiff,vd_mppi] [episodes=20] [threads=1]
        [out=results/planning_cost/bench.json] [eval.KEY=VALUE ...]

For each (column, maze): the planner exactly as the table's cell evaluates it (its resolved
config, `vdiff.reproduce.cells.resolve_cell`, seed 0's release; `eval.*` words on the
command line change it for every row, e.g. `eval.planner.sampling_steps=8`), on held-out episodes
(evaluation seed 1):

- `s_per_100_episodes`: the wall seconds of `episodes` episodes stepped and planned together
  (as `vdiff eval` runs them), scaled to 100 (planning is batched over episodes, so the cost
  grows about linearly with them);
- `decision_ms`: the latency of one planning decision of one episode (K candidates, batch 1):
  sampling and scoring seconds per planning call of a one-episode run, cold and warm replans
  together;
- `denoiser_rows_per_episode`: the machine-free cost (episodes x K x denoising steps x H,
  summed over the episode's plans);
- `matmul_gflops`: this machine's 2048 x 2048 fp32 matmul rate at the same threads, so a
  ratio can be compared across machines.

Not a test: a benchmark (minutes for U-Maze, tens of minutes for all mazes). Time it on a
quiet machine; the JSON names the load average it ran under.
"""

from __future__ import annotations

import json
import os
import platform
import sys
from pathlib import Path
from typing import Any

import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))
from bench_model import matmul_gflops  # noqa: E402

from vdiff.atomic import write_text_atomic  # noqa: E402
from vdiff.config import ConfigError, load_config  # noqa: E402
from vdiff.config.table import load_table  # noqa: E402
from vdiff.evaluation.report import evaluate_planner  # noqa: E402
from vdiff.planning.bundle import load_planner  # noqa: E402
from vdiff.provenance import git_commit  # noqa: E402
from vdiff.reproduce.cells import BY_KEY, Options, resolve_cell  # noqa: E402

DEFAULTS = {"mazes": "umaze,medium,large", "columns": "vd_mppi_model,vd_mppi_learned,vdiff,vd_mppi",
            "episodes": "20", "threads": "1", "out": "results/planning_cost/bench.json",
            "seed": "1"}


def parse(argv: list[str]) -> tuple[dict[str, str], list[str]]:
    """(options, eval.* words); an unknown key or a word that is not key=value: one line."""
    opts, words = dict(DEFAULTS), []
    for word in argv:
        key, eq, value = word.partition("=")
        if not eq:
            raise ConfigError(f"{word}: expected key=value")
        if key.startswith("eval."):
            words.append(word)
        elif key in opts:
            opts[key] = value
        else:
            raise ConfigError(f"{key}: not an option of bench_planners ({', '.join(DEFAULTS)}, eval.*)")
    return opts, words


def eval_config(column: str, maze: str, words: list[str]):
    """The table cell's evaluation config (seed 0's), with ``words`` applied on top."""
    cell = resolve_cell(BY_KEY[column], maze, 0, Options(progress=False))
    cfg = cell.evaluated or cell.cfg
    if words:  # the cell's own overrides, then the benchmark's
        cfg = load_config([f"maze={maze}", "budget=cpu", *cell.column.train,
                           *cell.evaluate, *words])
    return cell, cfg.eval


def measure(column: str, maze: str, episodes: int, seed: int, words: list[str]) -> dict[str, Any]:
    cell, ev = eval_config(column, maze, words)
    bundle = load_planner(cell.release)
    one = evaluate_planner(bundle, episodes=1, seed=seed, progress=False, eval_cfg=ev)
    stats = one.meta["plan_stats"]
    many = evaluate_planner(bundle, episodes=episodes, seed=seed, progress=False, eval_cfg=ev)
    rows = many.meta["plan_stats"]["denoiser_rows"]
    return {
        "column": column, "maze": maze, "release": str(cell.release), "episodes": episodes,
        "eval_seed": seed, "planner": many.meta.get("planner"), "k": ev.planner.k,
        "sampling_steps": ev.cold_steps(bundle.cfg.diffusion.n_timesteps),
        "warm_start": ev.planner.replan.warm_start,
        "score_mean": many.summary["score_mean"], "score_se": many.summary["score_se"],
        "s_per_100_episodes": round(many.wall_seconds * 100 / episodes, 1),
        "decision_ms": round(1000 * (stats["sample_seconds"] + stats["score_seconds"])
                             / max(stats["sample_calls"], 1), 1),
        "planning_calls_per_episode": stats["sample_calls"],
        "denoiser_rows_per_episode": rows // episodes,
    }


def main(argv: list[str] | None = None) -> int:
    try:
        opts, words = parse(sys.argv[1:] if argv is None else argv)
        mazes, columns = opts["mazes"].split(","), opts["columns"].split(",")
        known = {c.key for c in load_table().columns}
        bad = [c for c in columns if c not in known or BY_KEY[c].is_baseline]
        if bad:
            raise ConfigError(f"columns: {bad} are not planner columns of conf/table/paper.yaml")
    except ConfigError as err:
        print(f"bench_planners: error: {err}", file=sys.stderr)
        return 2
    threads = int(opts["threads"])
    torch.set_num_threads(threads)
    rows = []
    for maze in mazes:
        for column in columns:
            row = measure(column, maze, int(opts["episodes"]), int(opts["seed"]), words)
            rows.append(row)
            print(json.dumps(row), flush=True)
    data = {"commit": git_commit(), "host": platform.node(), "threads": threads,
            "load_average": os.getloadavg()[0], "matmul_gflops": round(matmul_gflops(torch.device("cpu")), 1),
            "eval_words": words, "rows": rows}
    write_text_atomic(Path(opts["out"]), json.dumps(data, indent=1) + "\n")
    print(f"written: {opts['out']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
