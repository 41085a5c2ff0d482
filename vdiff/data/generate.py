"""Generate a Maze2D dataset with D4RL's procedure (``scripts/generation/
generate_maze2d_datasets.py`` with ``--noisy``), reimplemented on ``vdiff.envs``.

The procedure, as D4RL runs it:

- one continuous stream: the env is reset once (a random free cell plus U(+-0.1) jitter,
  velocity N(0, 0.1^2)) and never again;
- the waypoint expert (one controller for the whole stream) steers to a random goal (a free
  cell plus U(+-0.1) jitter); action = expert action + N(0, 0.5^2), clipped to [-1, 1];
- a step is *done* when the expert reports the goal reached, or when ``max_episode_steps``
  (300 / 600 / 800) steps have passed since the last goal change; a new goal is drawn after
  a done step. D4RL's script wrote these flags as ``terminals``; the hosted
  ``maze2d-*-v1`` files carry them as ``timeouts`` (terminals all False: the task has no
  terminal states) and we write them the same way;
- ``rewards`` are D4RL's relabelled sparse reward against the maze's *fixed* evaluation
  goal: ``||xy_t - goal|| <= 0.5`` on the recorded observation (the hosted files' convention,
  off by one step from the env's reward);
- ``infos/goal`` is the goal being pursued, ``infos/qpos`` / ``infos/qvel`` the state at the
  recorded step (= the observation: in D4RL's frame the observation is qpos, qvel).

One deliberate difference: after a done step D4RL's script keeps the *previous* observation
(``s`` is only updated when not done), so each goal change repeats one stale observation
(and the expert acts on it) while the simulator has moved on. We record the true state
every step, so every row's successor is its physical next state.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from vdiff.data.hdf5 import remove_stale_partials, write_dataset
from vdiff.data.paths import default_dataset_path, default_steps

log = logging.getLogger("vdiff.data")

ACTION_NOISE_STD = 0.5
REWARD_RADIUS = 0.5
_PROGRESS_EVERY = 10_000


def _rngs(seed: int) -> tuple[int, np.random.Generator, np.random.Generator, np.random.Generator]:
    """Independent streams for the env reset, the action noise, the goals and the expert's
    waypoint jitter, all from one seed (so a change in one does not shift the others)."""
    env_seq, noise_seq, goal_seq, expert_seq = np.random.SeedSequence(seed).spawn(4)
    env_seed = int(env_seq.generate_state(1)[0])
    return env_seed, np.random.default_rng(noise_seq), np.random.default_rng(goal_seq), np.random.default_rng(expert_seq)


def rollout_stream(maze: str, steps: int, seed: int = 0, progress: bool = False) -> dict[str, np.ndarray]:
    """Run D4RL's generation procedure for ``steps`` steps; returns float64 / bool arrays
    ``observations [N, 4]``, ``actions [N, 2]``, ``goals [N, 2]``, ``timeouts [N]`` (done:
    goal reached or replaced) and ``reached [N]`` (the expert reported the goal reached)."""
    from vdiff.envs.expert import WaypointController
    from vdiff.envs.maps import free_cells, get_maze
    from vdiff.envs.maze2d import RESET_JITTER, Maze2DEnv

    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    spec = get_maze(maze)
    env_seed, noise_rng, goal_rng, expert_rng = _rngs(seed)
    cells = np.array(free_cells(spec), dtype=np.float64)

    def draw_goal() -> np.ndarray:
        return cells[goal_rng.integers(len(cells))] + goal_rng.uniform(-RESET_JITTER, RESET_JITTER, size=2)

    env = Maze2DEnv(spec.name)
    controller = WaypointController(spec, rng=expert_rng)
    noise = noise_rng.standard_normal((steps, 2)) * ACTION_NOISE_STD
    observations = np.empty((steps, 4))
    actions = np.empty((steps, 2))
    goals = np.empty((steps, 2))
    timeouts = np.zeros(steps, dtype=bool)
    reached = np.zeros(steps, dtype=bool)

    goal = draw_goal()
    obs, _ = env.reset(seed=env_seed, options={"goal": goal})
    since_goal = 0
    bar = tqdm(total=steps, desc=f"generating {spec.env_id}", unit="step", unit_scale=True,
               disable=not progress, smoothing=0.1)
    max_steps = spec.max_episode_steps
    for chunk in range(0, steps, _PROGRESS_EVERY):
        # Plain Python floats per step: numpy calls on 2-vectors cost more than the physics.
        chunk_noise = noise[chunk:chunk + _PROGRESS_EVERY].tolist()
        for t, (n0, n1) in enumerate(chunk_noise, start=chunk):
            act, solved = controller.get_action(obs[:2], obs[2:], goal)
            act = (min(max(act[0] + n0, -1.0), 1.0), min(max(act[1] + n1, -1.0), 1.0))
            # D4RL: a goal that is not reached within max_episode_steps is replaced too.
            done = solved or since_goal >= max_steps
            observations[t], actions[t], goals[t] = obs, act, goal
            timeouts[t], reached[t] = done, solved
            obs = env.sim_step(act)
            since_goal += 1
            if done:
                goal = draw_goal()
                since_goal = 0
        bar.update(len(chunk_noise))
    bar.close()
    env.close()
    return {"observations": observations, "actions": actions, "goals": goals, "timeouts": timeouts,
            "reached": reached}


def stream_to_layout(stream: dict[str, np.ndarray], goal_xy: tuple[float, float]) -> dict[str, np.ndarray]:
    """Our stream -> D4RL's HDF5 layout (float32 / bool, ``infos/*`` keys, relabelled
    sparse rewards against the fixed evaluation goal ``goal_xy``)."""
    obs = stream["observations"].astype(np.float32)
    n = obs.shape[0]
    dist = np.linalg.norm(obs[:, :2].astype(np.float64) - np.asarray(goal_xy), axis=-1)
    return {
        "observations": obs,
        "actions": stream["actions"].astype(np.float32),
        "rewards": (dist <= REWARD_RADIUS).astype(np.float32),
        "terminals": np.zeros(n, dtype=bool),
        "timeouts": stream["timeouts"].astype(bool),
        "infos/goal": stream["goals"].astype(np.float32),
        "infos/qpos": np.ascontiguousarray(obs[:, :2]),
        "infos/qvel": np.ascontiguousarray(obs[:, 2:]),
    }


def generate_dataset(maze: str, steps: int | None = None, seed: int = 0, out: str | Path | None = None,
                     progress: bool = True) -> Path:
    """Generate ``maze`` ("umaze" or "maze2d-umaze-v1", ...) with D4RL's procedure and write
    it atomically in D4RL's HDF5 layout.

    Args:
        maze: maze name or env id.
        steps: stream length; None: D4RL's 1M / 2M / 4M.
        seed: the one seed of the run (same seed, same bytes).
        out: output file; None: ``default_dataset_path(maze)``.
        progress: show a tqdm progress bar.

    Returns the written path.
    """
    from vdiff.envs.maps import cell_center, get_maze

    spec = get_maze(maze)
    steps = default_steps(spec.name) if steps is None else int(steps)
    path = Path(out) if out is not None else default_dataset_path(spec.name, steps, seed)
    remove_stale_partials(path)  # a killed run's temporary file, before the long rollout
    goal_xy = cell_center(*spec.goal_cell)
    start = time.perf_counter()
    stream = rollout_stream(spec.name, steps, seed=seed, progress=progress)
    seconds = time.perf_counter() - start
    goals_reached = int(stream["reached"].sum())
    attrs = {
        "env_id": spec.env_id, "maze": spec.name, "seed": int(seed),
        "procedure": "D4RL generate_maze2d_datasets.py --noisy (vdiff reimplementation)",
        "action_noise_std": ACTION_NOISE_STD, "max_episode_steps": spec.max_episode_steps,
        "fixed_goal": np.asarray(goal_xy, dtype=np.float64), "frame": "d4rl_qpos",
        "goal_changes": int(stream["timeouts"].sum()), "goals_reached": goals_reached,
    }
    written = write_dataset(path, stream_to_layout(stream, goal_xy), attrs)
    log.info("wrote %s: %d steps in %.1f s (%.0f steps/s), goal reached %d times",
             written, steps, seconds, steps / max(seconds, 1e-9), goals_reached)
    return written
