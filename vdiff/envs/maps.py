"""D4RL's Maze2D layouts and grid helpers, in D4RL's qpos frame.

D4RL's frame: a position is `(x, y)` with x the *row* index and y the *column* index of
the layout string. D4RL puts the particle body at world (1.2, 1.2) while the wall box of
cell (i, j) is centred at world (i + 1, j + 1), so in qpos coordinates

- the nominal centre of cell (i, j) is (i, j): resets, fixed goals and the waypoint
  expert's targets all sit there (`cell_center`);
- the wall square of cell (i, j) is [i - 0.7, i + 0.3] x [j - 0.7, j + 0.3], centred at
  (i - 0.2, j - 0.2) (`cell_bounds`, `wall_center`, `xy_to_cell`).

The expert rounds positions to the nearest nominal centre (`gridify`), as D4RL's
controller does; collision geometry uses the wall squares.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

WALL = "#"
FREE = "O"
GOAL = "G"

#: Offset of D4RL's particle body from the wall grid (qpos (i, j) is world (i+1.2, j+1.2)).
PARTICLE_OFFSET = 0.2

#: Neighbour order of D4RL's gridcraft actions (UP, DOWN, LEFT, RIGHT as (row, col)
#: offsets). Q-iteration's argmax takes the first best action, so shortest-path ties are
#: broken in this order.
NEIGHBOUR_ORDER: tuple[tuple[int, int], ...] = ((0, -1), (0, 1), (-1, 0), (1, 0))


@dataclass(frozen=True)
class MazeSpec:
    """One D4RL maze: its layout, goal cell, episode length and D4RL's reference returns."""

    name: str
    env_id: str
    layout: tuple[str, ...]
    goal_cell: tuple[int, int]
    max_episode_steps: int
    ref_min: float
    ref_max: float

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, columns) of the layout."""
        return len(self.layout), len(self.layout[0])

    @property
    def gym_id(self) -> str:
        """The id vdiff registers with gymnasium, e.g. `vdiff/maze2d-umaze-v1`."""
        return f"vdiff/{self.env_id}"

    @cached_property
    def walls(self) -> np.ndarray:
        """[rows, cols] bool, True for wall cells."""
        return np.array([[c == WALL for c in row] for row in self.layout], dtype=bool)


def _layout(rows: str) -> tuple[str, ...]:
    return tuple(rows.split())


MAZES: dict[str, MazeSpec] = {
    "umaze": MazeSpec(
        name="umaze",
        env_id="maze2d-umaze-v1",
        layout=_layout(
            """
            #####
            #GOO#
            ###O#
            #OOO#
            #####
            """
        ),
        goal_cell=(1, 1),
        max_episode_steps=300,
        ref_min=23.85,
        ref_max=161.86,
    ),
    "medium": MazeSpec(
        name="medium",
        env_id="maze2d-medium-v1",
        layout=_layout(
            """
            ########
            #OO##OO#
            #OO#OOO#
            ##OOO###
            #OO#OOO#
            #O#OO#O#
            #OOO#OG#
            ########
            """
        ),
        goal_cell=(6, 6),
        max_episode_steps=600,
        ref_min=13.13,
        ref_max=277.39,
    ),
    "large": MazeSpec(
        name="large",
        env_id="maze2d-large-v1",
        layout=_layout(
            """
            ############
            #OOOO#OOOOO#
            #O##O#O#O#O#
            #OOOOOO#OOO#
            #O####O###O#
            #OO#O#OOOOO#
            ##O#O#O#O###
            #OO#OOO#OGO#
            ############
            """
        ),
        goal_cell=(7, 9),
        max_episode_steps=800,
        ref_min=6.7,
        ref_max=273.99,
    ),
}


def get_maze(name_or_env_id: str) -> MazeSpec:
    """Look a maze up by short name ("umaze") or id ("maze2d-umaze-v1", "vdiff/maze2d-umaze-v1")."""
    key = name_or_env_id.removeprefix("vdiff/")
    if key in MAZES:
        return MAZES[key]
    for spec in MAZES.values():
        if spec.env_id == key:
            return spec
    known = ", ".join(sorted(MAZES) + [s.env_id for s in MAZES.values()])
    raise ValueError(f"unknown maze {name_or_env_id!r}; known: {known}")


def cell_center(i: int, j: int) -> tuple[float, float]:
    """D4RL's nominal centre of cell (i, j) in qpos coordinates: where resets and goals sit."""
    return float(i), float(j)


def wall_center(i: int, j: int) -> tuple[float, float]:
    """Geometric centre of cell (i, j)'s wall square in qpos coordinates."""
    return i - PARTICLE_OFFSET, j - PARTICLE_OFFSET


def cell_bounds(i: int, j: int) -> tuple[tuple[float, float], tuple[float, float]]:
    """((x_lo, x_hi), (y_lo, y_hi)) of cell (i, j)'s square in qpos coordinates."""
    cx, cy = wall_center(i, j)
    return (cx - 0.5, cx + 0.5), (cy - 0.5, cy + 0.5)


def xy_to_cell(xy: np.ndarray) -> np.ndarray:
    """[..., 2] qpos positions -> [..., 2] int: the cell whose wall square contains them."""
    xy = np.asarray(xy, dtype=np.float64)
    return np.floor(xy + (0.5 + PARTICLE_OFFSET)).astype(np.int64)


def gridify(x: float, y: float) -> tuple[int, int]:
    """D4RL's controller rounding: the cell whose nominal centre is nearest (Python round)."""
    return int(round(x)), int(round(y))


def free_cells(spec: MazeSpec) -> list[tuple[int, int]]:
    """All non-wall cells (free and goal), sorted: D4RL's reset and random-goal locations."""
    rows, cols = spec.shape
    return [(i, j) for i in range(rows) for j in range(cols) if not spec.walls[i, j]]


def is_free(spec: MazeSpec, xy: np.ndarray) -> np.ndarray:
    """[..., 2] qpos positions -> [...] bool: inside the maze and not inside a wall square."""
    cells = xy_to_cell(xy)
    rows, cols = spec.shape
    i, j = cells[..., 0], cells[..., 1]
    inside = (i >= 0) & (i < rows) & (j >= 0) & (j < cols)
    free = np.zeros(i.shape, dtype=bool)
    free[inside] = ~spec.walls[i[inside], j[inside]]
    return free


def bfs_distances(spec: MazeSpec, goal_cell: tuple[int, int]) -> np.ndarray:
    """[rows, cols] int: steps from every free cell to `goal_cell` (-1 for walls)."""
    _check_cell(spec, goal_cell)
    dist = np.full(spec.shape, -1, dtype=np.int64)
    dist[goal_cell] = 0
    queue = deque([goal_cell])
    rows, cols = spec.shape
    while queue:
        i, j = queue.popleft()
        for di, dj in NEIGHBOUR_ORDER:
            ni, nj = i + di, j + dj
            if 0 <= ni < rows and 0 <= nj < cols and not spec.walls[ni, nj] and dist[ni, nj] < 0:
                dist[ni, nj] = dist[i, j] + 1
                queue.append((ni, nj))
    return dist


def shortest_path(
    spec: MazeSpec, start_cell: tuple[int, int], goal_cell: tuple[int, int]
) -> list[tuple[int, int]]:
    """Cells from `start_cell` to `goal_cell`, both included, along a shortest path.

    Reproduces the greedy rollout of D4RL's Q-iteration: from each cell, step to the
    first neighbour (in `NEIGHBOUR_ORDER`) that is closest to the goal. The start may be a
    wall cell (D4RL rounds positions, which can land in one); the path then leaves it
    through its best free neighbour. Raises ValueError when the goal is unreachable.
    """
    dist = bfs_distances(spec, goal_cell)
    rows, cols = spec.shape
    if not (0 <= start_cell[0] < rows and 0 <= start_cell[1] < cols):
        raise ValueError(f"start cell {start_cell} is outside the {spec.name} maze")
    path = [tuple(start_cell)]
    cell = tuple(start_cell)
    while cell != tuple(goal_cell):
        best, best_d = None, None
        for di, dj in NEIGHBOUR_ORDER:
            ni, nj = cell[0] + di, cell[1] + dj
            if 0 <= ni < rows and 0 <= nj < cols and dist[ni, nj] >= 0:
                if best_d is None or dist[ni, nj] < best_d:
                    best, best_d = (ni, nj), dist[ni, nj]
        if best is None or (dist[cell] >= 0 and best_d >= dist[cell]):
            raise ValueError(f"goal {goal_cell} is unreachable from {start_cell} in {spec.name}")
        path.append(best)
        cell = best
    return path


def _check_cell(spec: MazeSpec, cell: tuple[int, int]) -> None:
    rows, cols = spec.shape
    i, j = cell
    if not (0 <= i < rows and 0 <= j < cols) or spec.walls[i, j]:
        raise ValueError(f"cell {cell} is not a free cell of the {spec.name} maze")


def normalized_score(returns: np.ndarray | Sequence[float], spec: MazeSpec | str) -> np.ndarray:
    """Per-episode scores (R - ref_min) / (ref_max - ref_min), D4RL's maze2d references."""
    spec = get_maze(spec) if isinstance(spec, str) else spec
    returns = np.asarray(returns, dtype=np.float64)
    return (returns - spec.ref_min) / (spec.ref_max - spec.ref_min)
