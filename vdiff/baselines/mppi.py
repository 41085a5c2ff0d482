"""MPPI on the true simulator: the privileged sampling-MPC baseline of Table I.

Model predictive path integral control (Williams et al., "Information theoretic MPC for
model-based reinforcement learning", 2017), with the real MuJoCo dynamics as its model.
Every control step, for each episode: perturb the mean action sequence U [L, 2] with N
Gaussian draws, roll the N sequences out from the episode's current simulator state,
weight them by softmax(R / lambda) of their returns, move U to the weighted mean, execute
U[0] and shift U by one step. All episodes' samples are rolled out in one MuJoCo batch.

The return is the task's own sparse reward (steps within 0.5 of the goal), as the
Diffuser paper's baseline; with it MPPI only finds the goal when some sample reaches it
within L steps, which is why it scores low from far starts. The dense return (minus the
distance to the goal) is an option, reported as its own row.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from vdiff.baselines.config import MPPIParams
from vdiff.envs.maze2d import GOAL_RADIUS, Maze2DEnv, SimBatch
from vdiff.envs.policies import reset_mask
from vdiff.planning.mppi import softmax_weights  # the planners' weights: one definition

ReturnFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


def sparse_return(obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """obs [M, N, L, >=2], goal [M, 2] -> [M, N]: steps within D4RL's 0.5 of the goal."""
    dist = np.linalg.norm(obs[..., :2] - goal[:, None, None, :], axis=-1)
    return (dist <= GOAL_RADIUS).sum(axis=-1).astype(np.float64)


def dense_return(obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """obs [M, N, L, >=2], goal [M, 2] -> [M, N]: minus the summed distance to the goal
    (straight line, so walls can trap it; hence a separate row, not the baseline)."""
    return -np.linalg.norm(obs[..., :2] - goal[:, None, None, :], axis=-1).sum(axis=-1)


RETURNS: dict[str, ReturnFn] = {"sparse": sparse_return, "dense": dense_return}


class MPPIPolicy:
    """The ``Policy`` protocol over the envs ``evaluate`` binds (``bind_envs``).

    Privileged: it reads and rolls out the true simulator state of each episode.
    """

    privileged = True

    def __init__(self, params: MPPIParams | None = None, seed: int = 0) -> None:
        self.params = params or MPPIParams()
        self.returns_fn = RETURNS[self.params.cost]
        self.rng = np.random.default_rng(seed)
        self.envs: list[Maze2DEnv] = []
        self._rollout: SimBatch | None = None
        self.mean = np.zeros((0, self.params.horizon, 2))  # [M, L, 2]
        self.goal = np.zeros((0, 2))

    def bind_envs(self, envs: Sequence[Maze2DEnv]) -> None:
        """The round's unwrapped envs, in the order of the observations."""
        self.envs = list(envs)
        if self.envs and (self._rollout is None or self._rollout.model is not self.envs[0].model):
            # Every env of a round is the same maze: one model serves all rollouts.
            self._rollout = self.envs[0].sim_batch(num_threads=self.params.num_threads)

    def reset(self, obs: np.ndarray, goal: np.ndarray, mask: np.ndarray | None = None) -> None:
        m = len(obs)
        chosen = reset_mask(m, mask)
        goal = np.asarray(goal, dtype=np.float64).reshape(m, 2)
        if self.mean.shape[0] != m:
            self.mean = np.zeros((m, self.params.horizon, 2))
            self.goal = goal.copy()
        self.mean[chosen] = 0.0
        self.goal[chosen] = goal[chosen]

    def act(self, obs: np.ndarray) -> np.ndarray:
        m = len(obs)
        if self._rollout is None or len(self.envs) != m:
            raise RuntimeError("MPPIPolicy needs the simulator: evaluate() hands it the envs "
                               f"through bind_envs ({len(self.envs)} bound, {m} observations)")
        p = self.params
        states = np.stack([env.get_sim_state() for env in self.envs])  # [M, nstate]
        states = np.repeat(states, p.samples, axis=0)  # [M * N, nstate], episode-major
        for _ in range(p.iterations):
            self.mean = self._update(states, m)
        action = self.mean[:, 0].copy()
        # Shift: the tail of the plan becomes the next step's initial guess, new last step 0.
        self.mean = np.concatenate([self.mean[:, 1:], np.zeros((m, 1, 2))], axis=1)
        return action

    def _update(self, states: np.ndarray, m: int) -> np.ndarray:
        """One MPPI update of the mean [M, L, 2] from rollouts of N perturbed sequences."""
        p = self.params
        eps = self.rng.normal(0.0, p.noise_std, size=(m, p.samples, p.horizon, 2))
        # Sample actions inside the action box, so the weighted mean stays inside it too.
        actions = np.clip(self.mean[:, None] + eps, -1.0, 1.0)  # [M, N, L, 2]
        obs = self._rollout.rollout(states, actions.reshape(m * p.samples, p.horizon, 2))
        returns = self.returns_fn(obs.reshape(m, p.samples, p.horizon, 4), self.goal)
        if p.control_cost > 0:
            # Williams et al.'s control term lambda * sum_t u_t^T Sigma^-1 eps_t, as a cost.
            control = (self.mean[:, None] * eps).sum(axis=(2, 3)) / p.noise_std**2
            returns = returns - p.control_cost * p.temperature * control
        w = softmax_weights(returns, p.temperature)  # [M, N]
        return np.einsum("mn,mnlk->mlk", w, actions)
