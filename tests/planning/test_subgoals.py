"""Subgoals along the learned map: the point `reach` along the shortest path round the walls
(measured by hand on a U-shaped map), the goal itself once within reach, plans conditioned
on it while the scorer still scores the goal, and the config's one-line refusals."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vdiff.config import ConfigError
from vdiff.config.planner import GoalsConfig, PlannerConfig, ScorerConfig
from vdiff.dynamics import save_dynamics
from vdiff.models.dynamics import DynamicsEnsemble
from vdiff.planning import MPPI, PlannerPolicy
from vdiff.planning.learned import GeodesicSubgoals
from vdiff.planning.replanning import build_replanning

from .test_replanning import H, RecordingPlanner


def u_map() -> DynamicsEnsemble:
    """A U of visited positions: arms x <= 1 and x >= 2 (0 <= y <= 3) joined at y <= 1; the
    dataset's RMS step 0.05 (tau 0.01 times an RMS velocity of 5)."""
    model = DynamicsEnsemble(4, 2, members=2, hidden=(8,))
    x, y = torch.meshgrid(torch.arange(0, 3, 0.01), torch.arange(0, 3, 0.01), indexing="ij")
    keep = (y <= 1) | (x <= 1) | (x >= 2)
    model.fit_support(torch.stack([x[keep], y[keep]], -1), cell=0.05)
    model.tau.fill_(0.01)
    model.in_std[2:4] = torch.tensor([5.0, 0.0])
    return model.double()


def test_the_waypoint_lies_reach_along_the_path_round_the_wall_not_across_it():
    model = u_map()
    goal = torch.tensor([0.5, 2.5], dtype=torch.float64)
    field = model.geodesic_field(goal, sigma=1.5, level=0.5)
    start = torch.tensor([[2.5, 2.5], [0.5, 2.0]], dtype=torch.float64)
    left = model.geodesic_at(field, start)
    # down the right arm to its inner corner (2, 1), across, up the left arm: 1.58 + 1 + 1.58
    assert 4.1 < float(left[0]) < 4.3
    point = model.geodesic_waypoint(field, start, torch.tensor([1.0, 1.0], dtype=torch.float64))
    # the path first runs down the right arm: the point is on it (x > 1.9), not across the
    # wall toward the goal (the straight line would put it at x ~ 1.5)
    assert point[0, 0] > 1.9 and 1.5 < float(point[0, 1]) < 1.9
    walked = left[0] - model.geodesic_at(field, point[:1])[0]
    assert abs(float(walked) - 1.0) < 0.05  # 1.0 along the path, to a cell's length
    farther = model.geodesic_waypoint(field, start[:1], 2.0)  # 2.0 along: in the foot
    assert float(farther[0, 1]) < 1.1 and 1.0 < float(farther[0, 0]) < 2.0
    # within reach of the goal: its cell's centre (cells of 0.05)
    assert float((point[1] - goal).abs().max()) <= 0.025 + 1e-9
    # where no path leads (outside the map): the position itself
    outside = torch.tensor([[1.5, 2.5]], dtype=torch.float64)  # between the arms, never visited
    assert torch.equal(model.geodesic_waypoint(field, outside, 1.0), outside)


def test_subgoals_head_reach_times_the_plans_travel_along_the_path_then_for_the_goal():
    subgoals = GeodesicSubgoals(u_map(), reach=0.5, sigma=1.5, level=0.5)
    xy = np.array([[2.5, 2.5], [0.5, 2.0]])
    goal = np.array([[0.5, 2.5], [0.5, 2.5]])
    heading = subgoals(xy, goal, rows_left=40)  # 0.5 x 0.05 a row x 40 rows = 1.0 along
    assert heading[0, 0] > 1.9 and 1.5 < heading[0, 1] < 1.9
    assert heading[1].tolist() == [0.5, 2.5]  # 0.5 from the goal: the goal itself, exactly
    farther = subgoals(xy, goal, rows_left=80)  # 2.0 along: past the arm, into the foot
    assert farther[0, 1] < 1.1
    with pytest.raises(ValueError, match="reach must be > 0"):
        GeodesicSubgoals(u_map(), reach=0.0)
    with pytest.raises(ValueError, match="need a dynamics model with a learned map"):
        GeodesicSubgoals(DynamicsEnsemble(4, 2, members=1, hidden=(4,)))


class GoalScorer:
    """Scores nothing; records the goal every decision was scored against."""

    reads = frozenset()

    def __init__(self):
        self.goals = []

    def __call__(self, states, ctx):
        self.goals.append(np.array(ctx.goal))
        return np.zeros(np.shape(states)[:2])


def test_plans_are_conditioned_on_the_subgoal_and_scored_against_the_goal():
    planner, scorer = RecordingPlanner(), GoalScorer()
    asked = []

    def subgoals(xy, goal, rows_left):
        asked.append(rows_left)
        return goal + np.array([10.0, 20.0])

    policy = PlannerPolicy(planner, MPPI(scorer, k=2, combine="select"),
                           build_replanning("receding", H, every=4), clip=None,
                           subgoals=subgoals)
    goals = np.array([[1.0, 2.0], [3.0, 1.5]])
    policy.reset(np.zeros((2, 4)), goals)
    for _ in range(5):  # the replan is due at step 4
        policy.act(np.zeros((2, 4)))
    assert len(planner.calls) == 2 and asked == [H - 1, H - 1]  # receding: row 0, H - 1 rows
    for call in planner.calls:  # Diffuser's own call (start, goal) or the rows' states
        heading = call["goal"] if "goal" in call else call["states"][H - 1][:, :2]
        assert heading.tolist() == (goals + [10.0, 20.0]).tolist()
    assert all(g.tolist() == goals.tolist() for g in scorer.goals)  # the goal is what scores


def test_config_needs_a_learned_map_and_reach_only_with_subgoals(tmp_path):
    needs = "walks the learned scorer's map: needs eval.planner.scorer.kind=learned"
    with pytest.raises(ConfigError, match=f"^eval.planner.goals.subgoal: {needs}"):
        PlannerConfig(goals=GoalsConfig(subgoal="geodesic")).validate()
    with pytest.raises(ConfigError, match="^eval.planner.goals.reach: applies to subgoal=geodesic"):
        GoalsConfig(reach=0.5).validate()
    with pytest.raises(ConfigError, match="^eval.planner.goals.reach: must be > 0"):
        GoalsConfig(subgoal="geodesic", reach=0).validate()
    from vdiff.planning.build import _subgoals

    path = save_dynamics(tmp_path / "u.safetensors", u_map().float(), {"maze": "umaze"})
    p = PlannerConfig(scorer=ScorerConfig(kind="learned", dynamics=str(path), contact="smooth",
                                          contact_level=0.1),
                      goals=GoalsConfig(subgoal="geodesic", reach=0.75)).validate()
    built = _subgoals(p, "umaze")
    assert isinstance(built, GeodesicSubgoals) and built.knowledge == "none"
    assert (built.reach, built.sigma, built.level) == (0.75, 1.5, 0.1)
    assert _subgoals(PlannerConfig(), "umaze") is None
    with pytest.raises(ConfigError, match=f"^eval.planner.goals.waypoint: {needs}"):
        PlannerConfig(goals=GoalsConfig(waypoint="sight")).validate()
    alone = _subgoals(PlannerConfig(scorer=ScorerConfig(kind="learned", dynamics=str(path),
                                                        contact="smooth"),
                                    goals=GoalsConfig(waypoint="sight")).validate(), "umaze")
    assert alone.sight and not alone.heading  # waypoints only: the plan keeps its goal
    far = np.array([[2.5, 2.5]])
    assert alone(far, np.array([[0.5, 2.5]]), rows_left=10).tolist() == [[0.5, 2.5]]
    with pytest.raises(ValueError, match="learned on 'umaze', planning in 'medium'"):
        _subgoals(p, "medium")


def test_sight_adds_the_corner_in_straight_sight_on_the_row_the_dataset_speed_reaches_it():
    subgoals = GeodesicSubgoals(u_map(), reach=1.0, sigma=1.5, level=0.5, sight=True)
    xy = np.array([[2.5, 2.5], [0.5, 2.0]])
    goal = np.array([[0.5, 2.5], [0.5, 2.5]])
    # 0.05 a row x 200 rows: the goal is within reach of both; the heading is the goal
    assert subgoals(xy, goal, rows_left=200).tolist() == goal.tolist()
    points, ahead = subgoals.via(xy, goal, rows_left=200)
    # from the top of the right arm the goal lies across the wall: the waypoint is the last
    # point of the path (down the arm, round its foot) before the line from (2.5, 2.5) would
    # cross the wall: the arm's inner corner (the wall's is (2, 1), the map's edge ~0.05 in)
    assert 1.8 < points[0, 0] < 2.0 and 1.0 < points[0, 1] < 1.3
    visible = subgoals.visible(torch.as_tensor(xy[:1]), torch.as_tensor(points[:1]))
    assert bool(visible[0])
    # it is reached at the dataset's speed along the path: its distance / 0.05 rows ahead
    field = subgoals.model.geodesic_field(torch.as_tensor(goal[0]), 1.5, 0.5)
    walked = (subgoals.model.geodesic_at(field, torch.as_tensor(xy[:1]))
              - subgoals.model.geodesic_at(field, torch.as_tensor(points[:1])))
    assert abs(ahead[0] - float(walked[0]) / 0.05) < 0.15 / 0.05  # to three cells
    assert ahead[1] == 0  # the goal is in sight up its own arm: no waypoint
    # a waypoint that would fall on the plan's last row is dropped
    assert subgoals.via(xy, goal, rows_left=int(ahead[0]))[1][0] == 0


def test_waypoints_condition_the_position_alone_on_their_row():
    from vdiff.diffusion.conditioning import Conditioning
    from vdiff.planning.replanning import add_waypoints

    states = {0: np.zeros((2, 4)), H - 1: np.ones((2, 4))}
    points = np.array([[5.0, 6.0], [7.0, 8.0]])
    states = add_waypoints(states, points, np.array([3, 0]), row=2, horizon=H)
    assert sorted(states) == [0, 5, H - 1]
    assert states[5][0, :2].tolist() == [5.0, 6.0] and np.isnan(states[5][0, 2:]).all()
    assert np.isnan(states[5][1]).all()  # the second episode has none
    # rows already conditioned, or the last, are left as they are
    same = add_waypoints(dict(states), points, np.array([H - 3, H - 1]), row=2, horizon=H)
    assert sorted(same) == [0, 5, H - 1]
    cond = Conditioning.from_states({r: torch.as_tensor(s) for r, s in states.items()}, H,
                                    action_dim=2)
    assert cond.mask[0, 5].tolist() == [False, False, True, True, False, False]
    assert cond.values[0, 5, 2:4].tolist() == [5.0, 6.0] and not cond.mask[1, 5].any()
    assert cond.mask[:, 0, 2:].all() and not torch.isnan(cond.values).any()


class SightStub:
    """Waypoints at (9, 9) three rows ahead for the first episode, none for the second."""

    sight = True

    def __call__(self, xy, goal, rows_left):
        return np.asarray(goal, dtype=float)

    def via(self, xy, goal, rows_left):
        return np.full((len(xy), 2), 9.0), np.array([3, 0])[:len(xy)]


def test_a_waypoint_in_sight_is_conditioned_on_its_row_beside_the_goal():
    planner = RecordingPlanner()
    policy = PlannerPolicy(planner, MPPI(GoalScorer(), k=2, combine="select"),
                           build_replanning("receding", H, every=4), clip=None,
                           subgoals=SightStub())
    goals = np.array([[1.0, 2.0], [3.0, 1.5]])
    policy.reset(np.zeros((2, 4)), goals)
    call = planner.calls[0]
    assert call["rows"] == [0, 3, H - 1]  # the current state, the waypoint, the goal
    way = call["states"][3]
    assert way[0, :2].tolist() == [9.0, 9.0] and np.isnan(way[0, 2:]).all()
    assert np.isnan(way[1]).all()  # the second episode's row 3 is free
    assert call["states"][H - 1][:, :2].tolist() == goals.tolist()
