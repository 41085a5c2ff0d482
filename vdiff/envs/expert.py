"""D4RL's waypoint expert (`d4rl/pointmaze/waypoint_controller.py`), reimplemented.

Behaviour kept from D4RL, because the reference returns and datasets depend on it:

- the target is rounded to a cell (`gridify`); waypoints are recomputed *only* when that
  cell changes, from the rounded current position, along D4RL's Q-iteration shortest path
  (`maps.shortest_path`, same tie-breaking);
- every waypoint but the last is the next cell's centre minus U(0, 0.2) per axis; the last
  is the target cell's centre;
- action = clip(p_gain * (waypoint - xy) + d_gain * velocity, -1, 1) with p_gain 10,
  d_gain -1; the next waypoint is taken once within `solve_thresh` (0.1) of the current one
  while moving less than 0.1 per step; the task is "solved" (done) within 0.1 of the target
  cell's centre, and the expert then servos on the target itself;
- so a controller reused across episodes with an unchanged target keeps the previous
  episode's waypoints: that is why D4RL's reference expert fails about half its episodes.

Per-step arithmetic is on Python floats: the controller runs once per generated sample.
"""

from __future__ import annotations

import math

import numpy as np

from vdiff.envs.maps import MazeSpec, gridify, shortest_path

WAYPOINT_JITTER = 0.2  # D4RL: waypoint = cell - U(0, 1) * 0.2
VEL_THRESH = 0.1  # D4RL: position change per step below which the point counts as still


class WaypointController:
    """D4RL's waypoint controller for one maze; `reset()` forgets the target and waypoints."""

    def __init__(
        self,
        spec: MazeSpec,
        p_gain: float = 10.0,
        d_gain: float = -1.0,
        solve_thresh: float = 0.1,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.spec = spec
        self.p_gain = p_gain
        self.d_gain = d_gain
        self.solve_thresh = solve_thresh
        self.rng = rng if rng is not None else np.random.default_rng()
        self.reset()

    def reset(self) -> None:
        """Forget the target, so the next `get_action` plans afresh (a fresh controller)."""
        self._target: tuple[int, int] | None = None
        self._waypoints: list[tuple[float, float]] = []
        self._idx = 0
        self._prev = (0.0, 0.0)

    @property
    def waypoints(self) -> list[tuple[float, float]]:
        """The current waypoints (next cell first, target cell last)."""
        return list(self._waypoints)

    @property
    def waypoint_index(self) -> int:
        return self._idx

    def get_action(
        self, xy: np.ndarray, vel: np.ndarray, target_xy: np.ndarray
    ) -> tuple[np.ndarray, bool]:
        """D4RL's `get_action(location, velocity, target)` -> (action [2], solved)."""
        x, y = float(xy[0]), float(xy[1])
        target = gridify(float(target_xy[0]), float(target_xy[1]))
        if self._target is None or target != self._target:
            self._new_target(x, y, target)
        tx, ty = self._target
        moved = math.hypot(self._prev[0] - x, self._prev[1] - y)
        not_solved = math.hypot(x - tx, y - ty) >= self.solve_thresh or moved >= VEL_THRESH
        wx, wy = self._waypoints[self._idx] if not_solved else (float(tx), float(ty))
        ax = self.p_gain * (wx - x) + self.d_gain * float(vel[0])
        ay = self.p_gain * (wy - y) + self.d_gain * float(vel[1])
        near = math.hypot(x - wx, y - wy) < self.solve_thresh
        if not_solved and near and moved < VEL_THRESH:
            # D4RL steps past the last waypoint only when the path ended short of the target
            # (its q-iteration horizon); stay on the last one instead of indexing past it.
            self._idx = min(self._idx + 1, len(self._waypoints) - 1)
        self._prev = (x, y)
        action = np.array([min(max(ax, -1.0), 1.0), min(max(ay, -1.0), 1.0)])
        return action, not not_solved

    def _new_target(self, x: float, y: float, target: tuple[int, int]) -> None:
        """Plan waypoints from the rounded position to `target` (D4RL's `_new_target`)."""
        start = gridify(x, y)
        cells = shortest_path(self.spec, start, target)[1:] or [target]
        jitter = self.rng.uniform(size=(len(cells), 2)) * WAYPOINT_JITTER
        self._waypoints = [
            (float(i), float(j)) if k == len(cells) - 1 else (i - jitter[k, 0], j - jitter[k, 1])
            for k, (i, j) in enumerate(cells)
        ]
        self._idx = 0
        self._prev = (float(start[0]), float(start[1]))
        self._target = target
