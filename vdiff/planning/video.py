"""Episodes as animated GIFs: MuJoCo's offscreen renderer, or the maze drawn by matplotlib.

A recorded episode (`EvalResult.paths`, positions [T + 1, 2]) is replayed: MuJoCo frames
set the particle's position in a rendering `Maze2DEnv` (needs an OpenGL context, e.g.
MUJOCO_GL=egl; about 25 ms a frame here) and draw the simulator's own picture; matplotlib
frames draw the maze, the trail so far and the plan being followed. GIFs are written with
Pillow (a dependency of matplotlib), so no video package is needed. Not imported by
`vdiff.planning`: it pulls in MuJoCo's renderer and matplotlib.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from vdiff.atomic import atomic_path

Frames = list[np.ndarray]  # [height, width, 3] uint8 each


def write_gif(frames: Frames, out: str | Path, fps: int = 20) -> Path:
    """Write frames as a looping GIF at `fps` frames per second."""
    from PIL import Image

    if not frames:
        raise ValueError("no frames to write")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    with atomic_path(out) as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], loop=0,
                       duration=max(1, round(1000 / fps)))
    return out


def mujoco_frames(maze: str, path: np.ndarray, goal: np.ndarray, stride: int = 4,
                  size: int = 320, plans: np.ndarray | None = None) -> Frames:
    """The simulator's picture of positions path [T + 1, 2] (every `stride`-th step)."""
    import mujoco

    from vdiff.envs.maze2d import Maze2DEnv

    env = Maze2DEnv(maze, render_mode="rgb_array", width=size, height=size)
    try:
        env.reset(options={"start": tuple(path[0, :2]), "goal": tuple(goal)})
        frames = []
        for xy in path[::stride, :2]:
            env.data.qpos[:] = env.frame.pos_to_sim(xy)
            env.data.qvel[:] = 0.0
            mujoco.mj_forward(env.model, env.data)
            frames.append(np.asarray(env.render()).copy())
        return frames
    finally:
        env.close()


def matplotlib_frames(maze: str, path: np.ndarray, goal: np.ndarray, stride: int = 4,
                      size: int = 320, plans: np.ndarray | None = None,
                      plan_steps: np.ndarray | None = None) -> Frames:
    """The maze, the trail so far and the followed plan (plans [P, H, >= 2] made at
    episode steps plan_steps [P]) of positions path [T + 1, 2], every `stride`-th step."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from vdiff.planning.plotting import draw_maze

    fig = Figure(figsize=(size / 100, size / 100), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0, 0, 1, 1))
    draw_maze(ax, maze)
    ax.scatter([goal[1]], [goal[0]], marker="*", color="tab:red", s=120, zorder=4)
    trail, = ax.plot([], [], color="black", lw=1.2, zorder=3)
    plan_line, = ax.plot([], [], color="tab:green", lw=1.0, alpha=0.8, zorder=2)
    agent = ax.scatter([path[0, 1]], [path[0, 0]], color="tab:blue", s=60, zorder=5)
    frames = []
    for t in range(0, len(path), stride):
        trail.set_data(path[: t + 1, 1], path[: t + 1, 0])
        agent.set_offsets([[path[t, 1], path[t, 0]]])
        if plans is not None and plan_steps is not None:
            # the latest plan made by step t (NaN rows: the episode did not replan then)
            made = np.flatnonzero((np.asarray(plan_steps) <= t) & np.isfinite(plans[:, 0, 0]))
            if len(made):
                current = plans[made[-1]]
                plan_line.set_data(current[:, 1], current[:, 0])
        fig.canvas.draw()
        frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    return frames


RENDERERS: dict[str, Callable[..., Frames]] = {
    "mujoco": mujoco_frames,
    "matplotlib": matplotlib_frames,
}


def render_episodes(maze: str, paths: np.ndarray, goals: np.ndarray, out: str | Path,
                    episodes: int = 1, backend: str = "auto", stride: int = 4, fps: int = 25,
                    size: int = 320, plans: np.ndarray | None = None,
                    plan_steps: np.ndarray | None = None) -> tuple[Path, str]:
    """A GIF of the first `episodes` episodes one after another -> (path, backend used).

    paths [E, T + 1, 2], goals [E, 2]; plans [E, P, H, >= 2] with plan_steps [P] (the
    episode step of each plan) are drawn by the matplotlib backend. "auto" tries MuJoCo's
    renderer and falls back to matplotlib when no OpenGL context can be made.
    """
    order = ["mujoco", "matplotlib"] if backend == "auto" else [backend]
    if any(name not in RENDERERS for name in order):
        raise ValueError(f"unknown video backend {backend!r}; choose auto or one of {sorted(RENDERERS)}")
    last_error: Exception | None = None
    for name in order:
        try:
            frames: Frames = []
            for e in range(min(episodes, len(paths))):
                kw = {} if plans is None or name != "matplotlib" else {
                    "plans": plans[e], "plan_steps": plan_steps}
                frames += RENDERERS[name](maze, paths[e], goals[e], stride=stride, size=size, **kw)
            return write_gif(frames, out, fps=fps), name
        except Exception as err:  # no OpenGL context (MuJoCo): fall back to matplotlib
            if backend != "auto" or name == order[-1]:
                raise
            last_error = err
    raise RuntimeError(f"no video backend worked: {last_error}")  # pragma: no cover
