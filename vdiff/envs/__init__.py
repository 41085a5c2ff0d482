"""Maze2D environments in D4RL's frame, the maze maps, the waypoint expert and policies.

Importing the package registers `vdiff/maze2d-{umaze,medium,large}-v1` with gymnasium.
"""

from vdiff.envs.maps import MAZES, MazeSpec, get_maze
from vdiff.envs.maze2d import Maze2DEnv, make_env, register_envs

register_envs()

__all__ = ["MAZES", "Maze2DEnv", "MazeSpec", "get_maze", "make_env", "register_envs"]
