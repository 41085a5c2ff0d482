"""Exact conversion between D4RL's frame and gymnasium-robotics' PointMaze frame."""

from pathlib import Path

import gymnasium_robotics
import mujoco
import numpy as np
import pytest
from gymnasium_robotics.envs.maze.maze_v4 import Maze

from vdiff.envs.frame import MazeFrame
from vdiff.envs.maps import MAZES, free_cells, wall_center
from vdiff.envs.maze2d import Maze2DEnv

POINT_XML = Path(gymnasium_robotics.__file__).parent / "envs/assets/point/point.xml"


@pytest.mark.parametrize("name", list(MAZES))
def test_round_trips(name):
    frame = MazeFrame.for_spec(MAZES[name])
    xy = np.random.default_rng(0).uniform(-2, 12, size=(50, 2))
    np.testing.assert_allclose(frame.pos_from_sim(frame.pos_to_sim(xy)), xy, atol=1e-12)
    np.testing.assert_array_equal(frame.vec_from_sim(frame.vec_to_sim(xy)), xy)
    # a rotation: lengths and per-axis magnitudes are kept
    v = frame.vec_to_sim(xy)
    np.testing.assert_array_equal(np.sort(np.abs(v), axis=1), np.sort(np.abs(xy), axis=1))


@pytest.mark.parametrize("name", list(MAZES))
def test_wall_squares_match_gymnasium_robotics_cells(name):
    spec = MAZES[name]
    frame = MazeFrame.for_spec(spec)
    layout = [[1 if c == "#" else 0 for c in row] for row in spec.layout]
    maze, xml_path = Maze.make_maze(str(POINT_XML), layout, 1.0, 0.4)
    Path(xml_path).unlink()
    for i in range(spec.shape[0]):
        for j in range(spec.shape[1]):
            sim = maze.cell_rowcol_to_xy(np.array([i, j]))
            np.testing.assert_allclose(frame.pos_to_sim(wall_center(i, j)), sim, atol=1e-12)
            # and the D4RL nominal centre (i, j) sits 0.2 off it on both axes
            off = frame.pos_to_sim(np.array([i, j], float)) - sim
            np.testing.assert_allclose(np.abs(off), [0.2, 0.2], atol=1e-12)


def _wall_contacts(env: Maze2DEnv, xy) -> int:
    env.reset(options={"start": xy})
    ground = env.model.geom("ground").id
    return sum(1 for c in env.data.contact[: env.data.ncon] if ground not in (c.geom1, c.geom2))


def test_particle_collides_exactly_at_the_wall_squares():
    env = Maze2DEnv("umaze")
    # Inside a wall square's centre: contact. At every free cell's nominal centre: none.
    assert _wall_contacts(env, wall_center(2, 1)) > 0
    for cell in free_cells(env.spec_maze):
        assert _wall_contacts(env, np.array(cell, float)) == 0
    # Cell (1, 1)'s square ends at x = 1.3 (wall (2, 1) below): the sphere (radius 0.1)
    # touches it with its centre at x = 1.2, and MuJoCo's contact margin is 0.002.
    assert _wall_contacts(env, (1.195, 1.0)) == 0
    assert _wall_contacts(env, (1.205, 1.0)) > 0
    # ... and at y = 0.3 - 0.7 = 0.3 the left wall (1, 0): touching at y = 0.4.
    assert _wall_contacts(env, (1.0, 0.405)) == 0
    assert _wall_contacts(env, (1.0, 0.395)) > 0


def test_mujoco_point_mass_physics():
    env = Maze2DEnv("large")
    m = env.model
    assert m.opt.timestep == 0.01
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    np.testing.assert_array_equal(m.dof_damping, [1.0, 1.0])
    np.testing.assert_array_equal(m.actuator_gear[:, 0], [100.0, 100.0])
    np.testing.assert_array_equal(m.actuator_ctrlrange, [[-1.0, 1.0], [-1.0, 1.0]])
    assert m.body("particle").mass[0] == pytest.approx(4 / 3 * np.pi * 0.1**3 * 1000)
