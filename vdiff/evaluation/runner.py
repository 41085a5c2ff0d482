"""Roll a batched policy out on Maze2D and score it.

Episode k's start and goal depend only on (seed, k) (`episode_seeds`), so policies
evaluated with the same seed face the same episodes, whatever `num_envs` is. Episodes run
in rounds of `num_envs` envs stepped together (`vdiff.envs.batch.EnvBatch`), each for the
maze's full episode length (D4RL's episodes never terminate early).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from vdiff.envs.batch import EnvBatch
from vdiff.envs.maps import get_maze
from vdiff.envs.policies import Policy
from vdiff.evaluation.scores import summarize


@dataclass
class EvalResult:
    """Per-episode outcomes of `evaluate` (E episodes of T steps)."""

    maze: str
    task: str
    seed: int
    returns: np.ndarray  # [E] number of steps within 0.5 of the goal
    success: np.ndarray  # [E] bool, within 0.5 of the goal at least once
    final_success: np.ndarray  # [E] bool, within 0.5 of the goal at the last step
    starts: np.ndarray  # [E, 4] first observation
    goals: np.ndarray  # [E, 2]
    summary: dict[str, float]
    wall_time: float
    paths: np.ndarray | None = field(default=None, repr=False)  # [E, T + 1, 2], row 0 = start

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary and per-episode returns (no paths)."""
        return {
            "maze": self.maze,
            "task": self.task,
            "seed": self.seed,
            **self.summary,
            "final_success_rate": float(self.final_success.mean()),
            "wall_time_s": round(self.wall_time, 3),
            "returns": self.returns.tolist(),
        }


def episode_seeds(seed: int, episodes: int) -> list[int]:
    """The reset seed of each episode: a function of (seed, k) only (SeedSequence spawn)."""
    children = np.random.SeedSequence(seed).spawn(episodes)
    return [int(c.generate_state(1)[0]) for c in children]


def evaluate(
    policy: Policy,
    maze: str,
    episodes: int = 100,
    seed: int = 0,
    task: str = "single",
    num_envs: int | None = None,
    progress: bool = True,
    record_paths: bool = False,
    desc: str | None = None,
) -> EvalResult:
    """Run `episodes` episodes of `policy` on `maze` and summarize them.

    `num_envs` (default: all episodes at once) sets how many episodes step together; the
    policy is reset (`policy.reset(obs, goal)`) at the start of every round and sees only
    that round's episodes. A policy with a `bind_envs(envs)` method is handed the round's
    unwrapped `Maze2DEnv`s first (for planners that peek at the simulator, e.g. MPPI's
    privileged `sim` scorer: `get_sim_state`, `sim_step`, `set_sim_state`).
    """
    spec = get_maze(maze)
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    n_env = min(num_envs or episodes, episodes)
    if n_env < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs}")
    horizon = spec.max_episode_steps
    seeds = episode_seeds(seed, episodes)
    batch = EnvBatch(spec.name, task=task, n=n_env)
    returns = np.zeros(episodes)
    success = np.zeros(episodes, dtype=bool)
    final = np.zeros(episodes, dtype=bool)
    starts = np.zeros((episodes, 4))
    goals = np.zeros((episodes, 2))
    paths = np.zeros((episodes, horizon + 1, 2)) if record_paths else None
    bar = tqdm(
        total=episodes * horizon,
        unit="step",
        unit_scale=True,
        disable=not progress,
        desc=desc or f"eval {spec.name}",
        leave=False,
    )
    start_time = time.perf_counter()
    for r in range(math.ceil(episodes / n_env)):
        ks = np.arange(r * n_env, min((r + 1) * n_env, episodes))
        m = len(ks)
        # A short last round pads the batch with repeats of its own seeds; the extra envs
        # step with zero actions and are ignored.
        round_seeds = [seeds[k] for k in ks] + [seeds[ks[0]]] * (n_env - m)
        obs, goal = batch.reset(round_seeds)
        starts[ks], goals[ks] = obs[:m, :4], goal[:m]
        if hasattr(policy, "bind_envs"):
            policy.bind_envs(batch.envs[:m])
        policy.reset(obs[:m].copy(), goal[:m].copy())
        actions = np.zeros((n_env, 2))
        if paths is not None:
            paths[ks, 0] = obs[:m, :2]
        for t in range(horizon):
            actions[:m] = _checked_actions(policy.act(obs[:m].copy()), m)
            obs, reward = batch.step(actions)
            returns[ks] += reward[:m]
            success[ks] |= reward[:m] > 0
            if paths is not None:
                paths[ks, t + 1] = obs[:m, :2]
            bar.update(m)
        final[ks] = reward[:m] > 0
    bar.close()
    return EvalResult(
        maze=spec.name,
        task=task,
        seed=seed,
        returns=returns,
        success=success,
        final_success=final,
        starts=starts,
        goals=goals,
        summary=summarize(returns, spec),
        wall_time=time.perf_counter() - start_time,
        paths=paths,
    )


def _checked_actions(actions: np.ndarray, m: int) -> np.ndarray:
    actions = np.asarray(actions, dtype=np.float64)
    if actions.shape != (m, 2):
        raise ValueError(f"policy.act must return actions of shape ({m}, 2), got {actions.shape}")
    return actions
