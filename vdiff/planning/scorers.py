"""Scores of candidate plans for MPPI: higher is better, in units of reward steps.

A scorer is called as `scorer(states [N, K, H, S], ctx) -> scores [N, K]` with the planned
states (raw, D4RL's frame; x, y, vx, vy first) of K candidates for each of N episodes and
a `ScoreContext` (current observations, goals, the plan row that holds the current state,
and, for scorers that peek, the episodes' simulators). Each scorer declares what it reads
(`reads`, items of `vdiff.config.knowledge.Read`); its `knowledge` (`KNOWLEDGE`) and a
planner's `privileged` (its scorer uses the true simulator) follow from them.

- `sim` (the paper's; knows the simulator): track each candidate with the controller in
  the true simulator, started from the episode's exact MuJoCo state, and count the steps
  within the goal radius. Rollouts run in scratch envs of the same maze, so the episode's
  own env is only read (`get_sim_state`), never stepped.
- `plan` (knows dynamics+map): the sparse reward the plan itself earns (its future states
  within the goal radius), minus penalties for planned states inside walls (the maze map,
  `maps.is_free`) and for steps the point mass cannot make (point.xml's constants,
  `PointMassLimits`).
- `model` (knows dynamics+map): the return of tracking the plan on a hand-written copy of
  the simulator (point.xml's constants, MuJoCo's implicit-damping step, `PointMassLimits`)
  from the current observation, walls from the maze map: `sim`'s score, ~50x faster.
- `learned` (`vdiff.planning.learned`; knows nothing beyond the dataset): `model`'s
  rollout on dynamics and a map learned from the offline dataset alone (`vdiff dynamics
  train`): no equations, no map, no simulator.

`D4RLNormalized` maps a scorer's return to D4RL's normalized score (the paper's scale).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from vdiff.config.choices import Knowledge, names
from vdiff.config.knowledge import Declares, Read, knowledge, reads_of
from vdiff.envs.maps import MazeSpec, get_maze, is_free, normalized_score
from vdiff.envs.pointmass import PointMassLimits
from vdiff.planning.controller import TRACK_READS, track

#: D4RL's sparse-reward threshold (vdiff.envs.maze2d.GOAL_RADIUS; tested), read from the
#: task (`Read.goal_radius`; the dataset's rewards show the same radius)
GOAL_RADIUS = 0.5

#: The labels a scorer's (and so a planner's) reads may have (`vdiff.config.knowledge`).
KNOWLEDGE: tuple[str, ...] = names(Knowledge)


def knowledge_of(scorer: Any) -> Knowledge:
    """The label of what a scorer reads; one that declares no `reads` is refused, so that
    no result can leave out what its planner knew."""
    return knowledge(reads_of(scorer))


@dataclass(frozen=True)
class ScoreContext:
    """What a scorer knows about the N episodes it scores for."""

    obs: np.ndarray  # [N, >= 4] current observations
    goal: np.ndarray  # [N, 2]
    rows: np.ndarray  # [N] int, the plan row holding the current state (0, or t if anchored)
    envs: Sequence[Any] | None = None  # the episodes' unwrapped Maze2DEnvs (sim scorer only)
    steps_left: np.ndarray | None = None  # [N] int, env steps left in each episode, if known


class Scorer(Protocol):
    reads: frozenset[Read]

    def __call__(self, states: np.ndarray, ctx: ScoreContext) -> np.ndarray: ...


class Rollout:
    """Where a tracking rollout starts in each candidate and how many steps it runs.

    rollout_steps: at most this many steps (None: to the episode's end, `ctx.steps_left`,
    else the plan's remaining rows). from_start: track from row 0 of every plan, whatever
    row holds the current state (the seed paper's code, which tracks rows 1.. of a plan
    re-sampled at t > 0 from the state at t); the default tracks from that row.
    """

    def __init__(self, rollout_steps: int | None = None, from_start: bool = False) -> None:
        if rollout_steps is not None and rollout_steps < 1:
            raise ValueError(f"rollout_steps must be >= 1, got {rollout_steps}")
        self.rollout_steps = rollout_steps
        self.from_start = from_start

    def rows_and_steps(self, ctx: ScoreContext, horizon: int) -> tuple[np.ndarray, np.ndarray]:
        """([N] the row each rollout tracks from, [N] its steps, >= 1)."""
        rows = np.asarray(ctx.rows, dtype=np.int64)
        if self.from_start:
            rows = np.zeros_like(rows)
        steps = horizon - 1 - rows if ctx.steps_left is None else np.asarray(ctx.steps_left)
        if self.rollout_steps is not None:
            steps = np.minimum(steps, self.rollout_steps)
        return rows, np.maximum(steps, 1).astype(np.int64)


def _future(rows: np.ndarray, horizon: int) -> np.ndarray:
    """[N, H] bool: plan rows at or after each episode's current row."""
    return np.arange(horizon)[None] >= np.asarray(rows)[:, None]


class PlanScorer(Declares):
    """Score a plan by itself: reward earned along it minus infeasibility penalties.

    score = #(future planned states within `goal_radius` of the goal)
            - wall_weight * #(future planned states inside a wall)
            - dynamics_weight * mean over future steps of
              [max(0, pos_residual / pos_tol - 1) + max(0, |u| - 1)]
    The reward term prefers plans that arrive sooner (every plan ends on the goal row).
    The dynamics hinge is zero for a step the point mass can make (positions to `pos_tol`);
    it is a mean, not a sum, because sampled plans are never exactly feasible and a sum
    would outweigh the reward; a plan into a wall is what makes tracking fail.
    Reads the wall map (wall_weight > 0) and the point mass's constants (dynamics_weight > 0).
    """

    reads = frozenset({Read.goal, Read.goal_radius, Read.maze_layout, Read.point_mass})  # the defaults'

    def __init__(
        self,
        maze: str | MazeSpec,
        goal_radius: float = GOAL_RADIUS,
        wall_weight: float = 10.0,
        dynamics_weight: float = 10.0,
        pos_tol: float = 0.01,
        limits: PointMassLimits | None = None,
    ) -> None:
        self.spec = get_maze(maze) if isinstance(maze, str) else maze
        self.goal_radius = goal_radius
        self.wall_weight = wall_weight
        self.dynamics_weight = dynamics_weight
        self.pos_tol = pos_tol
        self.limits = limits or PointMassLimits()
        # a term weighted 0 does not change a score: what it reads is not used
        self.reads = frozenset({Read.goal, Read.goal_radius}
                               | ({Read.maze_layout} if wall_weight > 0 else set())
                               | ({Read.point_mass} if dynamics_weight > 0 else set()))

    def terms(self, states: np.ndarray, ctx: ScoreContext) -> dict[str, np.ndarray]:
        """The score's parts, each [N, K]: goal_steps, wall_states, dynamics."""
        states = np.asarray(states, dtype=np.float64)  # [N, K, H, S]
        future = _future(ctx.rows, states.shape[2])[:, None]  # [N, 1, H]
        xy = states[..., :2]
        dist = np.hypot(*(xy - np.asarray(ctx.goal)[:, None, None]).transpose(3, 0, 1, 2))
        pos, action = self.limits.residuals(states)  # [N, K, H-1]
        violation = np.maximum(pos / self.pos_tol - 1, 0) + np.maximum(action - 1, 0)
        steps = future[..., 1:]  # [N, 1, H-1], transitions into future rows
        return {
            "goal_steps": ((dist <= self.goal_radius) & future).sum(-1).astype(np.float64),
            "wall_states": (~is_free(self.spec, xy) & future).sum(-1).astype(np.float64),
            "dynamics": (violation * steps).sum(-1) / np.maximum(steps.sum(-1), 1),
        }

    def __call__(self, states: np.ndarray, ctx: ScoreContext) -> np.ndarray:
        t = self.terms(states, ctx)
        return (t["goal_steps"] - self.wall_weight * t["wall_states"]
                - self.dynamics_weight * t["dynamics"])


class ModelScorer(Rollout, Declares):
    """Track each candidate on a hand-written copy of the simulator instead of the simulator.

    The controller (`track`'s formula, clipped) drives `PointMassLimits`' exact free-space
    step (point.xml's constants, MuJoCo's implicit-damping update) from the current
    observation; a move that would bring the particle (radius `particle_radius`) into a
    wall square of the maze map is cancelled on that axis with the velocity zeroed, an
    inelastic stand-in for MuJoCo's contact. Score = steps within `goal_radius` over the
    `Rollout`'s steps, as `sim`, without the simulator's state but with its dynamics and
    walls: knowledge "dynamics+map". All N x K rollouts step together in numpy.
    """

    reads = frozenset({Read.maze_layout, Read.point_mass, Read.goal, Read.goal_radius}) | TRACK_READS

    def __init__(self, maze: str | MazeSpec, goal_radius: float = GOAL_RADIUS, clip: float = 1.0,
                 limits: PointMassLimits | None = None, particle_radius: float = 0.1,
                 rollout_steps: int | None = None, from_start: bool = False) -> None:
        super().__init__(rollout_steps, from_start)
        self.spec = get_maze(maze) if isinstance(maze, str) else maze
        self.goal_radius = goal_radius
        self.clip = clip
        self.limits = limits or PointMassLimits()
        r = particle_radius
        self._probe = np.array([[0, 0], [r, 0], [-r, 0], [0, r], [0, -r]], dtype=np.float64)

    def _blocked(self, xy: np.ndarray) -> np.ndarray:
        """[..., 2] positions -> [...] bool, the particle's disk touches a wall (5 probes)."""
        return ~is_free(self.spec, xy[..., None, :] + self._probe).all(axis=-1)

    def __call__(self, states: np.ndarray, ctx: ScoreContext) -> np.ndarray:
        states = np.asarray(states, dtype=np.float64)  # [N, K, H, S]
        n, k, horizon = states.shape[:3]
        rows, left = self.rows_and_steps(ctx, horizon)  # [N], [N]
        lim = self.limits
        obs = np.asarray(ctx.obs, dtype=np.float64)
        x = np.repeat(obs[:, None, :2], k, axis=1)  # [N, K, 2]
        v = np.repeat(obs[:, None, 2:4], k, axis=1)
        goal = np.asarray(ctx.goal, dtype=np.float64)[:, None]  # [N, 1, 2]
        ni, ki = np.arange(n)[:, None], np.arange(k)[None]
        returns = np.zeros((n, k))
        for step in range(int(left.max())):
            nxt = np.minimum(rows + step + 1, horizon - 1)[:, None]  # [N, 1]
            wp = states[ni, ki, nxt]  # [N, K, S]
            wp_vel = np.where((rows + step + 1 >= horizon)[:, None, None], 0.0, wp[..., 2:4])
            u = np.clip((wp[..., :2] - x) + (wp_vel - v), -self.clip, self.clip)
            v = np.clip(v, -lim.max_velocity, lim.max_velocity) * (1 - lim.decay) + lim.gain * u
            for axis in (0, 1):  # move one axis at a time; a wall stops that axis
                moved = x.copy()
                moved[..., axis] += lim.dt * v[..., axis]
                hit = self._blocked(moved)
                x = np.where(hit[..., None], x, moved)
                v[..., axis] = np.where(hit, 0.0, v[..., axis])
            near = np.hypot(*(x - goal).transpose(2, 0, 1)) <= self.goal_radius
            returns += near & (step < left)[:, None]
        return returns


class SimScorer(Rollout, Declares):
    """The paper's scorer: each candidate's return when tracked in the true simulator.

    For episode n, K simulations of the same maze (``env.sim_batch()``, MuJoCo's batch, one
    call per step for all K) start from `ctx.envs[n]`'s MuJoCo state (`get_sim_state`,
    microseconds; never a deep copy, which loses the state) and step in lockstep, each
    tracking one candidate with the controller from the current row (see `Rollout`), to the
    end of the episode (`ctx.steps_left`; the plan's remaining rows when unknown), at most
    `rollout_steps` steps. The score is the number of steps within `goal_radius`: the return
    the episode would get from here. Knowledge "simulator" (privileged). Rolling out only
    the plan's rows would score every candidate 0 whenever the goal is more than H steps of
    driving away (U-Maze's far corner is ~165 steps, H = 128), and the softmax of equal
    scores is uniform: the tracking controller holds the last row past the plan's end, so
    the episode's remainder is well defined.
    """

    reads = frozenset({Read.simulator, Read.goal, Read.goal_radius}) | TRACK_READS

    def __init__(self, rollout_steps: int | None = None, goal_radius: float = GOAL_RADIUS,
                 clip: float = 1.0, from_start: bool = False) -> None:
        super().__init__(rollout_steps, from_start)
        self.goal_radius = goal_radius
        self.clip = clip
        self._batch: Any = None  # the bound envs' SimBatch (one model serves every env)
        self._batch_key: tuple | None = None

    def _simulations(self, env: Any) -> Any:
        # Asked of the bound env itself, so planning needs no MuJoCo import.
        key = (type(env), env.spec_maze.name)
        if key != self._batch_key:
            self._batch, self._batch_key = env.sim_batch(), key
        return self._batch

    def __call__(self, states: np.ndarray, ctx: ScoreContext) -> np.ndarray:
        if ctx.envs is None or len(ctx.envs) != len(states):
            raise ValueError("the sim scorer needs each episode's env: evaluate() binds them "
                             "through the policy's bind_envs")
        states = np.asarray(states, dtype=np.float64)
        n, k, horizon = states.shape[:3]
        rows, steps = self.rows_and_steps(ctx, horizon)
        scores = np.zeros((n, k))
        for e in range(n):
            scores[e] = self._rollout(ctx.envs[e], states[e], int(rows[e]), ctx.goal[e],
                                      int(steps[e]))
        return scores

    def _rollout(self, env: Any, plans: np.ndarray, row: int, goal: np.ndarray,
                 steps: int) -> np.ndarray:
        """Return [K] of the K plans [K, H, S] tracked from `env`'s current state."""
        k = len(plans)
        sims = self._simulations(env)
        # read only: the episode's env is never stepped
        obs = sims.set_states(np.repeat(env.get_sim_state()[None], k, axis=0))  # [K, 4]
        t = np.full(k, row)
        returns = np.zeros(k)
        for _ in range(steps):
            obs = sims.step(track(plans, t, obs, clip=self.clip))
            returns += np.hypot(obs[:, 0] - goal[0], obs[:, 1] - goal[1]) <= self.goal_radius
            t += 1
        return returns


def _build_plan(maze: str, **kwargs: Any) -> PlanScorer:
    return PlanScorer(maze, **kwargs)


def _build_sim(maze: str, **kwargs: Any) -> SimScorer:
    return SimScorer(**kwargs)


def _build_model(maze: str, **kwargs: Any) -> ModelScorer:
    return ModelScorer(maze, **kwargs)


class D4RLNormalized(Declares):
    """A return-valued scorer's scores as D4RL's normalized score of the maze,
    (R - ref_min) / (ref_max - ref_min) on the 0..1 scale (the seed paper's scale: its
    weights are exp(normalized score / 4)). Reads what the wrapped scorer reads, and D4RL's
    reference returns."""

    reads = frozenset({Read.reference_returns})  # its own; an instance's adds its scorer's

    def __init__(self, scorer: Scorer, maze: str | MazeSpec) -> None:
        self.scorer = scorer
        self.spec = get_maze(maze) if isinstance(maze, str) else maze
        self.reads = type(self).reads | reads_of(scorer)

    def __call__(self, states: np.ndarray, ctx: ScoreContext) -> np.ndarray:
        return normalized_score(self.scorer(states, ctx), self.spec)


def _build_learned(maze: str, **kwargs: Any) -> Scorer:
    from vdiff.planning.learned import build_learned  # it imports this module

    return build_learned(maze, **kwargs)


#: name -> builder(maze, **kwargs); the `reads` of what it builds say what it uses.
SCORERS: dict[str, Callable[..., Scorer]] = {
    "plan": _build_plan, "model": _build_model, "sim": _build_sim, "learned": _build_learned,
}


def build_scorer(name: str, maze: str, **kwargs: Any) -> Scorer:
    if name not in SCORERS:
        raise ValueError(f"unknown scorer {name!r}; choose one of {sorted(SCORERS)}")
    return SCORERS[name](maze, **kwargs)
