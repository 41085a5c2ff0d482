"""When do open-loop plans reach the goal, and how far behind do we track them?

    .venv/bin/python benchmarks/plan_arrival.py CKPT [CKPT ...] [--episodes 100] [--seed 0]

For each checkpoint: Diffuser's open loop over the evaluation episodes (the same ones as
`vdiff eval`), then the first plan row within 0.5 of the goal, the agent's first step
there, their difference (tracking lag) and the correlation of arrival with the start's
distance to the goal. This is the diagnosis behind results/umaze_cpu.md: a plan that puts
the goal (at rest) on row H - 1 arrives late whatever the start.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from vdiff.training.evaluate import evaluate_system  # noqa: E402
from vdiff.training.loading import load_system  # noqa: E402

GOAL_RADIUS = 0.5  # Maze2D's reward radius


def first_within(xy: np.ndarray, goals: np.ndarray, missing: int) -> np.ndarray:
    """[N, T, 2] positions, [N, 2] goals -> [N] first index within the goal radius."""
    near = np.linalg.norm(xy - goals[:, None], axis=-1) < GOAL_RADIUS
    return np.where(near.any(1), near.argmax(1), missing)


def arrival(checkpoint: str, episodes: int = 100, seed: int = 0) -> dict[str, float]:
    system = load_system(checkpoint)
    r = evaluate_system(system, episodes=episodes, seed=seed, progress=False, keep_paths=True)
    a = system.action_dim
    plans, goals, paths = np.asarray(r.plans), np.asarray(r.goals), np.asarray(r.paths)
    plan_row = first_within(plans[:, 0, :, a : a + 2], goals, plans.shape[2])
    agent_step = first_within(paths, goals, paths.shape[1])
    start_dist = np.linalg.norm(paths[:, 0] - goals, axis=-1)
    return {"score": r.summary["score_mean"], "score_se": r.summary["score_se"],
            "plan_row_mean": plan_row.mean(), "plan_row_median": float(np.median(plan_row)),
            "agent_step_mean": agent_step.mean(), "agent_step_median": float(np.median(agent_step)),
            "lag": float(np.mean(agent_step - plan_row)),
            "corr_distance_arrival": float(np.corrcoef(start_dist, agent_step)[0, 1])}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoint", nargs="+")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    for ckpt in args.checkpoint:
        m = arrival(ckpt, args.episodes, args.seed)
        print(f"{ckpt}: score {m['score']:.3f} ± {m['score_se']:.3f}; plan reaches the goal at row "
              f"{m['plan_row_mean']:.1f} (median {m['plan_row_median']:.0f}); agent at step "
              f"{m['agent_step_mean']:.1f} (median {m['agent_step_median']:.0f}); lag {m['lag']:.1f}; "
              f"corr(start distance, arrival) {m['corr_distance_arrival']:.2f}", flush=True)


if __name__ == "__main__":
    main()
