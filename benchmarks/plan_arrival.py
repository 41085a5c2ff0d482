"""When do open-loop plans reach the goal, and how far behind do we track them?

    .venv/bin/python benchmarks/plan_arrival.py CKPT [CKPT ...] [--episodes 100] [--seed 0] [--expert]

For each checkpoint: Diffuser's open loop over the evaluation episodes (the same ones as
`vdiff eval`), then the first plan row within 0.5 of the goal, the agent's first step
there, their difference (tracking lag) and the correlation of arrival with the start's
distance to the goal. This is the diagnosis behind results/umaze_cpu/README.md: a plan that puts
the goal (at rest) on row H - 1 arrives late whatever the start. It also counts the
episodes that *lose* their plan (the agent falls more than LOST_GAP behind the plan's
position at some row: it caught on a corner and arrives long after the plan), the start
cells they came from, the plans whose positions enter a wall, and the score of the other
episodes: what the model would score if no plan were lost. Last, the score from each start
cell, and their plain mean: the score's expectation under the reset's uniform draw of the
start cell, free of how many far-arm starts these particular episodes happen to hold.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from vdiff.envs.maps import free_cells, get_maze, is_free, xy_to_cell  # noqa: E402
from vdiff.errors import one_line_errors  # noqa: E402
from vdiff.evaluation.arrival import arrival_table, first_within, plot_arrival  # noqa: E402
from vdiff.evaluation.arrival import summary as arrival_summary  # noqa: E402
from vdiff.evaluation.report import evaluate_planner  # noqa: E402
from vdiff.evaluation.scores import normalized_score, summarize  # noqa: E402
from vdiff.planning.bundle import PlannerBundle, load_planner  # noqa: E402

LOST_GAP = 1.0  # a cell: the agent that falls this far behind its plan has lost it


def start_cells(paths: np.ndarray) -> list[tuple[int, int]]:
    """[N, T, 2] positions -> the maze cell each episode starts in."""
    return [tuple(int(c) for c in xy_to_cell(xy)) for xy in paths[:, 0]]


def arrival(system: PlannerBundle, episodes: int = 100, seed: int = 0, figure: str | None = None,
            label: str = "") -> dict[str, float]:
    r = evaluate_planner(system, episodes=episodes, seed=seed, progress=False, keep_paths=True)
    if figure:  # plans and agent against the expert and the oracle on the same episodes
        arr = arrival_table(r, seed)
        s = arrival_summary(arr)
        plot_arrival(arr, title=f"{label}\nscore {r.summary['score_mean']:.3f}; the plan arrives "
                                f"{s['plan_minus_oracle_mean']:+.0f} rows after the oracle on average"
                     ).savefig(figure, dpi=130)
        print(f"  wrote {figure}: {', '.join(f'{k} {v:.1f}' for k, v in s.items())}", flush=True)
    a = system.action_dim
    plans, goals, paths = np.asarray(r.plans), np.asarray(r.goals), np.asarray(r.paths)
    plan_xy = plans[:, 0, :, a : a + 2]  # [N, H, 2] the first (open-loop: only) plan
    plan_row = first_within(plan_xy, goals, plans.shape[2])
    agent_step = first_within(paths, goals, paths.shape[1])
    start_dist = np.linalg.norm(paths[:, 0] - goals, axis=-1)
    rows = min(plan_xy.shape[1], paths.shape[1])
    gap = np.linalg.norm(paths[:, :rows] - plan_xy[:, :rows], axis=-1).max(1)  # [N]
    lost = gap > LOST_GAP
    maze = get_maze(system.cfg.maze.name)
    starts = start_cells(paths)
    cells = [starts[i] for i in np.flatnonzero(lost)]
    returns = np.asarray(r.returns)
    kept = returns[~lost]
    by_cell = {c: returns[[x == c for x in starts]] for c in sorted(set(starts))}
    cell_scores = {c: (len(v), float(normalized_score(v, maze).mean())) for c, v in by_cell.items()}
    if len(cell_scores) < len(free_cells(maze)):
        print(f"  note: {len(cell_scores)} of the maze's {len(free_cells(maze))} start cells "
              "appear; their equal-weighted mean leaves the others out", flush=True)
    return {"score": r.summary["score_mean"], "score_se": r.summary["score_se"],
            "lost": int(lost.sum()), "lost_start_cells": {c: cells.count(c) for c in sorted(set(cells))},
            "lost_return_mean": float(returns[lost].mean()) if lost.any() else float("nan"),
            "score_without_lost": summarize(kept, maze)["score_mean"] if len(kept) else float("nan"),
            "plans_into_walls": int((~is_free(maze, plan_xy)).any(1).sum()),
            "plan_row_mean": plan_row.mean(), "plan_row_median": float(np.median(plan_row)),
            "agent_step_mean": agent_step.mean(), "agent_step_median": float(np.median(agent_step)),
            "lag": float(np.mean(agent_step - plan_row)),
            "corr_distance_arrival": float(np.corrcoef(start_dist, agent_step)[0, 1]),
            "cell_scores": cell_scores,
            "score_cells_equal": float(np.mean([v for _, v in cell_scores.values()]))}


def expert_arrival(maze: str = "umaze", episodes: int = 100, seed: int = 0) -> dict:
    """{start cell: (episodes, mean step at the goal)} of the waypoint expert on the same
    evaluation episodes: how long the data's own behaviour takes from each start."""
    from vdiff.envs.policies import ExpertPolicy
    from vdiff.evaluation.runner import evaluate

    r = evaluate(ExpertPolicy(maze), maze, episodes=episodes, seed=seed, progress=False,
                 record_paths=True)
    paths = np.asarray(r.paths)
    steps = first_within(paths, np.asarray(r.goals), paths.shape[1])
    cells = start_cells(paths)
    return {c: (cells.count(c), float(np.mean([s for s, x in zip(steps, cells, strict=True)
                                                if x == c])))
            for c in sorted(set(cells))}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoint", nargs="*")
    p.add_argument("--expert", action="store_true",
                   help="also the waypoint expert's arrival step per start cell")
    p.add_argument("--maze", default=None,
                   help="maze of --expert (default: the first checkpoint's, else umaze)")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--figure", default=None,
                   help="also draw each checkpoint's arrivals against the expert's and the oracle's "
                        "(FIGURE, or FIGURE with the checkpoint's index before the suffix when several)")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="a mistake's traceback, not its one line")
    args = p.parse_args(argv)
    return one_line_errors(p.prog, args.verbose, lambda: run(args))


def run(args: argparse.Namespace) -> int:
    # every checkpoint first: a missing or broken one is one line before any episode runs
    systems = [(ckpt, load_planner(ckpt)) for ckpt in args.checkpoint]
    if args.expert:
        maze = args.maze or (systems[0][1].cfg.maze.name if systems else "umaze")
        print(f"expert on {maze} (start cell: episodes, mean step at the goal):",
              {c: (n, round(m, 1)) for c, (n, m) in expert_arrival(maze, episodes=args.episodes,
                                                                      seed=args.seed).items()})
    for i, (ckpt, system) in enumerate(systems):
        figure = args.figure
        if figure and len(systems) > 1:
            figure = str(Path(figure).with_stem(f"{Path(figure).stem}{i}"))
        m = arrival(system, args.episodes, args.seed, figure=figure, label=str(ckpt))
        print(f"{ckpt}: score {m['score']:.3f} ± {m['score_se']:.3f}; plan reaches the goal at row "
              f"{m['plan_row_mean']:.1f} (median {m['plan_row_median']:.0f}); agent at step "
              f"{m['agent_step_mean']:.1f} (median {m['agent_step_median']:.0f}); lag {m['lag']:.1f}; "
              f"corr(start distance, arrival) {m['corr_distance_arrival']:.2f}", flush=True)
        print(f"  lost plans (agent > {LOST_GAP} behind): {m['lost']} episodes, mean return "
              f"{m['lost_return_mean']:.0f}, start cells {m['lost_start_cells']}; plans into "
              f"walls {m['plans_into_walls']}; score of the other episodes "
              f"{m['score_without_lost']:.3f}", flush=True)
        print("  score by start cell (episodes, score):",
              {c: (n, round(v, 3)) for c, (n, v) in m["cell_scores"].items()},
              f"; start cells weighted equally: {m['score_cells_equal']:.3f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
