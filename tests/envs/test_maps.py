"""Maze layouts and grid helpers in D4RL's qpos frame."""

import numpy as np
import pytest

from vdiff.envs.maps import (
    MAZES,
    MazeSpec,
    bfs_distances,
    cell_bounds,
    cell_center,
    free_cells,
    get_maze,
    gridify,
    is_free,
    shortest_path,
    wall_center,
    xy_to_cell,
)


def test_d4rl_layouts_goals_and_lengths():
    expected = {
        "umaze": ((5, 5), (1, 1), 300, 7, 23.85, 161.86),
        "medium": ((8, 8), (6, 6), 600, 26, 13.13, 277.39),
        "large": ((9, 12), (7, 9), 800, 46, 6.7, 273.99),
    }
    for name, (shape, goal, steps, n_free, rmin, rmax) in expected.items():
        spec = MAZES[name]
        assert spec.shape == shape
        assert spec.goal_cell == goal
        assert spec.layout[goal[0]][goal[1]] == "G"
        assert spec.max_episode_steps == steps
        assert len(free_cells(spec)) == n_free
        assert (spec.ref_min, spec.ref_max) == (rmin, rmax)
        assert spec.walls[0].all() and spec.walls[-1].all()  # closed border
        assert spec.walls[:, 0].all() and spec.walls[:, -1].all()


def test_get_maze_accepts_names_and_ids():
    assert get_maze("umaze") is MAZES["umaze"]
    assert get_maze("maze2d-medium-v1") is MAZES["medium"]
    assert get_maze("vdiff/maze2d-large-v1") is MAZES["large"]
    with pytest.raises(ValueError, match="unknown maze"):
        get_maze("maze2d-tiny-v1")


def test_cell_geometry_is_offset_by_0_2():
    # qpos (i, j) is the cell's nominal centre; its wall square is [i-0.7, i+0.3].
    assert cell_center(2, 3) == (2.0, 3.0)
    assert wall_center(2, 3) == pytest.approx((1.8, 2.8))
    (xlo, xhi), (ylo, yhi) = cell_bounds(2, 3)
    assert (xlo, xhi, ylo, yhi) == pytest.approx((1.3, 2.3, 2.3, 3.3))
    xy = np.array([[1.31, 2.31], [2.29, 3.29], [2.0, 3.0], [1.29, 3.0], [2.31, 3.0]])
    np.testing.assert_array_equal(xy_to_cell(xy), [[2, 3], [2, 3], [2, 3], [1, 3], [3, 3]])
    # D4RL's controller rounds instead (nearest nominal centre), with Python's round.
    assert gridify(1.45, 2.55) == (1, 3)
    assert gridify(2.5, 1.5) == (2, 2)


def test_is_free_uses_wall_squares():
    spec = MAZES["umaze"]
    # (1, 1) is free, (2, 1) is a wall: the boundary between them is x = 1.3.
    pts = np.array([[1.0, 1.0], [1.29, 1.0], [1.31, 1.0], [-5.0, 1.0], wall_center(2, 1)])
    np.testing.assert_array_equal(is_free(spec, pts), [True, True, False, False, False])
    centres = np.array([cell_center(*c) for c in free_cells(spec)])
    assert is_free(spec, centres).all()


def test_shortest_path_umaze():
    spec = MAZES["umaze"]
    path = shortest_path(spec, (3, 1), (1, 1))
    assert path == [(3, 1), (3, 2), (3, 3), (2, 3), (1, 3), (1, 2), (1, 1)]
    assert bfs_distances(spec, (1, 1))[3, 1] == len(path) - 1
    assert shortest_path(spec, (1, 1), (1, 1)) == [(1, 1)]


def test_shortest_path_breaks_ties_in_d4rl_action_order():
    # Open 2x2 room: from (1,1) to (2,2) both (1,2) and (2,1) are shortest; D4RL's
    # gridcraft tries column-1, column+1, row-1, row+1 in that order -> (1, 2) first.
    spec = MazeSpec("open", "open-v0", ("####", "#OO#", "#OG#", "####"), (2, 2), 10, 0.0, 1.0)
    assert shortest_path(spec, (1, 1), (2, 2)) == [(1, 1), (1, 2), (2, 2)]
    assert shortest_path(spec, (2, 2), (1, 1)) == [(2, 2), (2, 1), (1, 1)]
    # A start rounded into a wall leaves through its best free neighbour.
    assert shortest_path(spec, (0, 1), (2, 2)) == [(0, 1), (1, 1), (1, 2), (2, 2)]


@pytest.mark.parametrize("name", list(MAZES))
def test_shortest_paths_are_connected_and_minimal(name):
    spec = MAZES[name]
    dist = bfs_distances(spec, spec.goal_cell)
    for cell in free_cells(spec):
        path = shortest_path(spec, cell, spec.goal_cell)
        assert len(path) - 1 == dist[cell]
        steps = np.abs(np.diff(np.array(path), axis=0)).sum(axis=1)
        assert (steps == 1).all()
        assert not any(spec.walls[c] for c in path)
    # D4RL's q-iteration runs 50 sweeps: every path must be shorter for BFS to equal it.
    assert dist.max() < 50


def test_unreachable_and_wall_goal_raise():
    spec = MAZES["umaze"]
    with pytest.raises(ValueError, match="not a free cell"):
        shortest_path(spec, (1, 1), (2, 1))
    closed = MazeSpec("two", "two-v0", ("#####", "#O#G#", "#####"), (1, 3), 10, 0.0, 1.0)
    with pytest.raises(ValueError, match="unreachable"):
        shortest_path(closed, (1, 1), (1, 3))
