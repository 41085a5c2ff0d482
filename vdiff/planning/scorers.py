"""Scores of candidate plans for MPPI: higher is better, in units of reward steps.

A scorer is called as `scorer(states [N, K, H, S], ctx) -> scores [N, K]` with the planned
states (raw, D4RL's frame; x, y, vx, vy first) of K candidates for each of N episodes and
a `ScoreContext` (current observations, goals, the plan row that holds the current state,
and, for scorers that peek, the episodes' simulators). `privileged` says whether a
scorer uses the true simulator; every result that uses such a scorer must say so.

- `sim` (the paper's): track each candidate with the controller in the true simulator,
  started from the episode's exact MuJoCo state, and count the steps within the goal
  radius. Rollouts run in scratch envs of the same maze, so the episode's own env is only
  read (`get_sim_state`), never stepped.
- `plan`: no simulator. The sparse reward the plan itself earns (its future states within
  the goal radius), minus penalties for planned states inside walls (`maps.is_free`) and
  for steps the point mass cannot make (`PointMassLimits`).
- `model`: no simulator. The return of tracking the plan on the point mass's equations
  (`PointMassLimits`) from the current observation, walls from the maze map: known
  dynamics and map, a model-based estimate of what `sim` measures, ~50x faster.
- `learned` (`vdiff.planning.learned`): `model`'s rollout on dynamics learned from the
  offline dataset alone (`vdiff dynamics train`): no equations, no map, no simulator.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from vdiff.envs.maps import MazeSpec, get_maze, is_free
from vdiff.planning.controller import track

GOAL_RADIUS = 0.5  # D4RL's sparse-reward threshold (vdiff.envs.maze2d.GOAL_RADIUS; tested)


@dataclass(frozen=True)
class ScoreContext:
    """What a scorer knows about the N episodes it scores for."""

    obs: np.ndarray  # [N, >= 4] current observations
    goal: np.ndarray  # [N, 2]
    rows: np.ndarray  # [N] int, the plan row holding the current state (0, or t if anchored)
    envs: Sequence[Any] | None = None  # the episodes' unwrapped Maze2DEnvs (sim scorer only)
    steps_left: np.ndarray | None = None  # [N] int, env steps left in each episode, if known


class Scorer(Protocol):
    privileged: bool

    def __call__(self, states: np.ndarray, ctx: ScoreContext) -> np.ndarray: ...


@dataclass(frozen=True)
class PointMassLimits:
    """PointMaze's point mass (point.xml): what one MuJoCo step can do.

    MuJoCo's Euler integrator treats joint damping implicitly and updates the position
    with the new velocity, so, per axis, with v_c = clip(v, +-max_velocity):
        v' = v_c (1 - c) + u g,   x' = x + dt v',   |u| <= 1,
    where c = dt d / (m + dt d) and g = dt gear / (m + dt d). The defaults are point.xml's
    values (a sphere of radius 0.1 and density 1000); `from_model` reads a MuJoCo model.
    """

    dt: float = 0.01
    mass: float = 4.0 / 3.0 * math.pi * 0.1**3 * 1000.0
    damping: float = 1.0
    gear: float = 100.0
    max_velocity: float = 5.0  # vdiff.envs.maze2d.MAX_VELOCITY, applied before each step

    @classmethod
    def from_model(cls, model: Any, max_velocity: float = 5.0) -> PointMassLimits:
        """From a MuJoCo `MjModel` of PointMaze (the particle's first slide joint)."""
        body = int(model.jnt_bodyid[0])
        return cls(dt=float(model.opt.timestep), mass=float(model.body_mass[body]),
                   damping=float(model.dof_damping[0]), gear=float(model.actuator_gear[0, 0]),
                   max_velocity=max_velocity)

    @property
    def decay(self) -> float:
        return self.dt * self.damping / (self.mass + self.dt * self.damping)

    @property
    def gain(self) -> float:
        return self.dt * self.gear / (self.mass + self.dt * self.damping)

    def residuals(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per step of states [..., H, >= 4]: (position residual |x' - x - dt v'| [..., H-1],
        the action |u| that the velocity change needs [..., H-1]); max over the two axes."""
        x, v = states[..., :-1, :2], states[..., :-1, 2:4]
        x1, v1 = states[..., 1:, :2], states[..., 1:, 2:4]
        pos = np.abs(x1 - x - self.dt * v1).max(axis=-1)
        v_c = np.clip(v, -self.max_velocity, self.max_velocity)
        action = (np.abs(v1 - v_c * (1 - self.decay)) / self.gain).max(axis=-1)
        return pos, action


def _future(rows: np.ndarray, horizon: int) -> np.ndarray:
    """[N, H] bool: plan rows at or after each episode's current row."""
    return np.arange(horizon)[None] >= np.asarray(rows)[:, None]


class PlanScorer:
    """Score a plan by itself: reward earned along it minus infeasibility penalties.

    score = #(future planned states within `goal_radius` of the goal)
            - wall_weight * #(future planned states inside a wall)
            - dynamics_weight * mean over future steps of
              [max(0, pos_residual / pos_tol - 1) + max(0, |u| - 1)]
    The reward term prefers plans that arrive sooner (every plan ends on the goal row).
    The dynamics hinge is zero for a step the point mass can make (positions to `pos_tol`);
    it is a mean, not a sum, because sampled plans are never exactly feasible and a sum
    would outweigh the reward; a plan into a wall is what makes tracking fail.
    """

    privileged = False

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


class ModelScorer:
    """Track each candidate on a model of the point mass instead of the simulator.

    The controller (`track`'s formula, clipped) drives `PointMassLimits`' exact free-space
    step from the current observation; a move that would bring the particle (radius
    `particle_radius`) into a wall square is cancelled on that axis with the velocity
    zeroed, an inelastic stand-in for MuJoCo's contact. Score = steps within `goal_radius`
    to the episode's end (`ctx.steps_left`, else the plan's remaining rows), as `sim`, but
    from the observation, the maze map and the point mass's equations only: no simulator
    state, not privileged. All N x K rollouts step together in numpy.
    """

    privileged = False

    def __init__(self, maze: str | MazeSpec, goal_radius: float = GOAL_RADIUS, clip: float = 1.0,
                 limits: PointMassLimits | None = None, particle_radius: float = 0.1,
                 rollout_steps: int | None = None) -> None:
        self.spec = get_maze(maze) if isinstance(maze, str) else maze
        self.goal_radius = goal_radius
        self.clip = clip
        self.limits = limits or PointMassLimits()
        self.rollout_steps = rollout_steps
        r = particle_radius
        self._probe = np.array([[0, 0], [r, 0], [-r, 0], [0, r], [0, -r]], dtype=np.float64)

    def _blocked(self, xy: np.ndarray) -> np.ndarray:
        """[..., 2] positions -> [...] bool, the particle's disk touches a wall (5 probes)."""
        return ~is_free(self.spec, xy[..., None, :] + self._probe).all(axis=-1)

    def __call__(self, states: np.ndarray, ctx: ScoreContext) -> np.ndarray:
        states = np.asarray(states, dtype=np.float64)  # [N, K, H, S]
        n, k, horizon = states.shape[:3]
        rows = np.asarray(ctx.rows, dtype=np.int64)
        left = (horizon - 1 - rows) if ctx.steps_left is None else np.asarray(ctx.steps_left)
        left = np.maximum(left if self.rollout_steps is None
                          else np.minimum(left, self.rollout_steps), 1)  # [N]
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


class SimScorer:
    """The paper's scorer: each candidate's return when tracked in the true simulator.

    For episode n, K scratch envs of the same maze are set to `ctx.envs[n]`'s MuJoCo state
    (`get_sim_state` / `set_sim_state`, microseconds; never a deep copy, which loses the
    state) and step in lockstep, each tracking one candidate with the controller from the
    current row, to the end of the episode (`ctx.steps_left`; the plan's remaining rows when
    unknown), at most `rollout_steps` steps. The score is the number of steps within
    `goal_radius`: the return the episode would get from here. Privileged information.
    Rolling out only the plan's rows would score every candidate 0 whenever the goal is
    more than H steps of driving away (U-Maze's far corner is ~165 steps, H = 128), and
    the softmax of equal scores is uniform: the tracking controller holds the last row
    past the plan's end, so the episode's remainder is well defined.
    """

    privileged = True

    def __init__(self, rollout_steps: int | None = None, goal_radius: float = GOAL_RADIUS,
                 clip: float = 1.0) -> None:
        if rollout_steps is not None and rollout_steps < 1:
            raise ValueError(f"rollout_steps must be >= 1, got {rollout_steps}")
        self.rollout_steps = rollout_steps
        self.goal_radius = goal_radius
        self.clip = clip
        self._pool: list[Any] = []  # scratch envs, one per candidate
        self._pool_key: tuple | None = None

    def _scratch(self, env: Any, k: int) -> list[Any]:
        # Built from the bound env's own class, so planning needs no MuJoCo import.
        key = (type(env), env.spec_maze.name)
        if key != self._pool_key:
            self._pool, self._pool_key = [], key
        while len(self._pool) < k:
            self._pool.append(type(env)(env.spec_maze.name))
        return self._pool[:k]

    def __call__(self, states: np.ndarray, ctx: ScoreContext) -> np.ndarray:
        if ctx.envs is None or len(ctx.envs) != len(states):
            raise ValueError("the sim scorer needs each episode's env: evaluate() binds them "
                             "through the policy's bind_envs")
        states = np.asarray(states, dtype=np.float64)
        n, k, horizon = states.shape[:3]
        scores = np.zeros((n, k))
        for e in range(n):
            row = int(ctx.rows[e])
            steps = max(horizon - 1 - row, 1) if ctx.steps_left is None else int(ctx.steps_left[e])
            if self.rollout_steps is not None:
                steps = min(steps, self.rollout_steps)
            scores[e] = self._rollout(ctx.envs[e], states[e], row, ctx.goal[e], max(steps, 1))
        return scores

    def _rollout(self, env: Any, plans: np.ndarray, row: int, goal: np.ndarray,
                 steps: int) -> np.ndarray:
        """Return [K] of the K plans [K, H, S] tracked from `env`'s current state."""
        k = len(plans)
        pool = self._scratch(env, k)
        state = env.get_sim_state()  # read only: the episode's env is never stepped
        for scratch in pool:
            scratch.set_sim_state(state)
        obs = np.stack([scratch.observation() for scratch in pool])  # [K, 4]
        t = np.full(k, row)
        returns = np.zeros(k)
        for _ in range(steps):
            actions = track(plans, t, obs, clip=self.clip)  # [K, 2]
            obs = np.stack([s.sim_step(a) for s, a in zip(pool, actions, strict=True)])
            returns += np.hypot(obs[:, 0] - goal[0], obs[:, 1] - goal[1]) <= self.goal_radius
            t += 1
        return returns


def _build_plan(maze: str, **kwargs: Any) -> PlanScorer:
    return PlanScorer(maze, **kwargs)


def _build_sim(maze: str, **kwargs: Any) -> SimScorer:
    return SimScorer(**kwargs)


def _build_model(maze: str, **kwargs: Any) -> ModelScorer:
    return ModelScorer(maze, **kwargs)


def _build_learned(maze: str, **kwargs: Any) -> Scorer:
    from vdiff.planning.learned import build_learned  # it imports this module

    return build_learned(maze, **kwargs)


#: name -> builder(maze, **kwargs); `privileged` of what it builds says if it peeks.
SCORERS: dict[str, Callable[..., Scorer]] = {
    "plan": _build_plan, "model": _build_model, "sim": _build_sim, "learned": _build_learned,
}


def build_scorer(name: str, maze: str, **kwargs: Any) -> Scorer:
    if name not in SCORERS:
        raise ValueError(f"unknown scorer {name!r}; choose one of {sorted(SCORERS)}")
    return SCORERS[name](maze, **kwargs)
