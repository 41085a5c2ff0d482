"""Plans and rollouts drawn on the maze, in D4RL's qpos coordinates.

D4RL's frame has x = layout row and y = layout column, so the picture is drawn with y
across and x down (row 0 at the top): it reads like the layout strings in
`vdiff.envs.maps`. Wall cell (i, j) is the square `maps.cell_bounds(i, j)`
([i - 0.7, i + 0.3] x [j - 0.7, j + 0.3]); resets and goals sit at (i, j).

Figures are built with `matplotlib.figure.Figure` (no pyplot, no global state, any
backend): the trainer hands them to TensorBoard's `add_figure`, the CLI calls `savefig`.
"""

import math

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from vdiff.envs.maps import MazeSpec, cell_bounds, get_maze

WALL_COLOR = "#3b3b3b"
FLOOR_COLOR = "#f4f1ea"


def draw_maze(ax, spec: MazeSpec | str) -> None:
    """Walls and floor of `spec` on `ax`, axes set to the maze's extent (y across, x down)."""
    spec = get_maze(spec) if isinstance(spec, str) else spec
    rows, cols = spec.shape
    (x_lo, _), (y_lo, _) = cell_bounds(0, 0)
    (_, x_hi), (_, y_hi) = cell_bounds(rows - 1, cols - 1)
    ax.add_patch(Rectangle((y_lo, x_lo), y_hi - y_lo, x_hi - x_lo, color=FLOOR_COLOR, zorder=0))
    for i, j in zip(*np.nonzero(spec.walls), strict=True):
        (xl, xh), (yl, yh) = cell_bounds(int(i), int(j))
        ax.add_patch(Rectangle((yl, xl), yh - yl, xh - xl, color=WALL_COLOR, lw=0, zorder=1))
    ax.set_xlim(y_lo, y_hi)
    ax.set_ylim(x_hi, x_lo)  # inverted: row 0 at the top
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def draw_path(
    ax, xy, color=None, cmap: str | None = "viridis", label=None, size: float = 6
) -> None:
    """One path xy [T, 2] (qpos x, y) on `ax`: a line, plus points coloured by time."""
    xy = np.asarray(xy, dtype=np.float64)
    line_color = color if color is not None else "0.4"
    ax.plot(xy[:, 1], xy[:, 0], color=line_color, lw=1.0, alpha=0.8, zorder=2, label=label)
    if cmap is not None:
        ax.scatter(xy[:, 1], xy[:, 0], c=np.arange(len(xy)), cmap=cmap, s=size, zorder=3, lw=0)


def plot_plans(
    spec: MazeSpec | str,
    plans=None,
    rollouts=None,
    goals=None,
    max_panels: int = 8,
    ncols: int = 4,
    panel_size: float = 2.4,
    title: str | None = None,
) -> Figure:
    """A grid of panels, one per episode, each with the maze, the plan and the rollout.

    plans: [N, H, >= 2] planned positions (qpos x, y first; pass `plans[..., action_dim:]`
        for full `[action, state]` rows), drawn coloured by time; [N, k, H, >= 2] draws
        all k candidates of an episode in its panel.
    rollouts: [N, T, >= 2] visited positions (e.g. `EvalResult.paths`), drawn in black.
    goals: [N, 2] goal positions (a star). The start (a dot) is the first plan row, or the
        first rollout row when there is no plan. Only the first `max_panels` episodes.
    """
    spec = get_maze(spec) if isinstance(spec, str) else spec
    plans = None if plans is None else np.asarray(plans, dtype=np.float64)
    rollouts = None if rollouts is None else np.asarray(rollouts, dtype=np.float64)
    goals = None if goals is None else np.asarray(goals, dtype=np.float64)
    if plans is not None and plans.ndim == 3:
        plans = plans[:, None]  # [N, 1, H, S]
    if plans is not None and (plans.ndim != 4 or plans.shape[-1] < 2):
        raise ValueError(f"plans must be [N, H, >=2] or [N, k, H, >=2], got {plans.shape}")
    if rollouts is not None and (rollouts.ndim != 3 or rollouts.shape[-1] < 2):
        raise ValueError(f"rollouts must be [N, T, >=2], got {rollouts.shape}")
    counts = [len(a) for a in (plans, rollouts, goals) if a is not None]
    if not counts:
        raise ValueError("plot_plans needs plans, rollouts or goals")
    n = min(min(counts), max_panels)
    ncols = max(1, min(ncols, n))
    nrows = math.ceil(n / ncols)
    rows, cols = spec.shape
    aspect = rows / cols
    fig = Figure(figsize=(panel_size * ncols, panel_size * aspect * nrows + (0.4 if title else 0)))
    axes = fig.subplots(nrows, ncols, squeeze=False)
    for e, ax in enumerate(axes.flat):
        if e >= n:
            ax.axis("off")
            continue
        draw_maze(ax, spec)
        start = None
        if plans is not None:
            for cand in plans[e]:
                draw_path(ax, cand[:, :2])
            start = plans[e, 0, 0, :2]
        if rollouts is not None:
            draw_path(ax, rollouts[e, :, :2], color="black", cmap=None)
            start = rollouts[e, 0, :2] if start is None else start
        if start is not None:
            ax.scatter([start[1]], [start[0]], color="tab:blue", s=30, zorder=4, edgecolor="white")
        if goals is not None:
            g = goals[e]
            ax.scatter(
                [g[1]],
                [g[0]],
                marker="*",
                color="tab:red",
                s=90,
                zorder=4,
                edgecolor="white",
                lw=0.5,
            )
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig
