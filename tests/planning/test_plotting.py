"""Plots: walls where the layout has them, in qpos coordinates; figures render to PNG."""

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from vdiff.envs.maps import get_maze
from vdiff.planning.plotting import draw_maze, plot_plans


def test_walls_in_qpos_frame():
    spec = get_maze("umaze")
    ax = Figure().subplots()
    draw_maze(ax, spec)
    rects = [p for p in ax.patches if isinstance(p, Rectangle)]
    walls = rects[1:]  # the first is the floor
    assert len(walls) == int(spec.walls.sum())
    # cell (i, j) spans x in [i - 0.7, i + 0.3] (drawn downwards) and y in [j - 0.7, j + 0.3]
    corners = {(round(r.get_y(), 6), round(r.get_x(), 6)) for r in walls}
    expected = {(i - 0.7, j - 0.7) for i, j in zip(*np.nonzero(spec.walls), strict=True)}
    assert corners == {(round(x, 6), round(y, 6)) for x, y in expected}
    assert ax.get_ylim()[0] > ax.get_ylim()[1]  # row 0 at the top


def test_plot_plans_and_rollouts(tmp_path):
    spec = get_maze("medium")
    plans = np.zeros((3, 2, 16, 4))
    plans[..., 0] = np.linspace(1, 6, 16)
    plans[..., 1] = 1.0
    rollouts = np.stack([np.linspace([1, 1], [6, 6], 20)] * 3)
    goals = np.array([[6.0, 6.0]] * 3)
    fig = plot_plans(spec, plans, rollouts, goals, ncols=2, title="plans")
    assert isinstance(fig, Figure)
    assert len(fig.axes) == 4 and not fig.axes[3].axison  # 3 panels in a 2 x 2 grid
    line = fig.axes[0].lines[0]
    np.testing.assert_allclose(line.get_xdata(), plans[0, 0, :, 1])  # y across
    np.testing.assert_allclose(line.get_ydata(), plans[0, 0, :, 0])  # x down
    out = tmp_path / "plans.png"
    fig.savefig(out)
    assert out.stat().st_size > 1000
    # rollouts alone, [N, H, S] plans, and a panel cap
    assert len(plot_plans("umaze", rollouts=rollouts[:1]).axes) == 1
    assert len(plot_plans("umaze", plans=plans[:, 0], max_panels=2).axes) == 2
