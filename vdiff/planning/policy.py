"""Diffuser's open-loop Maze2D policy: plan once per episode, then track the plan.

Implements the batched Policy protocol of `vdiff.envs.policies` (numpy in, numpy out):
`reset(obs [N, 4], goal [N, 2], mask=None)` plans every (masked) episode in one batched
sampling call; `act(obs [N, 4]) -> [N, 2]` tracks each episode's plan at its own step.
"""

import numpy as np
import torch

from vdiff.planning.controller import track


class OpenLoopPlannerPolicy:
    """Open-loop planner policy (Diffuser's `plan_maze2d.py` protocol, batched).

    planner: a `vdiff.planning.Planner` (anything with `plan(start, goal_xy, k, generator)
        -> [N, k, H, D]` and `action_dim`, `obs_dim`).
    generator: optional torch.Generator for reproducible plans.
    After `reset`, `plans` holds the tracked plans [N, H, D] (raw rows `[action, state]`,
    for plotting) and `steps` each episode's step index into its plan.
    """

    def __init__(self, planner, generator: torch.Generator | None = None, clip: float = 1.0):
        self.planner = planner
        self.generator = generator
        self.clip = clip
        self.plans: np.ndarray | None = None  # [N, H, D]
        self.steps = np.zeros(0, dtype=np.int64)  # [N]

    def reset(self, obs: np.ndarray, goal: np.ndarray, mask: np.ndarray | None = None) -> None:
        obs = np.asarray(obs, dtype=np.float64)
        goal = np.asarray(goal, dtype=np.float64).reshape(len(obs), 2)
        n = len(obs)
        chosen = np.ones(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        if chosen.shape != (n,):
            raise ValueError(f"mask must have shape ({n},), got {chosen.shape}")
        if self.plans is None or len(self.plans) != n:
            # a new batch size: every episode needs a plan, whatever the mask says
            chosen = np.ones(n, dtype=bool)
            self.plans = None
            self.steps = np.zeros(n, dtype=np.int64)
        if not chosen.any():
            return
        start = obs[chosen, : self.planner.obs_dim]
        new = self.planner.plan(start, goal[chosen], k=1, generator=self.generator)[:, 0]
        if self.plans is None:
            self.plans = np.empty((n, *new.shape[1:]), dtype=new.dtype)
        self.plans[chosen] = new
        self.steps[chosen] = 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        if self.plans is None:
            raise RuntimeError("OpenLoopPlannerPolicy.act called before reset")
        states = self.plans[..., self.planner.action_dim :]  # [N, H, obs_dim]
        actions = track(states, self.steps, np.asarray(obs, dtype=np.float64), clip=self.clip)
        self.steps += 1
        return actions
