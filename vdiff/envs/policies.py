"""Batched policies over N parallel episodes: the protocol, D4RL's expert and random policy.

A policy sees numpy arrays in D4RL's frame: `reset(obs [N, 4], goal [N, 2])` at the start
of the episodes, then `act(obs [N, 4]) -> actions [N, 2]` every step. Evaluation
(`vdiff.evaluation.runner.evaluate`) drives any object with these two methods.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from vdiff.envs.expert import WaypointController
from vdiff.envs.maps import MazeSpec, get_maze


@runtime_checkable
class Policy(Protocol):
    """What evaluation drives. `mask` (optional [N] bool) resets only some episodes."""

    def reset(self, obs: np.ndarray, goal: np.ndarray, mask: np.ndarray | None = None) -> None: ...

    def act(self, obs: np.ndarray) -> np.ndarray: ...


def reset_mask(n: int, mask: np.ndarray | None) -> np.ndarray:
    """[n] bool: which episodes a `reset(..., mask)` call restarts (all when mask is None)."""
    if mask is None:
        return np.ones(n, dtype=bool)
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != (n,):
        raise ValueError(f"mask must have shape ({n},), got {mask.shape}")
    return mask


class ExpertPolicy:
    """D4RL's waypoint expert, one `WaypointController` per parallel episode.

    `fresh_per_episode=True` (default, the honest expert) plans each episode from its own
    start. `False` reproduces D4RL's reference script, which creates one controller and
    reuses it for every episode: with the fixed goal the target never changes, so the
    controller keeps the previous episode's waypoints. Slot k reuses its controller for
    the episodes it plays in turn, so evaluate with one env to match D4RL exactly.
    """

    def __init__(
        self,
        spec: MazeSpec | str,
        fresh_per_episode: bool = True,
        seed: int | None = 0,
        p_gain: float = 10.0,
        d_gain: float = -1.0,
    ) -> None:
        self.spec = get_maze(spec) if isinstance(spec, str) else spec
        self.fresh_per_episode = fresh_per_episode
        self.p_gain = p_gain
        self.d_gain = d_gain
        self.rng = np.random.default_rng(seed)
        self.controllers: list[WaypointController] = []
        self.goal = np.zeros((0, 2))

    def reset(self, obs: np.ndarray, goal: np.ndarray, mask: np.ndarray | None = None) -> None:
        n = len(obs)
        goal = np.asarray(goal, dtype=np.float64).reshape(n, 2)
        if len(self.controllers) != n:
            self.controllers = [
                WaypointController(self.spec, self.p_gain, self.d_gain, rng=self.rng)
                for _ in range(n)
            ]
            self.goal = goal.copy()
        chosen = reset_mask(n, mask)
        self.goal[chosen] = goal[chosen]
        if self.fresh_per_episode:
            for k in np.flatnonzero(chosen):
                self.controllers[k].reset()

    def act(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        actions = np.empty((len(obs), 2))
        for k, controller in enumerate(self.controllers):
            actions[k], _ = controller.get_action(obs[k, :2], obs[k, 2:4], self.goal[k])
        return actions


class RandomPolicy:
    """Uniform actions in [-1, 1]^2, as D4RL's `action_space.sample()` reference."""

    def __init__(self, seed: int | None = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def reset(self, obs: np.ndarray, goal: np.ndarray, mask: np.ndarray | None = None) -> None:
        reset_mask(len(obs), mask)

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, size=(len(obs), 2))
