"""N Maze2D envs stepped together, for evaluation (each a full ``Maze2DEnv``: planners read
their states; ``maze2d.SimBatch`` steps bare simulations for planners that look ahead).

gymnasium's `SyncVectorEnv` works with `Maze2DEnv` (tests cover it) but its per-env info
merging costs: measured on the 2-core machine with 100 U-Maze envs and random actions,
~17,500 env steps/s through `SyncVectorEnv(make_env ...)` against ~31,000 with this loop
over `Maze2DEnv.sim_step` and a vectorized reward. Both compute the same thing.
"""

from __future__ import annotations

import numpy as np

from vdiff.envs.maze2d import GOAL_RADIUS, Maze2DEnv


class EnvBatch:
    """`n` unwrapped `Maze2DEnv`s with batched reset and step (no autoreset, no time limit:
    the caller runs exactly `spec.max_episode_steps` steps)."""

    def __init__(self, maze: str, task: str = "single", n: int = 1) -> None:
        if n < 1:
            raise ValueError(f"an EnvBatch needs at least one env, got n={n}")
        self.envs = [Maze2DEnv(maze, task=task) for _ in range(n)]
        self.spec_maze = self.envs[0].spec_maze
        self.goals = np.zeros((n, 2))

    def __len__(self) -> int:
        return len(self.envs)

    def reset(self, seeds: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """Reset env k with `seeds[k]` -> (obs [n, 4], goals [n, 2])."""
        if len(seeds) != len(self.envs):
            raise ValueError(f"need {len(self.envs)} seeds, got {len(seeds)}")
        obs = np.stack([env.reset(seed=int(s))[0] for env, s in zip(self.envs, seeds, strict=True)])
        self.goals = np.stack([env.goal for env in self.envs])
        return obs, self.goals.copy()

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """actions [n, 2] -> (obs [n, 4], reward [n]) with D4RL's sparse reward."""
        obs = np.stack([env.sim_step(a) for env, a in zip(self.envs, actions, strict=True)])
        dist = np.hypot(obs[:, 0] - self.goals[:, 0], obs[:, 1] - self.goals[:, 1])
        return obs, (dist <= GOAL_RADIUS).astype(np.float64)

