"""One MPPI decision drawn on the maze: the K candidates, shaded by weight, and the plan
that is followed (`vdiff plan`). matplotlib only; not imported by `vdiff.planning`."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from vdiff.envs.maps import MazeSpec, get_maze
from vdiff.planning.plotting import draw_maze, draw_path


def plot_decision(spec: MazeSpec | str, candidates, plan, weights, goal, scores=None,
                  title: str | None = None, size: float = 4.0) -> Figure:
    """candidates [K, H, >= 2] and the followed plan [H, >= 2] (qpos x, y first), weights
    [K] (line opacity), goal (2,); scores [K] label the legend when given."""
    spec = get_maze(spec) if isinstance(spec, str) else spec
    candidates = np.asarray(candidates, dtype=np.float64)
    weights = np.asarray(weights, dtype=np.float64)
    rows, cols = spec.shape
    fig = Figure(figsize=(size * cols / max(rows, cols) + 1.6, size * rows / max(rows, cols)))
    ax = fig.subplots()
    draw_maze(ax, spec)
    for j, cand in enumerate(candidates):
        alpha = 0.15 + 0.85 * weights[j] / max(weights.max(), 1e-12)
        label = None if scores is None else f"#{j}: score {scores[j]:.1f}, w {weights[j]:.2f}"
        ax.plot(cand[:, 1], cand[:, 0], color="tab:gray", lw=1.0, alpha=alpha, zorder=2,
                label=label)
    draw_path(ax, np.asarray(plan)[:, :2], color="tab:red", label="followed plan")
    start = candidates[0, 0]
    ax.scatter([start[1]], [start[0]], color="tab:blue", s=40, zorder=4, edgecolor="white")
    ax.scatter([goal[1]], [goal[0]], marker="*", color="tab:red", s=120, zorder=4,
               edgecolor="white", lw=0.5)
    if scores is not None and len(candidates) <= 16:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=6, frameon=False)
    if title:
        ax.set_title(title, fontsize=8)
    fig.tight_layout()
    return fig
