"""D4RL's maze2d-*-v1 on gymnasium-robotics' PointMaze MuJoCo model.

The MuJoCo model is gymnasium-robotics' PointMaze (its point-mass XML and its
`Maze.make_maze` wall builder); the task and the frame are D4RL's `MazeEnv`:

- observation `[x, y, vx, vy]` in D4RL's qpos frame (x = row, y = column; see `maps`),
  action `[ax, ay]` in [-1, 1]^2 in the same frame (converted exactly by `frame`);
- each step clips the action to [-1, 1], clips the velocity to +-5 *before* the physics
  step (so observed velocities reach ~5.24), then takes one MuJoCo step (timestep 0.01,
  Euler, damping 1, gear 100: the same in both XMLs);
- sparse reward 1.0 when `||xy - goal|| <= 0.5` (D4RL's threshold, not PointMaze's 0.45),
  computed on the observation after the step; never terminates (the time limit truncates);
- reset: a uniformly drawn free cell (goal cell included, as D4RL's
  `empty_and_goal_locations`) plus U(-0.1, 0.1) jitter, velocity N(0, 0.1^2); the goal is
  D4RL's fixed goal cell (`task="single"`) or a free cell plus U(-0.1, 0.1) jitter
  (`task="multi"`, D4RL's `reset_target=True`).

Speed: the model is compiled without PointMaze's 800x800 skybox texture unless a render
mode is asked for (the texture alone takes ~85 ms of a ~87 ms compile), and `sim_step` is
the bare physics step (no reward, info or time limit) for data generators and rollouts.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import gymnasium
import mujoco
import numpy as np
from gymnasium import spaces
from mujoco.batch import Batch

from vdiff.config.choices import Task, names
from vdiff.envs.frame import MazeFrame
from vdiff.envs.maps import MAZES, MazeSpec, cell_center, free_cells, get_maze

TASKS = names(Task)
GOAL_RADIUS = 0.5  # D4RL's sparse-reward threshold
RESET_JITTER = 0.1  # D4RL: U(-0.1, 0.1) on the start cell (and on random goals)
RESET_VEL_STD = 0.1  # D4RL: initial velocity N(0, 0.1^2)
MAX_VELOCITY = 5.0  # D4RL and PointMaze clip qvel to +-5 before each step
WALL_HEIGHT = 0.4  # PointMaze's maze_height for the point maze
_SKYBOX = re.compile(r'<texture[^>]*name="skybox"[^>]*/>')


def point_maze_xml(spec: MazeSpec, render: bool = False) -> str:
    """PointMaze's MJCF for `spec`'s layout, built by gymnasium-robotics' `Maze.make_maze`.

    Without `render` the skybox texture is removed: it only affects images and dominates
    the compile time.
    """
    import gymnasium_robotics
    from gymnasium_robotics.envs.maze.maze_v4 import Maze

    agent_xml = Path(gymnasium_robotics.__file__).parent / "envs/assets/point/point.xml"
    maze_map = [[1 if c == "#" else 0 for c in row] for row in spec.layout]
    _, xml_path = Maze.make_maze(str(agent_xml), maze_map, 1.0, WALL_HEIGHT)
    try:
        xml = Path(xml_path).read_text()
    finally:
        # make_maze leaves its temporary file behind; it is not needed once read.
        Path(xml_path).unlink(missing_ok=True)
    return xml if render else _SKYBOX.sub("", xml)


class Maze2DEnv(gymnasium.Env):
    """D4RL's maze2d point-mass task in D4RL's frame (see the module docstring)."""

    metadata = {"render_modes": ["human", "rgb_array", "depth_array"], "render_fps": 100}

    def __init__(
        self,
        maze: str = "umaze",
        task: str = "single",
        render_mode: str | None = None,
        width: int = 480,
        height: int = 480,
    ) -> None:
        if task not in TASKS:
            raise ValueError(f"task must be one of {TASKS}, got {task!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}")
        self.spec_maze = get_maze(maze)
        self.task = task
        self.render_mode = render_mode
        self.frame = MazeFrame.for_spec(self.spec_maze)
        self.model = mujoco.MjModel.from_xml_string(
            point_maze_xml(self.spec_maze, render=render_mode is not None)
        )
        self.data = mujoco.MjData(self.model)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(4,), dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.goal = np.array(cell_center(*self.spec_maze.goal_cell), dtype=np.float64)
        self._free_cells = np.array(free_cells(self.spec_maze), dtype=np.float64)
        self._target_site = self.model.site("target").id
        self._state_kind = mujoco.mjtState.mjSTATE_INTEGRATION
        self._state_size = mujoco.mj_stateSize(self.model, self._state_kind)
        self._size = (width, height)
        self._renderer: Any = None

    # -- gymnasium API -------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode. `options` may fix `"start"` ((x, y) at rest, or (x, y, vx, vy))
        and `"goal"` ((x, y)); what is not given is drawn as D4RL does (start first)."""
        super().reset(seed=seed)
        options = options or {}
        start = options.get("start")
        qpos, qvel = self._draw_start() if start is None else _parse_start(start)
        goal = options.get("goal")
        if goal is not None:
            self.goal = _parse_xy(goal, "goal")
        elif self.task == "multi":
            self.goal = self._draw_cell()
        else:
            self.goal = np.array(cell_center(*self.spec_maze.goal_cell), dtype=np.float64)
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = self.frame.pos_to_sim(qpos)
        self.data.qvel[:] = self.frame.vec_to_sim(qvel)
        self.model.site_pos[self._target_site, :2] = self.frame.pos_to_sim(self.goal)
        mujoco.mj_forward(self.model, self.data)
        obs = self.observation()
        return obs, self._info(obs)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs = self.sim_step(action)
        info = self._info(obs)
        if self.render_mode == "human":
            self.render()
        return obs, float(info["success"]), False, False, info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            raise gymnasium.error.Error(
                "render() needs a render_mode (rgb_array, depth_array, human)"
            )
        if self._renderer is None:
            from gymnasium.envs.mujoco.mujoco_rendering import MujocoRenderer

            distance = 12.5 if self.spec_maze.shape[0] > 8 else 8.8  # PointMaze's camera
            width, height = self._size
            self._renderer = MujocoRenderer(
                self.model, self.data, {"distance": distance}, width=width, height=height
            )
        return self._renderer.render(self.render_mode)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- fast paths ----------------------------------------------------------------------
    def sim_step(self, action: np.ndarray) -> np.ndarray:
        """One D4RL physics step without reward, info, rendering or time limit.

        For data generators and simulated rollouts that call it hundreds of thousands of
        times: `step` is this plus the reward and the info dict. Returns the observation.
        """
        ax = min(max(float(action[0]), -1.0), 1.0)
        ay = min(max(float(action[1]), -1.0), 1.0)
        qvel = self.data.qvel
        np.clip(qvel, -MAX_VELOCITY, MAX_VELOCITY, out=qvel)
        ctrl = self.data.ctrl
        ctrl[0] = ay  # D4RL y (columns) is the sim's +x
        ctrl[1] = -ax  # D4RL x (rows) is the sim's -y
        mujoco.mj_step(self.model, self.data)
        return self.observation()

    def sim_batch(self, num_threads: int = 1) -> SimBatch:
        """S simulations of this maze stepped together (``SimBatch``): what a planner that
        looks ahead in the simulator uses instead of S scratch envs."""
        return SimBatch(self, num_threads=num_threads)

    def observation(self) -> np.ndarray:
        """The current `[x, y, vx, vy]` in D4RL's frame."""
        q, v = self.data.qpos, self.data.qvel
        f = self.frame
        return np.array([f.shift_y - q[1], q[0] - f.shift_x, -v[1], v[0]])

    def get_sim_state(self) -> np.ndarray:
        """The full MuJoCo integration state (mj_getState), to restore with `set_sim_state`.

        The goal and the time-limit counter are not part of it: a planner that peeks should
        step `env.unwrapped` (or `sim_step`) and restore this state afterwards.
        """
        state = np.empty(self._state_size)
        mujoco.mj_getState(self.model, self.data, state, self._state_kind)
        return state

    def set_sim_state(self, state: np.ndarray) -> None:
        """Restore a state from `get_sim_state` (later steps then repeat bit for bit)."""
        state = np.asarray(state, dtype=np.float64)
        if state.shape != (self._state_size,):
            raise ValueError(f"sim state must have shape ({self._state_size},), got {state.shape}")
        mujoco.mj_setState(self.model, self.data, state, self._state_kind)
        mujoco.mj_forward(self.model, self.data)

    # -- helpers -------------------------------------------------------------------------
    def _draw_cell(self) -> np.ndarray:
        """A uniformly drawn free cell's nominal centre plus D4RL's U(-0.1, 0.1) jitter."""
        cell = self._free_cells[self.np_random.integers(len(self._free_cells))]
        return cell + self.np_random.uniform(-RESET_JITTER, RESET_JITTER, size=2)

    def _draw_start(self) -> tuple[np.ndarray, np.ndarray]:
        qpos = self._draw_cell()
        return qpos, self.np_random.normal(0.0, RESET_VEL_STD, size=2)

    def _info(self, obs: np.ndarray) -> dict[str, Any]:
        dist = float(np.hypot(obs[0] - self.goal[0], obs[1] - self.goal[1]))
        return {"goal": self.goal.copy(), "success": dist <= GOAL_RADIUS}


def _parse_xy(value: Any, name: str) -> np.ndarray:
    xy = np.asarray(value, dtype=np.float64).reshape(-1)
    if xy.shape != (2,) or not np.all(np.isfinite(xy)):
        raise ValueError(f"{name} must be two finite numbers (x, y), got {value!r}")
    return xy


def _parse_start(value: Any) -> tuple[np.ndarray, np.ndarray]:
    s = np.asarray(value, dtype=np.float64).reshape(-1)
    if s.shape not in ((2,), (4,)) or not np.all(np.isfinite(s)):
        raise ValueError(f"start must be (x, y) or (x, y, vx, vy), got {value!r}")
    return s[:2].copy(), (s[2:].copy() if s.size == 4 else np.zeros(2))


def register_envs() -> None:
    """Register `vdiff/maze2d-{umaze,medium,large}-v1` with gymnasium (idempotent)."""
    for spec in MAZES.values():
        if spec.gym_id not in gymnasium.registry:
            gymnasium.register(
                id=spec.gym_id,
                entry_point="vdiff.envs.maze2d:Maze2DEnv",
                max_episode_steps=spec.max_episode_steps,
                kwargs={"maze": spec.name},
            )


def make_env(maze: str, task: str = "single", **kwargs: Any) -> gymnasium.Env:
    """`gymnasium.make` of the registered maze (TimeLimit at D4RL's episode length)."""
    register_envs()
    return gymnasium.make(get_maze(maze).gym_id, task=task, **kwargs)


class SimBatch:
    """S simulations of ``env``'s maze, set from ``[S, nstate]`` sim states and stepped
    together, for planners that look ahead in the simulator (the MPPI baseline's open-loop
    sequences, the sim scorer's closed-loop tracking); ``S`` may change between uses.

    MuJoCo's ``mujoco.batch.Batch`` keeps each simulation as an mjSTATE_INTEGRATION row (the
    state ``get_sim_state`` returns, warm start included) and steps them in C, bit-identical
    to a loop of ``mj_step`` over one MjData each. What it cannot do is PointMaze's velocity
    clip to +-5 *before* every step, which lives in Python (a plain ``mujoco.rollout``
    drifts from ``env.step`` for that reason): so it steps one substep at a time and clips
    the rows' velocities in numpy in between, ~155k steps/s on one thread, physics-bound,
    against ~35k for ``sim_step`` in a Python loop. One object serves every env of the
    same maze (their models are equal)."""

    def __init__(self, env: Maze2DEnv, num_threads: int = 1) -> None:
        self.model = env.model
        self.frame = env.frame
        self.num_threads = num_threads
        self.state_size = env.get_sim_state().shape[0]
        self._batch: Batch | None = None

    def set_states(self, states: np.ndarray) -> np.ndarray:
        """Start the simulations from ``states`` [S, nstate] (``get_sim_state``); returns
        their observations [S, 4] (D4RL's frame)."""
        states = np.asarray(states, dtype=np.float64)
        if states.ndim != 2 or states.shape[1] != self.state_size:
            raise ValueError(f"states must have shape [S, {self.state_size}], got {states.shape}")
        if self._batch is None or self._batch.nsim != len(states):
            self._batch = Batch(self.model, nsim=len(states), nthread=self.num_threads)
            self._qpos, self._qvel = self._batch.bind("qpos"), self._batch.bind("qvel")
            self._ctrl = self._batch.bind("ctrl")
        self._batch.state[:] = states
        return self.observation()

    def step(self, actions: np.ndarray) -> np.ndarray:
        """One ``Maze2DEnv.sim_step`` of every simulation: actions [S, 2] (D4RL's frame,
        clipped to [-1, 1]) -> observations [S, 4]."""
        self._substep(actions)
        return self.observation()

    def _substep(self, actions: np.ndarray) -> None:
        if self._batch is None:
            raise RuntimeError("SimBatch.step before set_states")
        actions = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
        if actions.shape != (self._batch.nsim, 2):
            raise ValueError(f"actions must have shape [{self._batch.nsim}, 2], got {actions.shape}")
        np.clip(self._qvel, -MAX_VELOCITY, MAX_VELOCITY, out=self._qvel)
        # D4RL's y (columns) is the sim's +x, D4RL's x (rows) the sim's -y (frame.py).
        self._ctrl[:, 0] = actions[:, 1]
        self._ctrl[:, 1] = -actions[:, 0]
        self._batch.step()

    def observation(self) -> np.ndarray:
        """The simulations' ``[x, y, vx, vy]`` [S, 4] in D4RL's frame."""
        xy = self.frame.pos_from_sim(self._qpos)
        vel = self.frame.vec_from_sim(self._qvel)
        return np.concatenate([xy, vel], axis=-1)

    def rollout(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """states [S, nstate], actions [S, L, 2] -> obs [S, L, 4]: ``obs[:, t]`` is what
        ``env.sim_step(actions[:, t])`` returns after t + 1 steps from the state."""
        actions = np.asarray(actions, dtype=np.float64)
        states = np.asarray(states, dtype=np.float64)
        if actions.ndim != 3 or actions.shape[0] != len(states) or actions.shape[2] != 2:
            raise ValueError(f"actions must have shape [{len(states)}, L, 2], got {actions.shape}")
        self.set_states(states)
        n, horizon = actions.shape[:2]
        sim_qpos = np.empty((n, horizon, 2))
        sim_qvel = np.empty((n, horizon, 2))
        for t in range(horizon):
            self._substep(actions[:, t])
            sim_qpos[:, t] = self._qpos
            sim_qvel[:, t] = self._qvel
        return np.concatenate([self.frame.pos_from_sim(sim_qpos),
                               self.frame.vec_from_sim(sim_qvel)], axis=-1)
