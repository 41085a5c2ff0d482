"""How close the `learned` scorer's choices come to the `model` scorer's, without a planner.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/learned_scorer_agreement.py MODEL.safetensors
        [--episodes 100] [--k 8] [--weights 0,1,10] [--seed 0]

Candidates are hand-made U-Maze plans (H = 128 rows) from a random free start to the
maze's goal: polylines through 0-2 random cell centres, some along the corridor, some
straight through a wall. Each is scored over 300 steps by the `model` scorer (point mass
and wall map: the reference) and by the learned scorer with and without its map, at each
uncertainty weight. Printed per scorer: the regret of its pick, in the reference's steps
(max reference score minus the reference score of its argmax, mean over episodes), how
often its pick is a reference-best one, and the mean absolute score difference. A proxy for
MPPI's `select`: no diffusion model is involved.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from vdiff.atomic import writable_file  # noqa: E402
from vdiff.dynamics import load_dynamics  # noqa: E402
from vdiff.envs.maps import cell_center, free_cells, get_maze  # noqa: E402
from vdiff.errors import one_line_errors  # noqa: E402
from vdiff.planning import ModelScorer, ScoreContext  # noqa: E402
from vdiff.planning.learned import LearnedScorer  # noqa: E402

HORIZON, STEPS, DT = 128, 300, 0.01


def polyline(points: np.ndarray, horizon: int = HORIZON) -> np.ndarray:
    """[horizon, 4] states along ``points`` at constant speed, velocities from the rows."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    at = np.concatenate([[0], np.cumsum(seg)])
    s = np.linspace(0, at[-1], horizon)
    xy = np.stack([np.interp(s, at, points[:, i]) for i in (0, 1)], 1)
    vel = np.gradient(xy, axis=0) / DT
    vel[-1] = 0.0
    return np.concatenate([xy, vel], 1)


def candidates(maze: str, episodes: int, k: int, seed: int):
    spec = get_maze(maze)
    rng = np.random.default_rng(seed)
    cells = np.array([cell_center(*c) for c in free_cells(spec)])
    goal = np.array(cell_center(*spec.goal_cell))
    starts = cells[rng.integers(len(cells), size=episodes)] + rng.uniform(-0.1, 0.1, (episodes, 2))
    plans = np.empty((episodes, k, HORIZON, 4))
    for e in range(episodes):
        for j in range(k):
            via = cells[rng.integers(len(cells), size=rng.integers(0, 3))]
            via = via + rng.uniform(-0.15, 0.15, via.shape)
            plans[e, j] = polyline(np.vstack([starts[e], via, goal]))
    obs = np.concatenate([starts, np.zeros((episodes, 2))], 1)
    return plans, obs, np.repeat(goal[None], episodes, 0)


def agreement(scores: np.ndarray, reference: np.ndarray) -> dict[str, float]:
    pick = scores.argmax(1)
    picked = reference[np.arange(len(reference)), pick]
    best = reference.max(1)
    return {"regret_steps": float((best - picked).mean()),
            "picks_a_best": float((picked == best).mean()),
            "mean_abs_diff": float(np.abs(scores - reference).mean())}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("model")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--k", type=int, default=8)
    p.add_argument("--weights", default="0,1,10")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None, help="also write the rows here")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="a mistake's traceback, not its one line")
    args = p.parse_args(argv)
    return one_line_errors(p.prog, args.verbose, lambda: run(args))


def run(args: argparse.Namespace) -> int:
    if args.json:
        writable_file(args.json, "--json")
    model = load_dynamics(args.model)  # a missing or broken model file: one line
    maze = model.meta["maze"]
    plans, obs, goal = candidates(maze, args.episodes, args.k, args.seed)
    ctx = ScoreContext(obs=obs, goal=goal, rows=np.zeros(args.episodes, dtype=np.int64),
                       steps_left=np.full(args.episodes, STEPS))
    reference = ModelScorer(maze)(plans, ctx)
    rows = {"random pick": agreement(np.random.default_rng(1).random(reference.shape), reference)}
    for use_map in (True, False):
        def step(s, a, use_map=use_map):
            return model.step(s, a, use_support=use_map)

        for w in (float(x) for x in args.weights.split(",")):
            scores = LearnedScorer(step, uncertainty_weight=w, dtype=torch.float32)(plans, ctx)
            rows[f"learned{'' if use_map else ' without map'}, weight {w:g}"] = agreement(scores, reference)
    print(f"{maze}: {args.episodes} episodes x {args.k} candidates; reference = model scorer "
          f"(mean best {reference.max(1).mean():.1f} steps)")
    for name, row in rows.items():
        print(f"  {name:32s} regret {row['regret_steps']:6.2f} steps, picks a best "
              f"{100 * row['picks_a_best']:5.1f}%, |score - reference| {row['mean_abs_diff']:6.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
