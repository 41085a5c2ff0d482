"""Exact conversion between D4RL's qpos frame and gymnasium-robotics' PointMaze frame.

gymnasium-robotics centres the maze at the origin with x along the columns and y up the
rows: the wall box of cell (i, j) is centred at world (j + 0.5 - cols / 2, rows / 2 - i - 0.5)
and the particle's qpos is its world position. D4RL's qpos (x, y) = (row, column) has the
wall box of cell (i, j) centred at (i - 0.2, j - 0.2) (see `maps`). Matching the two wall
centres gives

    sim_x = y + 0.7 - cols / 2          sim_y = rows / 2 - 0.7 - x

a rotation by 90 degrees plus a shift. Velocities and actions rotate the same way
(no shift): sim = (d_y, -d_x). The rotation maps each axis onto one axis, so the per-axis
action clip (+-1) and velocity clip (+-5) mean the same in both frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vdiff.envs.maps import PARTICLE_OFFSET, MazeSpec


@dataclass(frozen=True)
class MazeFrame:
    """The shift between the frames, from the layout size (rows, cols)."""

    rows: int
    cols: int

    @classmethod
    def for_spec(cls, spec: MazeSpec) -> MazeFrame:
        rows, cols = spec.shape
        return cls(rows, cols)

    @property
    def shift_x(self) -> float:
        """sim_x = d4rl_y + shift_x."""
        return 0.5 + PARTICLE_OFFSET - self.cols / 2

    @property
    def shift_y(self) -> float:
        """sim_y = shift_y - d4rl_x."""
        return self.rows / 2 - 0.5 - PARTICLE_OFFSET

    def pos_to_sim(self, xy: np.ndarray) -> np.ndarray:
        """[..., 2] D4RL qpos -> [..., 2] gymnasium-robotics world position."""
        xy = np.asarray(xy, dtype=np.float64)
        return np.stack([xy[..., 1] + self.shift_x, self.shift_y - xy[..., 0]], axis=-1)

    def pos_from_sim(self, sim_xy: np.ndarray) -> np.ndarray:
        """[..., 2] gymnasium-robotics world position -> [..., 2] D4RL qpos."""
        sim_xy = np.asarray(sim_xy, dtype=np.float64)
        return np.stack([self.shift_y - sim_xy[..., 1], sim_xy[..., 0] - self.shift_x], axis=-1)

    @staticmethod
    def vec_to_sim(v: np.ndarray) -> np.ndarray:
        """[..., 2] D4RL velocity or action -> gymnasium-robotics (rotation only)."""
        v = np.asarray(v, dtype=np.float64)
        return np.stack([v[..., 1], -v[..., 0]], axis=-1)

    @staticmethod
    def vec_from_sim(v: np.ndarray) -> np.ndarray:
        """[..., 2] gymnasium-robotics velocity or action -> D4RL frame."""
        v = np.asarray(v, dtype=np.float64)
        return np.stack([-v[..., 1], v[..., 0]], axis=-1)
