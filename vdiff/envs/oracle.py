"""The oracle: the best return a controller can get, and an upper bound on it.

The return counts the steps spent within 0.5 of the goal, so the best controller reaches
the goal disk as early as possible and stays. Two numbers bracket that optimum:

- `OraclePolicy` (a return any controller *can* get): follow the taut (string-pulled)
  path through the corridors at full per-axis speed, aiming at the farthest visible corner;
  brake toward the goal point at the deceleration the motors allow (so it enters the disk
  near full speed and stops inside); then servo on the goal. The velocity clip is per
  axis, so it saturates the larger velocity component (diagonals are ~1.4x faster).
  `oracle_returns` runs a small grid of its parameters on the true simulator for each
  episode and keeps the best: the dynamics are deterministic, so this is still one fixed
  action sequence per episode, i.e. a controller.
- `return_upper_bound` (a return no controller can beat): the velocity is clipped to 5
  per axis before each step and one step of full thrust adds at most gear / mass * dt, so
  the Chebyshev length a path covers per step is capped and grows no faster than that from
  the start's speed. The Chebyshev geodesic distance to the disk (breadth-first search on a
  0.02 grid of the free space) then gives the earliest possible entry step. It ignores
  the speed a slanted contact at a wall corner can move from one axis to the other, so it
  is a kinematic bound rather than a proof; on the reference episodes the oracle gets
  within 6-9% of it.

The oracle is not the optimum: a cross-entropy search over raw action sequences (100
samples x 15 rounds per episode, far too slow to run for every episode) found 203 against
its 189 on one U-Maze U-turn episode, 222 against 215 on another, and nothing better on a
third. The optimum lies between `oracle_returns` and `return_upper_bound`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import product

import numpy as np

from vdiff.envs.maps import MazeSpec, cell_bounds, get_maze, shortest_path, wall_center, xy_to_cell
from vdiff.envs.maze2d import GOAL_RADIUS, MAX_VELOCITY, Maze2DEnv

PARTICLE_RADIUS = 0.1  # the particle geom's sphere radius
DT = 0.01  # MuJoCo timestep of the point-mass model
MAX_ACCEL = 100.0 / 4.18879  # gear / particle mass (a water-density sphere of radius 0.1)
MAX_STEP = 0.0523  # > DT * (5 + DT * MAX_ACCEL): the most one step moves along an axis
GRID_RES = 0.02
SETTLED = 0.02  # distance and speed below which the goal servo has come to rest


@dataclass(frozen=True)
class ClearanceMap:
    """Distance from points on a grid (qpos frame) to the nearest wall square."""

    dist: np.ndarray  # [nx, ny]
    origin: tuple[float, float]
    res: float

    def lookup(self, xy: np.ndarray) -> np.ndarray:
        """[..., 2] positions -> [...] clearance of the nearest grid point (0 outside)."""
        idx = np.rint((np.asarray(xy) - self.origin) / self.res).astype(np.int64)
        ix, iy = idx[..., 0], idx[..., 1]
        inside = (ix >= 0) & (ix < self.dist.shape[0]) & (iy >= 0) & (iy < self.dist.shape[1])
        out = np.zeros(ix.shape)
        out[inside] = self.dist[ix[inside], iy[inside]]
        return out

    def points(self) -> tuple[np.ndarray, np.ndarray]:
        """The grid's x and y coordinates."""
        nx, ny = self.dist.shape
        return self.origin[0] + self.res * np.arange(nx), self.origin[1] + self.res * np.arange(ny)


def clearance_map(spec: MazeSpec, res: float = GRID_RES) -> ClearanceMap:
    """Exact distance to the nearest wall square on a `res` grid covering the maze."""
    rows, cols = spec.shape
    (x0, _), (y0, _) = cell_bounds(0, 0)
    xs = x0 + res * np.arange(int(round(rows / res)) + 1)
    ys = y0 + res * np.arange(int(round(cols / res)) + 1)
    px, py = np.meshgrid(xs, ys, indexing="ij")
    dist = np.full(px.shape, np.inf)
    for i, j in zip(*np.nonzero(spec.walls), strict=True):
        (xlo, xhi), (ylo, yhi) = cell_bounds(int(i), int(j))
        dx = np.maximum(np.maximum(xlo - px, px - xhi), 0.0)
        dy = np.maximum(np.maximum(ylo - py, py - yhi), 0.0)
        np.minimum(dist, np.hypot(dx, dy), out=dist)
    return ClearanceMap(dist, (float(xs[0]), float(ys[0])), res)


def visible(cmap: ClearanceMap, a: np.ndarray, b: np.ndarray, clearance: float) -> bool:
    """True when the segment a-b keeps `clearance` from every wall (sampled at the grid)."""
    ax, ay, bx, by = float(a[0]), float(a[1]), float(b[0]), float(b[1])
    n = max(2, int(math.hypot(bx - ax, by - ay) / cmap.res) + 2)
    f = np.arange(n) / (n - 1)
    ix = np.rint((ax + f * (bx - ax) - cmap.origin[0]) / cmap.res).astype(np.int64)
    iy = np.rint((ay + f * (by - ay) - cmap.origin[1]) / cmap.res).astype(np.int64)
    nx, ny = cmap.dist.shape
    if ix.min() < 0 or iy.min() < 0 or ix.max() >= nx or iy.max() >= ny:
        return False
    return bool(cmap.dist[ix, iy].min() >= clearance)


def taut_path(
    spec: MazeSpec, cmap: ClearanceMap, start: np.ndarray, goal: np.ndarray, clearance: float
) -> np.ndarray:
    """[K, 2] corners of the string-pulled path from `start` to `goal` (goal last).

    The corridor is the BFS cell path (through the wall squares' centres); pulling keeps,
    from each corner, the farthest later point still visible with `clearance`.
    """
    cells = shortest_path(spec, tuple(xy_to_cell(start)), tuple(xy_to_cell(goal)))
    pts = [np.asarray(start, float)] + [np.array(wall_center(*c)) for c in cells[1:-1]]
    pts.append(np.asarray(goal, float))
    corners, anchor = [], 0
    while anchor < len(pts) - 1:
        nxt = anchor + 1
        for k in range(len(pts) - 1, anchor + 1, -1):
            if visible(cmap, pts[anchor], pts[k], clearance):
                nxt = k
                break
        corners.append(pts[nxt])
        anchor = nxt
    return np.array(corners) if corners else np.asarray(goal, float)[None]


@dataclass(frozen=True)
class OracleParams:
    """One member of the oracle's controller family."""

    clearance: float = 0.15  # how close to walls the taut path and line of sight may pass
    brake: float = 20.0  # planned deceleration toward the goal point (the motors give ~23.9)
    gain: float = 5.0  # velocity-tracking gain; large = bang-bang
    corner_speed: float = MAX_VELOCITY  # speed to brake to at a corner before turning


class OraclePolicy:
    """Taut path at full speed, braking into the goal (see the module docstring)."""

    def __init__(self, spec: MazeSpec | str, params: OracleParams | None = None) -> None:
        self.spec = get_maze(spec) if isinstance(spec, str) else spec
        self.params = params or OracleParams()
        self.cmap = clearance_map(self.spec)
        self.paths: list[np.ndarray] = []
        self.aim = np.zeros(0, dtype=np.int64)
        self.goal = np.zeros((0, 2))

    def reset(self, obs: np.ndarray, goal: np.ndarray, mask: np.ndarray | None = None) -> None:
        p = self.params
        self.goal = np.asarray(goal, dtype=np.float64).reshape(-1, 2).copy()
        self.paths = [
            taut_path(self.spec, self.cmap, o[:2], g, p.clearance)
            for o, g in zip(obs, self.goal, strict=True)
        ]
        self.aim = np.zeros(len(obs), dtype=np.int64)

    def act(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        return np.array([self.action(k, *o[:4]) for k, o in enumerate(obs)])

    def action(self, k: int, x: float, y: float, vx: float, vy: float) -> tuple[float, float]:
        """Episode k's action from its state (Python floats: rollouts call this a lot)."""
        p, path = self.params, self.paths[k]
        last = len(path) - 1
        # Advance to the farthest corner in sight (progress never goes back).
        while self.aim[k] < last and visible(self.cmap, (x, y), path[self.aim[k] + 1], p.clearance):
            self.aim[k] += 1
        dx, dy = path[self.aim[k], 0] - x, path[self.aim[k], 1] - y
        dist = math.hypot(dx, dy)
        if dist < 1e-9:
            ux = uy = speed = 0.0
        else:
            ux, uy = dx / dist, dy / dist
            speed = MAX_VELOCITY / max(abs(ux), abs(uy))  # saturate the larger axis
            end_speed = 0.0 if self.aim[k] == last else p.corner_speed
            speed = min(speed, math.sqrt(end_speed**2 + 2.0 * p.brake * dist))
        ax = min(max(p.gain * (ux * speed - vx), -1.0), 1.0)
        ay = min(max(p.gain * (uy * speed - vy), -1.0), 1.0)
        return ax, ay


def default_param_grid() -> list[OracleParams]:
    """The controller family `oracle_returns` searches per episode (24 members)."""
    return [
        OracleParams(c, b, g, v)
        for c, b, g, v in product((0.10, 0.12), (12.0, 16.0, 20.0), (3.0, 10.0), (5.0, 2.0))
    ]


def rollout_return(
    env: Maze2DEnv,
    policy: OraclePolicy,
    start: np.ndarray,
    goal: np.ndarray,
    steps: int,
    settle: bool = True,
) -> float:
    """Return of `policy` from the exact state `start` [4] with `goal` [2].

    With `settle`, once the particle rests within `SETTLED` of the goal while servoing on
    it, the remaining steps are counted as rewarded without simulating them: the servo
    holds it there (tests check this against full rollouts).
    """
    obs, _ = env.reset(options={"start": start, "goal": goal})
    policy.reset(obs[None], goal[None])
    last = len(policy.paths[0]) - 1
    total = 0.0
    for t in range(steps):
        obs = env.sim_step(policy.action(0, obs[0], obs[1], obs[2], obs[3]))
        dist = math.hypot(obs[0] - goal[0], obs[1] - goal[1])
        total += float(dist <= GOAL_RADIUS)
        if (
            settle
            and policy.aim[0] == last
            and dist < SETTLED
            and max(abs(obs[2]), abs(obs[3])) < SETTLED
        ):
            return total + (steps - t - 1)
    return total


def oracle_returns(
    spec: MazeSpec | str,
    starts: np.ndarray,
    goals: np.ndarray,
    grid: list[OracleParams] | None = None,
    progress: bool = False,
) -> tuple[np.ndarray, list[OracleParams]]:
    """Per episode, the best return over the controller family -> (returns [E], params)."""
    from tqdm.auto import tqdm

    spec = get_maze(spec) if isinstance(spec, str) else spec
    grid = grid or default_param_grid()
    env = Maze2DEnv(spec.name)
    policies = [OraclePolicy(spec, p) for p in grid]
    best, chosen = np.zeros(len(starts)), []
    for e in tqdm(
        range(len(starts)), desc=f"oracle {spec.name}", disable=not progress, leave=False
    ):
        scores = [
            rollout_return(env, pol, starts[e], goals[e], spec.max_episode_steps)
            for pol in policies
        ]
        i = int(np.argmax(scores))
        best[e] = scores[i]
        chosen.append(grid[i])
    return best, chosen


def geodesic_map(spec: MazeSpec, goal: np.ndarray, res: float = GRID_RES) -> ClearanceMap:
    """Chebyshev geodesic distance (metres, on a `res` grid) from each point the particle's
    centre can occupy to the goal disk; inf for walls and unreachable points."""
    cmap = clearance_map(spec, res)
    free = cmap.dist >= PARTICLE_RADIUS - 0.005  # soft contacts allow a little penetration
    xs, ys = cmap.points()
    px, py = np.meshgrid(xs, ys, indexing="ij")
    frontier = free & (np.hypot(px - goal[0], py - goal[1]) <= GOAL_RADIUS)
    dist = np.full(free.shape, np.inf)
    dist[frontier] = 0.0
    reached = frontier.copy()
    step = 0
    while frontier.any():
        step += 1
        grown = _dilate8(frontier) & free & ~reached
        dist[grown] = step * res
        reached |= grown
        frontier = grown
    return ClearanceMap(dist, cmap.origin, res)


def _dilate8(mask: np.ndarray) -> np.ndarray:
    """Binary dilation with the 3 x 3 neighbourhood (8-connected, Chebyshev unit steps)."""
    out = mask.copy()
    padded = np.pad(mask, 1)
    nx, ny = mask.shape
    for dx in (0, 1, 2):
        for dy in (0, 1, 2):
            out |= padded[dx : dx + nx, dy : dy + ny]
    return out


def return_upper_bound(
    spec: MazeSpec | str, starts: np.ndarray, goal: np.ndarray, steps: int | None = None
) -> np.ndarray:
    """[E] returns no controller can exceed from `starts` [E, 4] with one fixed `goal`.

    Along any path the Chebyshev length covered in one step is dt * |v|_inf, and |v|_inf
    grows by at most dt * gear / mass per step from the start's |v0|_inf and never exceeds
    5 + that (`MAX_STEP`). The first step at which the cumulative maximum reaches the
    Chebyshev geodesic distance d to the disk is the earliest possible entry, so the return
    is at most steps - that + 1. Grid snapping can lengthen d by about 2 grid steps; that
    slack is subtracted so the bound stays an upper bound.
    """
    spec = get_maze(spec) if isinstance(spec, str) else spec
    steps = steps or spec.max_episode_steps
    geo = geodesic_map(spec, np.asarray(goal, float))
    starts = np.asarray(starts, float)
    bounds = np.zeros(len(starts))
    k = np.arange(1, steps + 1)
    for e, s in enumerate(starts):
        d = max(_near_min(geo, s[:2]) - 2.0 * geo.res, 0.0)
        v0 = float(np.max(np.abs(s[2:4]))) if s.size >= 4 else MAX_VELOCITY
        per_step = np.minimum(MAX_STEP, DT * (min(v0, MAX_VELOCITY) + k * DT * MAX_ACCEL))
        covered = np.cumsum(per_step)
        first = int(np.searchsorted(covered, d)) + 1 if d > 0 else 1
        bounds[e] = max(steps - first + 1, 0)
    return bounds


def _near_min(geo: ClearanceMap, xy: np.ndarray) -> float:
    """Smallest grid distance among the grid points around `xy` (one cell either way)."""
    i, j = np.rint((xy - geo.origin) / geo.res).astype(np.int64)
    block = geo.dist[max(i - 1, 0) : i + 2, max(j - 1, 0) : j + 2]
    return float(block.min())
