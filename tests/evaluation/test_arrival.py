"""Arrival rows and steps: the plan's, the agent's, the expert's and the oracle's, on the same
evaluation episodes, and the figure that draws them."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from vdiff.evaluation.arrival import (
    Arrivals,
    arrival_table,
    controller_arrivals,
    first_within,
    plot_arrival,
    summary,
)


def test_first_within_is_the_first_rewarded_index() -> None:
    xy = np.zeros((3, 5, 2))
    xy[0, :, 0] = [3.0, 2.0, 0.5, 0.2, 0.0]  # 0.5 is rewarded (D4RL: distance <= 0.5)
    xy[1, :, 0] = 9.0  # never
    xy[2, :, 0] = [0.0, 5.0, 5.0, 5.0, 5.0]
    np.testing.assert_array_equal(first_within(xy, np.zeros((3, 2)), missing=5), [2, 5, 0])


def test_controllers_arrive_in_order_on_the_same_episodes() -> None:
    expert, oracle = controller_arrivals("umaze", episodes=12, seed=0)
    assert expert.shape == oracle.shape == (12,)
    # the full-speed oracle is never slower than the expert whose data it never saw; both arrive
    assert np.all(oracle <= expert) and np.all(expert < 300)
    assert np.corrcoef(oracle, expert)[0, 1] > 0.8  # both measure the trip's length


def test_arrival_table_and_figure_from_a_report() -> None:
    n, h, t = 4, 16, 300
    expert, oracle = controller_arrivals("umaze", episodes=n, seed=3)
    goals = np.tile([3.0, 1.0], (n, 1))
    plans = np.zeros((n, 1, h, 6))
    plans[:, 0, :, 2:4] = [1.0, 1.0]
    plans[:, 0, 10:, 2:4] = goals[:, None]  # every plan arrives on row 10
    paths = np.zeros((n, t + 1, 2))
    paths[:, 40:] = goals[:, None]  # every agent on step 40
    report = SimpleNamespace(plans=plans, paths=paths, goals=goals, meta={"maze": "umaze", "action_dim": 2})
    arr = arrival_table(report, seed=3)
    np.testing.assert_array_equal(arr.plan_row, 10)
    np.testing.assert_array_equal(arr.agent, 40)
    np.testing.assert_array_equal(arr.oracle, oracle)
    np.testing.assert_array_equal(arr.expert, expert)
    s = summary(arr)
    assert s["plan_minus_oracle_mean"] == pytest.approx(10 - oracle.mean())
    fig = plot_arrival(arr, title="t")
    assert len(fig.axes[0].collections) == 3  # expert, plan, agent
    with pytest.raises(ValueError, match="keep_paths"):
        arrival_table(SimpleNamespace(plans=None, paths=None), seed=0)


def test_summary_of_plans_that_all_arrive_on_one_row_has_no_correlation() -> None:
    arr = Arrivals(plan_row=np.full(5, 127), agent=np.arange(5), expert=np.arange(5), oracle=np.arange(5),
                   horizon=128, max_steps=300)
    assert np.isnan(summary(arr)["corr_oracle_plan"])
