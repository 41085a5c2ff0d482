"""The `learned` scorer: the `model` scorer's rollout on dynamics learned from the dataset.

Each candidate is tracked with the controller (`track`) from the current observation, as
`model` and `sim` do, but every step is the learned ensemble's prediction (the members'
mean next state) instead of the point mass's equations and the wall map: the model knows
what the dataset shows (how the particle moves, where the data's trajectories stop at
walls) and nothing else. Score = steps within the goal radius to the episode's end
(`ctx.steps_left`, else the plan's remaining rows), minus ``uncertainty_weight`` times the
ensemble's disagreement summed over those steps. ``tie_break="closest"`` adds 0.5 exp(-d),
d the rollout's closest approach to the goal: candidates of equal return (on Medium most
often all zero: the learned rollouts fall short far more than the true ones) are ranked by
how near they come, and a return is never outranked; ``"geodesic"`` measures "near" along
the shortest path on the learned map instead of the straight line through its walls. ``contact`` is how a step that would
leave the learned map ends (`DynamicsEnsemble.step`): ``axis`` cancels the move axis by axis,
``smooth`` slides along the blurred map's edge. ``terminal="geodesic"`` (with a rollout
shorter than the episode, ``rollout_steps``) adds the return the learned map promises after
the rollout: the steps left beyond it less the time to cover the shortest path on the map
(the blurred grid's ``contact_level`` set) from the rollout's end to the goal radius at the
dataset's RMS speed; so candidates that do not arrive within the rollout are ranked by the
progress they make along the maze, not through its walls. ``fill_holes`` counts the map's
small enclosed unvisited regions as free (an open room's centre, which the expert steers
round; `DynamicsEnsemble.filled_support`), and ``contact_levels`` rolls every candidate out
against the wall at each of several levels and averages its scores. All N x K rollouts
step together in torch.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path

import numpy as np
import torch

from vdiff.config.choices import Contact, Terminal, TieBreak, names
from vdiff.config.knowledge import Declares, Read
from vdiff.models.dynamics import CONTACT_LEVEL, CONTACT_SIGMA, CONTACTS
from vdiff.planning.controller import TRACK_READS, track
from vdiff.planning.scorers import GOAL_RADIUS, ScoreContext

#: (state [B, 4], action [B, 2]) -> (next state [B, 4], disagreement [B])
StepFn = Callable[[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


class LearnedScorer(Declares):
    """Score candidates by tracking them on a learned dynamics model.

    step: a `DynamicsEnsemble` (its `step`) or any function with `StepFn`'s signature.
    dtype: the precision the rollouts run in (the ensemble's own by default).
    """

    # the model learned from the dataset; the steps in the goal radius, tracked with the
    # clipped controller (the rollout's length is the policy's: `ScoreContext.steps_left`)
    reads = frozenset({Read.dataset, Read.goal, Read.goal_radius}) | TRACK_READS

    def __init__(self, step, goal_radius: float = GOAL_RADIUS, clip: float = 1.0,
                 rollout_steps: int | None = None, uncertainty_weight: float = 0.0,
                 dtype: torch.dtype | None = None, tie_break: str = "none",
                 contact: str = "axis", contact_sigma: float = CONTACT_SIGMA,
                 contact_level: float = CONTACT_LEVEL, terminal: str = "none",
                 contact_levels: Sequence[float] | None = None, fill_holes: float = 0.0) -> None:
        if uncertainty_weight < 0:
            raise ValueError(f"uncertainty_weight must be >= 0, got {uncertainty_weight}")
        for name, value, choice in (("tie_break", tie_break, TieBreak),
                                    ("terminal", terminal, Terminal)):
            if value not in names(choice):
                raise ValueError(f"{name} must be one of {names(choice)}, got {value!r}")
        self.tie_break = tie_break
        for name, value in (("terminal", terminal), ("tie_break", tie_break)):
            if value == "geodesic" and not (isinstance(step, torch.nn.Module)
                                            and getattr(step, "has_support", False)):
                raise ValueError(f"{name}='geodesic' needs a dynamics model with a learned map")
        self.terminal = terminal
        self.contact_sigma, self.contact_level = contact_sigma, contact_level
        self.model = step if isinstance(step, torch.nn.Module) else None
        if contact not in CONTACTS:
            raise ValueError(f"contact must be one of {CONTACTS}, got {contact!r}")
        if contact_sigma <= 0:
            raise ValueError(f"contact_sigma must be > 0, got {contact_sigma}")
        if not 0 < contact_level < 1:
            raise ValueError(f"contact_level must be in (0, 1), got {contact_level}")
        self.levels = tuple(float(v) for v in contact_levels) if contact_levels else (contact_level,)
        if not all(0 < v < 1 for v in self.levels):
            raise ValueError(f"contact_levels must be in (0, 1), got {list(self.levels)}")
        if contact_levels and (self.model is None or contact != Contact.smooth):
            raise ValueError("contact_levels needs a dynamics model with contact='smooth'")
        if fill_holes < 0:
            raise ValueError(f"fill_holes must be >= 0, got {fill_holes}")
        if fill_holes and (self.model is None or contact != Contact.smooth):
            raise ValueError("fill_holes needs a dynamics model with contact='smooth'")
        self.holes = float(fill_holes)
        self.step: StepFn = (partial(step.step, contact=contact, contact_sigma=contact_sigma,
                                     contact_level=self.levels[0], holes=self.holes)
                             if self.model is not None else step)
        if dtype is None:
            dtype = next(self.model.parameters()).dtype if self.model is not None else torch.float64
        self.dtype = dtype
        self.goal_radius = goal_radius
        self.clip = clip
        self.rollout_steps = rollout_steps
        self.uncertainty_weight = float(uncertainty_weight)

    def __call__(self, states: np.ndarray, ctx: ScoreContext) -> np.ndarray:
        n, k, horizon = np.shape(states)[:3]
        rows = np.asarray(ctx.rows, dtype=np.int64)
        full = (horizon - 1 - rows) if ctx.steps_left is None else np.asarray(ctx.steps_left)
        left = np.maximum(full if self.rollout_steps is None
                          else np.minimum(full, self.rollout_steps), 1)  # [N]
        plans = torch.as_tensor(np.asarray(states), dtype=self.dtype).reshape(n * k, horizon, -1)
        # each candidate rolled out once per learned wall (contact_levels), all in one batch:
        # as k * L candidates whose scores are averaged over their L walls at the end
        n_levels = len(self.levels)
        plans = plans.repeat_interleave(n_levels, 0)
        level = torch.tensor(self.levels, dtype=self.dtype).repeat(n * k)
        step_fn = partial(self.step, contact_level=level) if n_levels > 1 else self.step
        k = k * n_levels
        obs = torch.as_tensor(np.asarray(ctx.obs)[:, :4], dtype=self.dtype)
        state = obs.repeat_interleave(k, 0)  # [N*K, 4]
        goal = torch.as_tensor(np.asarray(ctx.goal), dtype=self.dtype).repeat_interleave(k, 0)
        t0 = torch.as_tensor(rows).repeat_interleave(k)
        steps_left = torch.as_tensor(left).repeat_interleave(k)
        returns = torch.zeros(n * k, dtype=torch.float64)
        penalty = torch.zeros(n * k, dtype=torch.float64)
        closest = torch.full((n * k,), math.inf, dtype=torch.float64)
        paths = self._geodesics(goal) if self.tie_break == TieBreak.geodesic else None
        with torch.no_grad():
            for step in range(int(left.max())):
                u = track(plans, t0 + step, state, clip=self.clip)
                state, spread = step_fn(state, u)
                live = step < steps_left
                near = torch.hypot(state[:, 0] - goal[:, 0], state[:, 1] - goal[:, 1])
                returns += ((near <= self.goal_radius) & live).double()
                if paths is not None:
                    near = self._path_left(paths, state)
                closest = torch.where(live, torch.minimum(closest, near.double()), closest)
                penalty += torch.where(live, spread.double(), 0.0)
        scores = returns - self.uncertainty_weight * penalty
        if self.terminal == Terminal.geodesic:
            scores = scores + self._beyond(state, goal, np.maximum(full - left, 0), k)
        if self.tie_break != TieBreak.none:
            scores = scores + 0.5 * torch.exp(-closest)
        return scores.reshape(n, k // n_levels, n_levels).mean(-1).numpy()

    def _geodesics(self, goal: torch.Tensor) -> list[tuple[torch.Tensor, tuple]]:
        """(rows [M] of the batch, the learned map's geodesic field of their goal), one per
        distinct goal (a single-task maze has one)."""
        out = []
        for g in torch.unique(goal, dim=0):
            rows = (goal == g).all(-1).nonzero()[:, 0]
            out.append((rows, self.model.geodesic_field(g, self.contact_sigma, self.contact_level,
                                                        self.holes)))
        return out

    def _path_left(self, paths: list, state: torch.Tensor) -> torch.Tensor:
        """[B] the shortest path on the learned map from each state to its goal."""
        dist = torch.empty(len(state), dtype=torch.float64)
        for rows, field in paths:
            dist[rows] = self.model.geodesic_at(field, state[rows, :2]).double()
        return dist

    def _beyond(self, state: torch.Tensor, goal: torch.Tensor, beyond: np.ndarray,
                k: int) -> torch.Tensor:
        """[N*K] the return after the rollout the learned map promises: of the ``beyond``
        steps left, those after the shortest path from the rollout's end to the goal
        radius, at the dataset's RMS speed."""
        steps = (self._path_left(self._geodesics(goal), state) - self.goal_radius).clamp_min(0)
        steps = steps / max(self.model.speed, 1e-9)
        return (torch.as_tensor(beyond, dtype=torch.float64).repeat_interleave(k) - steps).clamp_min(0)


class GeodesicSubgoals(Declares):
    """Where a plan should head when its goal is out of its reach: a point along the learned
    map's shortest path to the goal.

    A plan of H rows covers at most about the dataset's RMS speed times its H - 1 - row
    remaining rows; a goal farther along the maze than that cannot be arrived at within
    the plan, and a plan conditioned on it anyway is one the model never saw in training.
    So the plan's goal becomes the point ``reach`` x that distance along the path on the
    learned map (the blurred visited grid's ``level`` set, ``DynamicsEnsemble.geodesic_field``)
    and the true goal once it lies within it: receding replanning moves the point ahead as
    the particle advances, a hierarchy whose high level is the map the dataset draws.

    ``heading=False`` keeps the goal as the plan's (for waypoints alone).
    ``sight``: besides that point (or the goal), a waypoint: the farthest of ``SIGHT_POINTS``
    points along the path to it before the first that the straight line from the particle does not reach
    inside the learned map, its position (not its velocity) conditioned on the row at which
    the dataset's RMS speed arrives there along the path (``via``). A goal two cells away
    round a wall is near in a straight line, and the model, conditioned on it, plans through
    the wall; the corner seen from the particle is where the plan should pass first.
    Nothing but the dataset and the goal enters. Called as
    ``subgoals(xy [M, 2], goal [M, 2], rows_left) -> [M, 2]``.
    """

    reads = frozenset({Read.dataset, Read.goal})  # the learned map's paths to the goal
    SIGHT_POINTS = 8  # candidate points along the path, evenly spaced up to the subgoal
    SIGHT_SAMPLES = 24  # points tested along each straight line
    # a line that grazes the wall counts as in sight: the path's points are cell centres on
    # the wall's edge, so the line to one runs along it
    SIGHT_LEVEL = 0.5  # of the wall's level

    def __init__(self, model, reach: float = 1.0, sigma: float = CONTACT_SIGMA,
                 level: float = CONTACT_LEVEL, holes: float = 0.0, heading: bool = True,
                 sight: bool = False) -> None:
        if not getattr(model, "has_support", False):
            raise ValueError("subgoals need a dynamics model with a learned map")
        if reach <= 0:
            raise ValueError(f"reach must be > 0, got {reach}")
        self.model, self.reach, self.sigma, self.level = model, float(reach), sigma, level
        self.holes = float(holes)  # the map's filled holes, as the scorer's (fill_holes)
        self.heading, self.sight = bool(heading), bool(sight)

    def __call__(self, xy, goal, rows_left: int) -> np.ndarray:
        xy = torch.as_tensor(np.asarray(xy, dtype=np.float64)[:, :2])
        goal = np.asarray(goal, dtype=np.float64)
        out = goal.copy()
        if not self.heading:
            return out
        distance = self._distance(rows_left)
        for g, rows, field in self._fields(goal):
            far = self.model.geodesic_at(field, xy[rows]).numpy() > distance
            point = self.model.geodesic_waypoint(field, xy[rows], distance).numpy()
            out[rows] = np.where(far[:, None], point, g)
        return out

    def via(self, xy, goal, rows_left: int) -> tuple[np.ndarray, np.ndarray]:
        """(``[M, 2]`` the waypoint in sight on the way to ``__call__``'s point, ``[M]`` how
        many rows ahead the dataset's RMS speed reaches it along the path; 0 where that
        point itself is in sight, or the waypoint would fall on the plan's last row)."""
        xy = torch.as_tensor(np.asarray(xy, dtype=np.float64)[:, :2])
        goal = np.asarray(goal, dtype=np.float64)
        points, ahead = np.zeros((len(xy), 2)), np.zeros(len(xy), dtype=np.int64)
        distance = self._distance(rows_left)
        for _, rows, field in self._fields(goal):
            point, along = self._in_sight(field, xy[rows], distance)
            points[rows] = point.numpy()
            ahead[rows] = np.ceil(along.numpy() / self.model.speed).astype(np.int64)
        ahead[ahead >= max(int(rows_left), 1)] = 0
        return points, ahead

    def _distance(self, rows_left: int) -> float:
        return self.reach * self.model.speed * max(int(rows_left), 1)

    def _fields(self, goal: np.ndarray):
        for g in np.unique(goal, axis=0):
            rows = np.flatnonzero((goal == g).all(-1))
            yield g, rows, self.model.geodesic_field(torch.as_tensor(g), self.sigma, self.level,
                                                     self.holes)

    def visible(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        """``[B]`` whether the straight line from each of ``a [B, 2]`` to ``b [B, 2]`` stays in
        the learned map (the blurred grid at or above ``SIGHT_LEVEL`` x ``level``; its end
        points excepted, which may sit a hair outside it)."""
        t = torch.linspace(0.0, 1.0, self.SIGHT_SAMPLES + 2, dtype=torch.float64)[1:-1]
        line = a[:, None] + t[None, :, None] * (b - a)[:, None]  # [B, S, 2]
        field = self.model.support_field(self.sigma, holes=self.holes)
        value, _ = self.model.field_at(field, line.reshape(-1, 2))
        return (value.reshape(line.shape[:2]) >= self.SIGHT_LEVEL * self.level).all(-1)

    def _in_sight(self, field, xy: torch.Tensor, distance: float) -> tuple[torch.Tensor, torch.Tensor]:
        """(``[B, 2]`` the farthest of ``SIGHT_POINTS`` points along the path, up to
        ``distance`` or the goal, before the first out of sight, ``[B]`` how far along the
        path it is; 0 where the last point is in sight or no path on the map leads from
        ``xy``)."""
        left = self.model.geodesic_at(field, xy).double()
        span = torch.clamp(left, max=distance)  # how far along the path the points go
        n = self.SIGHT_POINTS
        frac = torch.arange(1, n + 1, dtype=torch.float64) / n
        reach = (span[:, None] * frac[None]).reshape(-1)  # [B * n]
        many = xy.double().repeat_interleave(n, dim=0)
        points = self.model.geodesic_waypoint(field, many, reach).reshape(-1, n, 2)
        seen = self.visible(many, points.reshape(-1, 2)).reshape(-1, n)
        # the first point out of sight ends the run: the rest may be seen again past a wall
        ok = seen.long().cumprod(dim=-1).sum(-1)  # how many from the start are in sight
        pick = (ok - 1).clamp_min(0)  # none in sight: the first point, the path's next step
        index = torch.arange(len(xy))
        along = span * frac[pick]
        lost = (points[:, -1] == xy.double()).all(-1)  # the waypoint's "no path"
        along = torch.where((ok == n) | lost, torch.zeros_like(along), along)
        return points[index, pick], along


def load_learned_dynamics(maze: str, dynamics: str | Path | None, who: str = "the learned scorer"):
    """The dynamics model file for ``maze``; a file for another maze is refused."""
    if not dynamics:
        raise ValueError(f"{who} needs a dynamics model: eval.planner.scorer.dynamics=PATH "
                         "(vdiff dynamics train writes one)")
    from vdiff.dynamics.io import load_dynamics

    model = load_dynamics(dynamics)
    trained_on = model.meta.get("maze")
    if trained_on != maze:
        raise ValueError(f"{dynamics}: dynamics learned on {trained_on!r}, planning in {maze!r}")
    return model


def build_learned(maze: str, dynamics: str | Path | None = None, uncertainty_weight: float = 0.0,
                  **kwargs) -> LearnedScorer:
    """The scorer for ``maze`` from a model file; a file for another maze is refused."""
    model = load_learned_dynamics(maze, dynamics)
    return LearnedScorer(model, uncertainty_weight=uncertainty_weight, **kwargs)
