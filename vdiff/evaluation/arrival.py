"""How long trips take: the plan's arrival row and the agent's arrival step against the
expert's and the oracle's on the same evaluation episodes.

A plan conditioned on the goal at row H - 1 by a model that never saw a trip end early
arrives near row H - 1 from every start; a plan that takes the time its trip needs arrives
when the oracle (the full-speed controller of ``vdiff.envs.oracle``, which knows the map)
does, plus the tracking lag. ``arrival_table`` measures it, ``plot_arrival`` draws it (the
figure of results/ and of TensorBoard's ``eval/arrival``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from vdiff.envs.maze2d import GOAL_RADIUS
from vdiff.evaluation.runner import evaluate


def first_within(xy: np.ndarray, goals: np.ndarray, missing: int, radius: float = GOAL_RADIUS) -> np.ndarray:
    """``[N, T, 2]`` positions, ``[N, 2]`` goals -> ``[N]`` first index within ``radius`` of
    the goal, where the sparse reward starts (``missing`` where none is)."""
    near = np.linalg.norm(np.asarray(xy)[..., :2] - np.asarray(goals)[:, None, :2], axis=-1) <= radius
    return np.where(near.any(1), near.argmax(1), missing)


@dataclass
class Arrivals:
    """Per episode (the same evaluation episodes for every row): steps to the goal."""

    plan_row: np.ndarray  # [N] first row of the first plan within the radius (H: never)
    agent: np.ndarray  # [N] first episode step within it (T: never)
    expert: np.ndarray  # [N] the dataset's waypoint expert on the same episodes
    oracle: np.ndarray  # [N] the full-speed oracle on the same episodes
    horizon: int
    max_steps: int


@functools.cache  # the same episodes at every in-training evaluation: rolled out once
def controller_arrivals(maze: str, episodes: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``(expert [N], oracle [N])`` steps to the goal on the evaluation episodes of ``seed``
    (read-only arrays: cached)."""
    from vdiff.envs.oracle import OraclePolicy
    from vdiff.envs.policies import ExpertPolicy

    steps = []
    for policy in (ExpertPolicy(maze), OraclePolicy(maze)):
        r = evaluate(policy, maze, episodes=episodes, seed=seed, progress=False, record_paths=True)
        paths = np.asarray(r.paths)
        arrived = first_within(paths, np.asarray(r.goals), paths.shape[1])
        arrived.flags.writeable = False
        steps.append(arrived)
    return steps[0], steps[1]


def arrival_table(report, seed: int = 0) -> Arrivals:
    """The arrivals of an ``EvalReport`` made with ``keep_paths=True`` (its first plans and
    paths), beside the expert's and the oracle's on the same episodes (``seed``: the
    report's evaluation seed)."""
    if report.plans is None or report.paths is None:
        raise ValueError("arrival_table needs an evaluation that kept its plans and paths (keep_paths=True)")
    a = report.meta.get("action_dim", 2)
    plans, paths, goals = np.asarray(report.plans), np.asarray(report.paths), np.asarray(report.goals)
    first = plans[:, 0, :, a:a + 2]  # [N, H, 2]: the plan made at the start
    expert, oracle = controller_arrivals(report.meta["maze"], len(paths), seed)
    return Arrivals(plan_row=first_within(first, goals, first.shape[1]),
                    agent=first_within(paths, goals, paths.shape[1]), expert=expert, oracle=oracle,
                    horizon=first.shape[1], max_steps=paths.shape[1])


def plot_arrival(arr: Arrivals, title: str = ""):
    """Steps to the goal against the oracle's, one point per episode: the first plan's
    arrival row, the agent's arrival step and the expert's. The diagonal is the oracle."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.2, 4.2))
    ax = fig.subplots()
    hi = max(arr.horizon, int(np.max(arr.oracle)) + 10)
    ax.plot([0, hi], [0, hi], color="0.3", lw=1, label="oracle (full speed, knows the map)")
    ax.axhline(arr.horizon - 1, color="0.6", lw=0.8, ls=":", label=f"row H - 1 = {arr.horizon - 1}")
    for values, style, label in ((arr.expert, dict(marker="x", color="tab:gray"), "expert (the data's controller)"),
                                 (arr.plan_row, dict(marker="o", color="tab:blue"), "plan reaches the goal (row)"),
                                 (arr.agent, dict(marker=".", color="tab:orange"), "agent reaches the goal (step)")):
        ax.scatter(arr.oracle, values, s=14, alpha=0.7, lw=0.8, label=label, **style)
    ax.set_xlabel("oracle's steps to the goal (the trip's length)")
    ax.set_ylabel("steps (or plan rows) to the goal")
    ax.set_xlim(0, hi)
    top = max(np.max(v) for v in (arr.expert, arr.plan_row, arr.agent))
    ax.set_ylim(0, max(hi, arr.horizon, int(top)) + 8)
    ax.legend(fontsize=7, loc="lower right")
    if title:
        ax.set_title(title, fontsize=8)
    fig.tight_layout()
    return fig


def summary(arr: Arrivals) -> dict[str, float]:
    """Means and the plan's excess over the oracle (rows), for records and logs."""
    return {"plan_row_mean": float(arr.plan_row.mean()), "agent_step_mean": float(arr.agent.mean()),
            "expert_step_mean": float(arr.expert.mean()), "oracle_step_mean": float(arr.oracle.mean()),
            "plan_minus_oracle_mean": float((arr.plan_row - arr.oracle).mean()),
            "corr_oracle_plan": float(np.corrcoef(arr.oracle, arr.plan_row)[0, 1])
            if np.std(arr.plan_row) > 0 and np.std(arr.oracle) > 0 else float("nan")}
