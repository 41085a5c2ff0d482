"""Planner policies for Maze2D: plan, then track the plan with Diffuser's controller.

Both implement the batched Policy protocol of `vdiff.envs.policies` (numpy in, numpy out):
`reset(obs [N, 4], goal [N, 2], mask=None)` plans every (masked) episode in one batched
sampling call; `act(obs [N, 4]) -> [N, 2]` tracks each episode's plan at its own step.

- `OpenLoopPlannerPolicy`: Diffuser's protocol, one plan per episode (a `PlannerPolicy`
  with K = 1 and no replanning).
- `PlannerPolicy`: MPPI over K candidates, replanning on a schedule, warm starts.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields

import numpy as np
import torch

from vdiff.config.choices import Knowledge, privileged
from vdiff.config.knowledge import Read, knowledge, union
from vdiff.planning.controller import TRACK_READS, track
from vdiff.planning.mppi import MPPI, Decision
from vdiff.planning.replanning import (
    Replanning,
    WarmStart,
    add_waypoints,
    plan_conditions,
    shift_plans,
)
from vdiff.planning.scorers import ScoreContext


def _reset_inputs(obs, goal, mask, plans):
    """(obs [N, 4], goal [N, 2], chosen [N] bool, fresh) for a policy's reset; `fresh` for
    a new batch size, when every episode starts whatever the mask says."""
    obs = np.asarray(obs, dtype=np.float64)
    n = len(obs)
    goal = np.asarray(goal, dtype=np.float64).reshape(n, 2)
    chosen = np.ones(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    if chosen.shape != (n,):
        raise ValueError(f"mask must have shape ({n},), got {chosen.shape}")
    fresh = plans is None or len(plans) != n
    return obs, goal, (np.ones(n, dtype=bool) if fresh else chosen), fresh


@dataclass
class PlanStats:
    """What planning cost during the episodes since the last `reset` of a new batch."""

    sample_calls: int = 0  # batched sampling calls (each plans every episode due at once)
    episode_plans: int = 0  # plans made, summed over episodes (each from K candidates)
    trajectories: int = 0  # candidate trajectories sampled (episode_plans * K)
    warm_plans: int = 0  # episode plans warm-started from the previous plan
    # replans that kept the previous plan (keep_previous); always 0 with combine=mean, whose
    # weighted mean of the candidates (the previous plan among them) keeps no single plan
    kept_previous: int = 0
    denoise_steps: int = 0  # batched model calls (denoising steps) over all sampling calls
    # rows the denoiser computed: episodes x candidates x denoising steps x H, summed over
    # the sampling calls (the machine-free cost of planning)
    denoiser_rows: int = 0
    sample_seconds: float = 0.0
    score_seconds: float = 0.0

    def add(self, other: PlanStats) -> None:
        for f in fields(self):
            setattr(self, f.name, getattr(self, f.name) + getattr(other, f.name))

    def to_dict(self) -> dict[str, float]:
        return {f.name: round(getattr(self, f.name), 3) for f in fields(self)}


class PlannerPolicy:
    """Diffusion planning in closed loop: MPPI over K candidates, replanning, warm starts.

    planner: a `vdiff.planning.Planner` (or anything with its `plan`, `plan_conditioned`,
        `goal_state`, `horizon`, `action_dim`, `obs_dim`).
    mppi: scores and combines K candidates (None: K = 1, plain Diffuser).
    replanning: a schedule from `vdiff.planning.replanning` (None: plan once, open loop).
    warm_start: a `WarmStart` for replans (None: every plan from pure noise).
    keep_previous: on a replan the plan being followed (re-timed) is scored beside the K
        new candidates, so the policy switches only to a better one (a tie keeps it under
        `select`; needs a scorer).
    generator: torch.Generator of the sampler (reproducible plans).
    keep_history: keep every followed plan, for figures (`plan_history`).
    episode_steps: the episodes' length, when known: scorers then see the steps left.
    arrival_fractions: candidates that arrive early: with the current state on row r,
        candidate j puts the goal on row r + round(f (H - 1 - r)), f =
        arrival_fractions[j % len] (at least r + 1), and stays there (None: every
        candidate on row H - 1, Diffuser's condition). Without it every plan takes the
        whole horizon to arrive.
    subgoals: where plans head instead of the goal, ``subgoals(xy [M, 2], goal [M, 2],
        rows_left) -> [M, 2]`` (`vdiff.planning.learned.GeodesicSubgoals`); scorers still
        score the goal (None: every plan heads for the goal).
    cold_stall: with ``warm_start``, a replan samples from noise instead where the particle
        covered less than this fraction of the distance its plan covered since the last
        plan (0: never). A particle pinned on a wall has left its plan, and re-noised copies
        of that plan lead into the same wall.

    Every episode due for a plan at a step is planned in one batched sampling call of
    (episodes due) x K trajectories; in `evaluate` the episodes step in lockstep, so all
    of them replan together. `bind_envs(envs)` hands the episodes' simulators to a scorer
    that knows the simulator; `reads` says what choosing actions reads, its parts'
    together, and `knowledge` its label. With mppi=None and replanning=None this is exactly
    `OpenLoopPlannerPolicy` (same generator, same plans, same actions), which is this class
    with those defaults.
    """

    def __init__(
        self,
        planner,
        mppi: MPPI | None = None,
        replanning: Replanning | None = None,
        warm_start: WarmStart | None = None,
        generator: torch.Generator | None = None,
        clip: float = 1.0,
        keep_history: bool = False,
        episode_steps: int | None = None,
        keep_previous: bool = False,
        arrival_fractions=None,
        subgoals=None,
        cold_stall: float = 0.0,
    ):
        if not 0 <= cold_stall < 1:
            raise ValueError(f"cold_stall must be in [0, 1), got {cold_stall}")
        self.cold_stall = float(cold_stall)
        self.planner = planner
        self.subgoals = subgoals
        self.episode_steps = episode_steps
        self.mppi = mppi or MPPI(None, k=1)
        self.arrival = _arrival_fractions(arrival_fractions, self.mppi.k)
        if keep_previous and self.mppi.scorer is None:
            raise ValueError("keep_previous needs a scorer to compare the plans")
        self.keep_previous = keep_previous
        self.replanning = replanning or Replanning()
        self.warm_start = warm_start
        self._warm_planner = warm_start.planner(planner) if warm_start is not None else None
        self.generator = generator
        self.clip = clip
        self.keep_history = keep_history
        self.envs: list | None = None
        self.stats = PlanStats()
        self.history: list[tuple[int, np.ndarray, Decision]] = []  # (step, episodes, decision)
        self.plans: np.ndarray | None = None  # [N, H, D] the followed plans
        self.steps = np.zeros(0, dtype=np.int64)  # [N] episode step
        self._plan_row = np.zeros(0, dtype=np.int64)  # [N] row of the current state at plan time
        self._plan_step = np.zeros(0, dtype=np.int64)  # [N] episode step of the last plan
        self._plan_xy = np.zeros((0, 2))  # [N, 2] the position at the last plan
        self._starts = np.zeros((0, planner.obs_dim))
        self._goals = np.zeros((0, 2))

    #: What the policy itself reads: the planner's model of the dataset, conditioned on the
    #: goal, and its plans tracked with the clipped controller.
    READS = frozenset({Read.dataset, Read.goal}) | TRACK_READS

    @property
    def reads(self) -> frozenset[Read]:
        """What choosing actions reads: the policy's own (`READS`); when plans are scored
        (k > 1 or keep_previous), its scorer's and, with `episode_steps`, the task's episode
        length (the steps left the scorer sees); its subgoals'."""
        scored = self.mppi.k > 1 or self.keep_previous
        length = {Read.episode_length} if scored and self.episode_steps is not None else set()
        return self.READS | length | union(self.mppi.scorer if scored else None, self.subgoals)

    @property
    def knowledge(self) -> Knowledge:
        """The label of what choosing actions reads (`vdiff.config.knowledge`)."""
        return knowledge(self.reads)

    @property
    def privileged(self) -> bool:
        """True when the true simulator chooses plans."""
        return privileged(self.knowledge)

    def goal_rows(self, row: int) -> np.ndarray:
        """[K] the candidates' goal rows for a plan with the current state on ``row``:
        row + round(f (H - 1 - row)), at least row + 1 (receding, row 0: round(f (H - 1)))."""
        last = self.planner.horizon - 1
        rows = row + np.rint(self.arrival * (last - row)).astype(np.int64)
        return np.clip(rows, row + 1, last)

    def bind_envs(self, envs) -> None:
        """The episodes' unwrapped envs (same order as `reset`'s rows), for the `sim` scorer."""
        self.envs = list(envs)

    def reset(self, obs: np.ndarray, goal: np.ndarray, mask: np.ndarray | None = None) -> None:
        obs, goal, chosen, fresh = _reset_inputs(obs, goal, mask, self.plans)
        n = len(obs)
        if fresh:
            self.plans = None
            self.steps = np.zeros(n, dtype=np.int64)
            self._plan_row = np.zeros(n, dtype=np.int64)
            self._plan_step = np.zeros(n, dtype=np.int64)
            self._plan_xy = np.zeros((n, 2))
            self._starts = np.zeros((n, self.planner.obs_dim))
            self._goals = np.zeros((n, 2))
        if chosen.all():  # episode indices start over: the old history would mix with them
            self.history = []
        idx = np.flatnonzero(chosen)
        if not len(idx):
            return
        self.steps[idx] = 0
        self._starts[idx] = obs[idx, : self.planner.obs_dim]
        self._goals[idx] = goal[idx]
        self._plan(idx, obs, replan=False)

    def act(self, obs: np.ndarray) -> np.ndarray:
        if self.plans is None:
            raise RuntimeError(f"{type(self).__name__}.act called before reset")
        obs = np.asarray(obs, dtype=np.float64)
        due = np.flatnonzero(self.replanning.due(self.steps, self.planner.horizon))
        if len(due):
            self._plan(due, obs, replan=True)
        t_in_plan = self._plan_row + (self.steps - self._plan_step)  # [N]
        states = self.plans[..., self.planner.action_dim :]  # [N, H, obs_dim]
        actions = track(states, t_in_plan, obs, clip=self.clip)
        self.steps += 1
        return actions

    def plan_history(self) -> np.ndarray:
        """[N, P, H, D] every followed plan in order (NaN where an episode did not replan)."""
        if self.plans is None or not self.history:
            raise RuntimeError("plan_history needs keep_history=True and a reset")
        out = np.full((len(self.plans), len(self.history), *self.plans.shape[1:]), np.nan)
        for p, (_, idx, decision) in enumerate(self.history):
            out[idx, p] = decision.plans
        return out

    # -- planning ------------------------------------------------------------------------
    def _plan(self, idx: np.ndarray, obs: np.ndarray, replan: bool) -> None:
        """Plan episodes `idx`: one batched call per distinct conditioned row (one in lockstep).
        `replan`: the episodes have a previous plan (warm start, keep_previous)."""
        rows = self.replanning.current_row(self.steps[idx])
        cold = self.stalled(idx, obs) if replan else np.zeros(len(idx), dtype=bool)
        for row in np.unique(rows):
            for c in (False, True):
                group = (rows == row) & (cold == c)
                if group.any():
                    self._plan_group(idx[group], int(row), obs, replan, cold=c)

    def stalled(self, idx: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """[M] whether episodes ``idx`` covered less than ``cold_stall`` of the distance
        their plans covered since the last plan (never with ``cold_stall=0``)."""
        if not self.cold_stall or self.plans is None:
            return np.zeros(len(idx), dtype=bool)
        a, horizon = self.planner.action_dim, self.planner.horizon
        then = self._plan_row[idx]
        now = np.minimum(then + self.steps[idx] - self._plan_step[idx], horizon - 1)
        xy = self.plans[idx, :, a : a + 2]
        m = np.arange(len(idx))
        planned = np.linalg.norm(xy[m, now] - xy[m, then], axis=-1)
        moved = np.linalg.norm(obs[idx, :2] - self._plan_xy[idx], axis=-1)
        return moved < self.cold_stall * planned

    def _previous(self, idx: np.ndarray, row: int) -> np.ndarray:
        """[M, H, D] the followed plans re-timed so that "now" sits on the new plan's row."""
        shift = self._plan_row[idx] + (self.steps[idx] - self._plan_step[idx]) - row
        return shift_plans(self.plans[idx], shift)

    def _sample(self, states: dict, heading: np.ndarray, current: np.ndarray,
                previous: np.ndarray | None, row: int) -> tuple[np.ndarray, int, bool]:
        """(candidates [M, K, H, D], denoising steps, warm) from one batched sampling call."""
        p, k = self.planner, self.mppi.k
        extra = {} if self.arrival is None else {"goal_rows": self.goal_rows(row)}
        if previous is not None and self.warm_start is not None:
            init = np.repeat(previous[:, None], k, axis=1)
            t_start = self.warm_start.t_start(p.diffusion.n_timesteps)
            candidates = self._warm_planner.plan_conditioned(
                states, k=k, generator=self.generator, x_init=init, t_start=t_start, **extra)
            return candidates, self._warm_planner.sampling_steps, True
        if not extra and sorted(states) == [0, p.horizon - 1]:
            # Diffuser's own call (stub planners have it)
            candidates = p.plan(current, heading, k=k, generator=self.generator)
        else:
            candidates = p.plan_conditioned(states, k=k, generator=self.generator, **extra)
        return candidates, _denoise_steps(p), False

    def _plan_group(self, idx: np.ndarray, row: int, obs: np.ndarray, replan: bool,
                    cold: bool = False) -> None:
        p, k = self.planner, self.mppi.k
        current = obs[idx, : p.obs_dim]
        heading = (self._goals[idx] if self.subgoals is None
                   else self.subgoals(current[:, :2], self._goals[idx], p.horizon - 1 - row))
        states = plan_conditions(self.replanning, row, self._starts[idx], current,
                                 p.goal_state(heading), p.horizon)
        if getattr(self.subgoals, "sight", False):
            points, ahead = self.subgoals.via(current[:, :2], self._goals[idx], p.horizon - 1 - row)
            states = add_waypoints(states, points, ahead, row, p.horizon)
        previous = self._previous(idx, row) if replan else None
        start = time.perf_counter()
        candidates, steps, warm = self._sample(states, heading, current,
                                               None if cold else previous, row)
        prefer = None
        if previous is not None and self.keep_previous:
            # the plan being followed competes with the new ones: a replan only switches
            # to a candidate that scores better than carrying on (ties keep it)
            candidates = np.concatenate([candidates, previous[:, None]], axis=1)
            prefer = k
        sampled = time.perf_counter()
        envs = None if self.envs is None else [self.envs[i] for i in idx]
        left = None if self.episode_steps is None else self.episode_steps - self.steps[idx]
        ctx = ScoreContext(obs=obs[idx], goal=self._goals[idx], rows=np.full(len(idx), row),
                           envs=envs, steps_left=left)
        decision = self.mppi.choose(candidates, ctx, p.action_dim, prefer=prefer)
        kept = int((decision.chosen == k).sum()) if candidates.shape[1] > k else 0
        self.stats.add(PlanStats(
            sample_calls=1, episode_plans=len(idx), trajectories=len(idx) * k,
            warm_plans=len(idx) if warm else 0, kept_previous=kept, denoise_steps=steps,
            denoiser_rows=len(idx) * k * steps * p.horizon,
            sample_seconds=sampled - start, score_seconds=time.perf_counter() - sampled))
        if self.plans is None:
            self.plans = np.empty((len(self.steps), *decision.plans.shape[1:]))
        self.plans[idx] = decision.plans
        self._plan_row[idx] = row
        self._plan_step[idx] = self.steps[idx]
        self._plan_xy[idx] = obs[idx, :2]
        if self.keep_history:
            self.history.append((int(self.steps[idx[0]]), idx, decision))


class OpenLoopPlannerPolicy(PlannerPolicy):
    """Open-loop planner policy (Diffuser's `plan_maze2d.py` protocol, batched): one plan
    per episode, from row 0 = the start to row H - 1 = the goal at rest, then tracked.

    `PlannerPolicy` with K = 1 and no replanning. planner: a `vdiff.planning.Planner`;
    generator: optional torch.Generator for reproducible plans. After `reset`, `plans`
    holds the tracked plans [N, H, D] (raw rows `[action, state]`, for plotting) and
    `steps` each episode's step index into its plan.
    """

    def __init__(self, planner, generator: torch.Generator | None = None, clip: float = 1.0):
        super().__init__(planner, generator=generator, clip=clip)


def _arrival_fractions(fractions, k: int) -> np.ndarray | None:
    """[k] arrival fractions of the candidates, the list cycled (None: none)."""
    if fractions is None:
        return None
    fractions = np.asarray(fractions, dtype=np.float64).reshape(-1)
    if not len(fractions) or ((fractions <= 0) | (fractions > 1)).any():
        raise ValueError(f"arrival_fractions must be fractions in (0, 1], got {fractions.tolist()}")
    return fractions[np.arange(k) % len(fractions)]


def _denoise_steps(planner) -> int:
    """Model calls of one cold sampling call (0 when the planner has no diffusion)."""
    diffusion = getattr(planner, "diffusion", None)
    if diffusion is None or not hasattr(diffusion, "sampling_timesteps"):
        return 0
    return len(diffusion.sampling_timesteps(planner.sampling_steps))
