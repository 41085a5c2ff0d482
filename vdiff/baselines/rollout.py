"""Many Maze2D simulations stepped together, exactly as ``Maze2DEnv.sim_step`` steps one.

MuJoCo's ``mujoco.batch.Batch`` keeps each simulation as an mjSTATE_INTEGRATION row (the
state ``Maze2DEnv.get_sim_state`` returns, warm start included) and steps them in C,
bit-identical to a loop of ``mj_step`` over one MjData each. What it cannot do is
PointMaze's velocity clip to +-5 *before* every step, which lives in Python (measured:
a plain ``mujoco.rollout`` drifts from ``env.step`` for that reason). So this steps one
substep at a time and clips the rows' velocities in numpy in between: ~155k steps/s on
one thread, physics-bound, against ~35k for ``sim_step`` in a Python loop.
"""

from __future__ import annotations

import numpy as np
from mujoco.batch import Batch

from vdiff.envs.maze2d import MAX_VELOCITY, Maze2DEnv


class BatchRollout:
    """Roll out ``[S, L, 2]`` action sequences (D4RL's frame) from ``[S, nstate]`` sim states.

    The simulations run on a copy of ``env``'s model; one object serves every env of the
    same maze. ``nsim`` grows on demand (a new MuJoCo batch is made when S changes).
    """

    def __init__(self, env: Maze2DEnv, num_threads: int = 1) -> None:
        self.model = env.model
        self.frame = env.frame
        self.num_threads = num_threads
        self.state_size = env.get_sim_state().shape[0]
        self._batch: Batch | None = None

    def _ensure(self, nsim: int) -> Batch:
        if self._batch is None or self._batch.nsim != nsim:
            self._batch = Batch(self.model, nsim=nsim, nthread=self.num_threads)
        return self._batch

    def rollout(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """states [S, nstate] (``get_sim_state``), actions [S, L, 2] -> obs [S, L, 4].

        ``obs[:, t]`` is the ``[x, y, vx, vy]`` that ``env.sim_step(actions[:, t])`` returns
        after t + 1 steps from the state (D4RL's frame). Actions are clipped to [-1, 1].
        """
        states = np.asarray(states, dtype=np.float64)
        actions = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
        if states.ndim != 2 or states.shape[1] != self.state_size:
            raise ValueError(f"states must have shape [S, {self.state_size}], got {states.shape}")
        if actions.ndim != 3 or actions.shape[0] != states.shape[0] or actions.shape[2] != 2:
            raise ValueError(f"actions must have shape [{states.shape[0]}, L, 2], got {actions.shape}")
        n, horizon = actions.shape[:2]
        batch = self._ensure(n)
        batch.state[:] = states
        qpos, qvel, ctrl = batch.bind("qpos"), batch.bind("qvel"), batch.bind("ctrl")
        sim_qpos = np.empty((n, horizon, 2))
        sim_qvel = np.empty((n, horizon, 2))
        for t in range(horizon):
            np.clip(qvel, -MAX_VELOCITY, MAX_VELOCITY, out=qvel)
            # D4RL's y (columns) is the sim's +x, D4RL's x (rows) the sim's -y (frame.py).
            ctrl[:, 0] = actions[:, t, 1]
            ctrl[:, 1] = -actions[:, t, 0]
            batch.step()
            sim_qpos[:, t] = qpos
            sim_qvel[:, t] = qvel
        xy = self.frame.pos_from_sim(sim_qpos)
        vel = self.frame.vec_from_sim(sim_qvel)
        return np.concatenate([xy, vel], axis=-1)
