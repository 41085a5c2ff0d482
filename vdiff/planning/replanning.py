"""When to replan, which plan rows are conditioned, and warm starts from the previous plan.

A schedule answers, for an episode at step t: is a new plan due, which row of the new
plan holds the current state, and is the episode's first state kept on row 0. The goal
state `[gx, gy, 0, 0]` is always on row H - 1.

- `none`: Diffuser's open loop, one plan at t = 0.
- `anchored` (the paper's code): the plan stays in absolute time. Every `every` steps
  while t < H - 1 it is re-sampled with the episode's start on row 0, the current state
  on row t and the goal on row H - 1; the controller keeps tracking row t + 1. After the
  horizon there is nothing left to re-sample (row t would be past the goal row).
- `receding`: every `every` steps for the whole episode, the current state on row 0 and
  the goal on row H - 1; the controller tracks from the new plan's row 1.

`every` defaults to H // num_segments (the paper's segments). A `WarmStart` turns the
previous plan, shifted by the elapsed steps, into the sampler's `x_init`: re-noised to
t_start = fraction * (T - 1) and denoised from there, a replan costs about `fraction`
of the denoising steps.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Replanning:
    """Base schedule: never replans (Diffuser's open loop)."""

    every: int | None = None  # steps between plans
    name = "none"
    keeps_start = False  # the episode's first state stays on row 0

    def due(self, steps: np.ndarray, horizon: int) -> np.ndarray:
        """[N] episode steps (t > 0 after the first plan) -> [N] bool, a new plan is due."""
        return np.zeros(np.shape(steps), dtype=bool)

    def current_row(self, steps: np.ndarray) -> np.ndarray:
        """[N] episode steps -> [N] row of the new plan that holds the current state."""
        return np.zeros(np.shape(steps), dtype=np.int64)

    def _periodic(self, steps: np.ndarray) -> np.ndarray:
        steps = np.asarray(steps)
        return (steps > 0) & (steps % self.every == 0)


@dataclass(frozen=True)
class AnchoredReplanning(Replanning):
    name = "anchored"
    keeps_start = True

    def due(self, steps: np.ndarray, horizon: int) -> np.ndarray:
        # row t must stay before the goal row H - 1
        return self._periodic(steps) & (np.asarray(steps) < horizon - 1)

    def current_row(self, steps: np.ndarray) -> np.ndarray:
        return np.asarray(steps, dtype=np.int64).copy()


@dataclass(frozen=True)
class RecedingReplanning(Replanning):
    name = "receding"

    def due(self, steps: np.ndarray, horizon: int) -> np.ndarray:
        return self._periodic(steps)


REPLANNING: dict[str, type[Replanning]] = {
    cls.name: cls for cls in (Replanning, AnchoredReplanning, RecedingReplanning)
}


def build_replanning(name: str, horizon: int, every: int | None = None,
                     num_segments: int = 4) -> Replanning:
    """The schedule `name` replanning every `every` steps (None: horizon // num_segments)."""
    if name not in REPLANNING:
        raise ValueError(f"unknown replanning {name!r}; choose one of {sorted(REPLANNING)}")
    if name == "none":
        return Replanning()
    if every is None:
        if num_segments < 1:
            raise ValueError(f"num_segments must be >= 1, got {num_segments}")
        every = max(horizon // num_segments, 1)
    if every < 1:
        raise ValueError(f"replan_every must be >= 1, got {every}")
    return REPLANNING[name](every=int(every))


def plan_conditions(schedule: Replanning, row: int, start: np.ndarray, obs: np.ndarray,
                    goal_state: np.ndarray, horizon: int) -> dict[int, np.ndarray]:
    """{row: states [N, obs_dim]} for a plan with the current state `obs` on `row`."""
    if not 0 <= row < horizon - 1:
        raise ValueError(f"the current state's row must be in [0, {horizon - 2}], got {row}")
    states = {row: obs, horizon - 1: goal_state}
    if schedule.keeps_start and row > 0:
        states[0] = start
    return states


def add_waypoints(states: dict[int, np.ndarray], points: np.ndarray, ahead: np.ndarray,
                  row: int, horizon: int) -> dict[int, np.ndarray]:
    """``states`` with each episode's ``points [N, 2]`` (positions; the velocity left free,
    NaN) on row ``row + ahead [N]``, where ``ahead > 0`` and that row lies strictly between
    ``row`` and the last one and is not conditioned already."""
    obs_dim = next(iter(states.values())).shape[-1]
    at = row + np.asarray(ahead)
    use = (np.asarray(ahead) > 0) & (at < horizon - 1)
    for r in np.unique(at[use]):
        if int(r) in states:
            continue
        s = np.full((len(points), obs_dim), np.nan)
        pick = use & (at == r)
        s[pick, :2] = np.asarray(points)[pick]
        states[int(r)] = s
    return states


def shift_plans(plans: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """plans [N, H, D] moved `shift` [N] rows earlier, the last row repeated at the end:
    the previous plan re-timed so that its row `shift` becomes row 0."""
    plans = np.asarray(plans)
    n, horizon = plans.shape[:2]
    src = np.minimum(np.arange(horizon)[None] + np.asarray(shift)[:, None], horizon - 1)  # [N, H]
    return plans[np.arange(n)[:, None], src]


@dataclass(frozen=True)
class WarmStart:
    """Re-noise the previous plan to t_start = round(fraction * (T - 1)) instead of sampling
    from pure noise; the denoising steps shrink in proportion (at least one)."""

    fraction: float

    def __post_init__(self) -> None:
        if not 0 < self.fraction <= 1:
            raise ValueError(f"warm-start fraction must be in (0, 1], got {self.fraction}")

    def t_start(self, n_timesteps: int) -> int:
        return int(round(self.fraction * (n_timesteps - 1)))

    def steps(self, n_timesteps: int, sampling_steps: int | None) -> int:
        full = n_timesteps if sampling_steps is None else sampling_steps
        return max(1, min(self.t_start(n_timesteps) + 1, int(round(self.fraction * full))))

    def planner(self, planner):
        """A shallow copy of `planner` sampling with the warm-start step count (same model,
        diffusion and normalizer objects)."""
        warm = copy.copy(planner)
        warm.sampling_steps = self.steps(planner.diffusion.n_timesteps, planner.sampling_steps)
        return warm
