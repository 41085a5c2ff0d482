"""Replanning: which steps replan, which rows are conditioned, anchored stops after H, warm
starts cost fewer model calls, and every plan is one batched call for all episodes due."""

import numpy as np
import pytest
import torch

from vdiff.config.planner import PlannerConfig, ReplanConfig
from vdiff.config.schema import ConfigError
from vdiff.diffusion import GaussianDiffusion
from vdiff.planning import (
    MPPI,
    Planner,
    PlannerPolicy,
    PlanScorer,
    WarmStart,
    build_replanning,
)
from vdiff.planning.replanning import plan_conditions, shift_plans

H = 16
D = 6


class RecordingPlanner:
    """Plans whose row r has state x = r (y = 0, v = 0); records every call."""

    action_dim, obs_dim, horizon = 2, 4, H
    sampling_steps = None

    def __init__(self):
        self.calls = []  # shared with the warm-start copy (a shallow copy)
        self.diffusion = GaussianDiffusion(10, "x0")

    def goal_state(self, goal_xy):
        return np.hstack([goal_xy, np.zeros((len(goal_xy), 2))])

    def _plans(self, n, k):
        """Row r has x = r; y = the index of the call that made it (which plan is which)."""
        plans = np.zeros((n, k, H, D))
        plans[..., 2] = np.arange(H)
        plans[..., 3] = len(self.calls) - 1
        self.calls[-1]["out"] = plans.copy()
        return plans

    def plan(self, start, goal_xy, k=1, generator=None):
        self.calls.append({"rows": [0, H - 1], "n": len(start), "k": k, "x_init": None,
                           "start": np.array(start), "goal": np.array(goal_xy)})
        return self._plans(len(start), k)

    def plan_conditioned(self, states, k=1, generator=None, x_init=None, t_start=None,
                         **extra):
        n = len(next(iter(states.values())))
        self.calls.append({"rows": sorted(states), "n": n, "k": k, "x_init": x_init,
                           "t_start": t_start,
                           "states": {r: np.array(v) for r, v in states.items()}, **extra})
        return self._plans(n, k)


def run_policy(schedule, steps, n=2, **kw):
    planner = RecordingPlanner()
    policy = PlannerPolicy(planner, replanning=schedule, clip=None, **kw)
    obs = np.zeros((n, 4))
    policy.reset(obs, np.ones((n, 2)))
    tracked = []  # the plan row each act steered to (x of the action = row, obs at 0)
    for _ in range(steps):
        tracked.append(int(round(policy.act(obs)[0, 0])))
    return planner, policy, tracked


# distinct states: the episodes' starts, their observation at step t, their goals
STARTS = np.array([[-3.0, 7.0, 0.1, 0.2], [-4.0, 8.0, 0.3, 0.4]])
GOALS = np.array([[1.0, 2.0], [3.0, 1.5]])
GOAL_STATES = np.array([[1.0, 2.0, 0.0, 0.0], [3.0, 1.5, 0.0, 0.0]])


def obs_at(t):
    """[2, 4] the episodes' observations at step t: [t, 10 e, 0.25, -0.5] for episode e."""
    return np.array([[float(t), 0.0, 0.25, -0.5], [float(t), 10.0, 0.25, -0.5]])


def run_distinct(schedule, steps, **kw):
    """run_policy, but every step (and the reset) hands the policy different states."""
    planner = RecordingPlanner()
    policy = PlannerPolicy(planner, replanning=schedule, clip=None, **kw)
    policy.reset(STARTS, GOALS)
    for t in range(steps):
        policy.act(obs_at(t))
    return planner, policy


def test_schedules_which_steps_replan():
    t = np.arange(41)
    anchored = build_replanning("anchored", H, every=4)
    receding = build_replanning("receding", H, every=5)
    assert t[anchored.due(t, H)].tolist() == [4, 8, 12]  # stops once row t reaches H - 1
    assert t[receding.due(t, H)].tolist() == [5, 10, 15, 20, 25, 30, 35, 40]
    assert not build_replanning("none", H).due(t, H).any()
    # every defaults to H / num_segments, the paper's segments
    assert build_replanning("anchored", 128, num_segments=4).every == 32
    assert anchored.current_row(np.array([0, 8])).tolist() == [0, 8]
    assert receding.current_row(np.array([0, 10])).tolist() == [0, 0]
    with pytest.raises(ValueError, match="replanning"):
        build_replanning("sometimes", H)


def test_conditioned_rows():
    start, obs, goal = np.full((2, 4), 1.0), np.full((2, 4), 2.0), np.full((2, 4), 3.0)
    anchored = build_replanning("anchored", H, every=4)
    receding = build_replanning("receding", H, every=4)
    rows = plan_conditions(anchored, 8, start, obs, goal, H)
    assert sorted(rows) == [0, 8, 15]
    assert (rows[0] == 1).all() and (rows[8] == 2).all() and (rows[15] == 3).all()
    assert sorted(plan_conditions(anchored, 0, start, obs, goal, H)) == [0, 15]
    assert sorted(plan_conditions(receding, 0, start, obs, goal, H)) == [0, 15]
    with pytest.raises(ValueError, match="row"):
        plan_conditions(anchored, 15, start, obs, goal, H)


def test_anchored_policy_keeps_absolute_time_and_stops_after_h():
    planner, _, tracked = run_policy(build_replanning("anchored", H, every=4), steps=30)
    assert [c["rows"] for c in planner.calls] == [[0, 15], [0, 4, 15], [0, 8, 15], [0, 12, 15]]
    assert all(c["n"] == 2 for c in planner.calls)  # both episodes in one call
    # the controller steers to row t + 1 of the current plan, then holds the last row
    assert tracked == [min(t + 1, H - 1) for t in range(30)]


def test_anchored_replans_condition_the_start_the_current_state_and_the_goal():
    """Anchored: the first plan goes from the reset obs to the goal; the replan at step t
    holds the reset obs on row 0, step t's obs on row t and the goal state on row H - 1."""
    planner, _ = run_distinct(build_replanning("anchored", H, every=4), steps=13)
    assert len(planner.calls) == 4  # t = 0 (reset), 4, 8, 12
    first = planner.calls[0]
    np.testing.assert_array_equal(first["start"], STARTS)
    np.testing.assert_array_equal(first["goal"], GOALS)
    for call, t in zip(planner.calls[1:], (4, 8, 12), strict=True):
        assert call["rows"] == [0, t, H - 1]
        np.testing.assert_array_equal(call["states"][0], STARTS)  # not obs_at(0) or obs_at(t)
        np.testing.assert_array_equal(call["states"][t], obs_at(t))
        np.testing.assert_array_equal(call["states"][H - 1], GOAL_STATES)


def test_receding_replans_condition_the_current_state_on_row_0():
    planner, _ = run_distinct(build_replanning("receding", H, every=5), steps=11)
    assert len(planner.calls) == 3  # t = 0 (reset), 5, 10: Diffuser's plan(start, goal)
    np.testing.assert_array_equal(planner.calls[0]["start"], STARTS)
    for call, t in zip(planner.calls[1:], (5, 10), strict=True):
        assert call["rows"] == [0, H - 1]
        np.testing.assert_array_equal(call["start"], obs_at(t))
        np.testing.assert_array_equal(call["goal"], GOALS)


def test_anchored_warm_start_hands_the_previous_plan_unshifted():
    """Anchored plans live in absolute time: row r of the previous plan is row r of the
    new one, so the warm start's x_init is the followed plan as it is (shift 0)."""
    planner, policy = run_distinct(build_replanning("anchored", H, every=4), steps=9,
                                   warm_start=WarmStart(0.5))
    assert len(planner.calls) == 3  # t = 0, 4, 8
    for c in (1, 2):
        warm = planner.calls[c]
        assert warm["rows"] == [0, 4 * c, H - 1] and warm["t_start"] == 4
        assert warm["x_init"].shape == (2, 1, H, D)
        # exactly the plan made by the call before (y = its call index, x = row, unshifted)
        np.testing.assert_array_equal(warm["x_init"], planner.calls[c - 1]["out"])
        np.testing.assert_array_equal(warm["x_init"][:, 0, :, 2], np.tile(np.arange(H), (2, 1)))
        assert (warm["x_init"][..., 3] == c - 1).all()
    assert policy.stats.warm_plans == 4


def test_anchored_keep_previous_scores_and_keeps_the_previous_plan_unshifted():
    seen = []

    def prefer_last(states, ctx):  # the previous plan is the last candidate on a replan
        seen.append((states.copy(), ctx.rows.copy()))
        scores = np.zeros(states.shape[:2])
        scores[:, -1] = 1.0
        return scores

    prefer_last.reads = frozenset()
    planner, policy, tracked = run_policy(build_replanning("anchored", H, every=4), steps=9,
                                          mppi=MPPI(prefer_last, k=2, combine="select"),
                                          keep_previous=True)
    assert len(planner.calls) == 3 and len(seen) == 3  # t = 0, 4, 8
    first = planner.calls[0]["out"]  # [2, 2, H, D]; the reset's choice is candidate 1
    for states, rows in seen[1:]:
        assert states.shape == (2, 3, H, 4)  # K = 2 new candidates + the previous plan
        assert rows.tolist() in ([4, 4], [8, 8])
        np.testing.assert_array_equal(states[:, 2], first[:, 1, :, 2:])  # unshifted
    assert policy.stats.kept_previous == 2 * 2
    assert (policy.plans[..., 3] == 0).all()  # still the reset's plan
    np.testing.assert_array_equal(policy.plans, first[:, 1])
    assert tracked == [t + 1 for t in range(9)]  # row t + 1 of the kept plan, as if never replanned


def test_receding_policy_restarts_the_plan_for_the_whole_episode():
    planner, _, tracked = run_policy(build_replanning("receding", H, every=5), steps=22)
    assert len(planner.calls) == 5  # t = 0, 5, 10, 15, 20
    assert all(c["rows"] == [0, 15] for c in planner.calls)
    assert tracked[:7] == [1, 2, 3, 4, 5, 1, 2]
    assert tracked[20:] == [1, 2]


def test_warm_start_hands_the_shifted_previous_plan_to_the_sampler():
    plans = np.arange(2 * H * D, dtype=float).reshape(2, H, D)
    shifted = shift_plans(plans, np.array([3, 0]))
    np.testing.assert_array_equal(shifted[0, : H - 3], plans[0, 3:])
    np.testing.assert_array_equal(shifted[0, H - 3 :], np.repeat(plans[0, -1:], 3, 0))
    np.testing.assert_array_equal(shifted[1], plans[1])
    planner, policy, _ = run_policy(build_replanning("receding", H, every=5), steps=6,
                                    warm_start=WarmStart(0.5), mppi=None)
    warm = planner.calls[1]
    assert warm["x_init"].shape == (2, 1, H, D) and warm["t_start"] is not None
    # row r of the new plan's start is row r + 5 of the previous one (x = row), ends repeated
    expected = np.minimum(np.arange(H) + 5, H - 1)
    np.testing.assert_array_equal(warm["x_init"][:, 0, :, 2], np.stack([expected] * 2))
    assert warm["t_start"] == 4 and policy.stats.warm_plans == 2
    with pytest.raises(ValueError, match="fraction"):
        WarmStart(0.0)


class CountingDenoiser:
    def __init__(self):
        self.batches = []

    def __call__(self, x, t):
        self.batches.append(x.shape[0])
        return torch.tanh(0.8 * x)


class IdentityNormalizer(torch.nn.Module):
    dim = D

    def normalize(self, x):
        return x / 4.0

    def unnormalize(self, x):
        return x * 4.0


@pytest.mark.parametrize("warm", [None, 0.5])
def test_one_batched_model_call_per_denoising_step_and_warm_start_saves_calls(warm):
    model = CountingDenoiser()
    planner = Planner(GaussianDiffusion(10, "x0"), model, IdentityNormalizer(), H)
    n, k = 3, 2
    policy = PlannerPolicy(planner, MPPI(PlanScorer("umaze"), k=k, combine="select"),
                           build_replanning("receding", H, every=4),
                           WarmStart(warm) if warm else None,
                           generator=torch.Generator().manual_seed(0))
    obs = np.array([[3.0, 1.0, 0, 0], [3.0, 3.0, 0, 0], [1.0, 3.0, 0, 0]])
    policy.reset(obs, np.ones((n, 2)))
    for _ in range(9):  # replans at t = 4 and 8
        policy.act(obs)
    replan_calls = 10 if warm is None else WarmStart(warm).steps(10, None)
    assert replan_calls == (10 if warm is None else 5)
    assert model.batches == [n * k] * (10 + 2 * replan_calls)  # all episodes x K, per step
    assert policy.stats.sample_calls == 3 and policy.stats.trajectories == 3 * n * k
    assert policy.stats.denoise_steps == 10 + 2 * replan_calls
    # the machine-free cost: every row of every candidate of every episode, per step
    assert policy.stats.denoiser_rows == n * k * H * (10 + 2 * replan_calls)
    assert policy.stats.warm_plans == (0 if warm is None else 2 * n)


def test_keep_previous_carries_on_with_the_followed_plan_when_it_scores_best():
    def prefer_last(states, ctx):  # the re-timed previous plan is the last candidate
        scores = np.zeros(states.shape[:2])
        scores[:, -1] = 1.0
        return scores

    prefer_last.reads = frozenset()
    schedule = build_replanning("receding", H, every=5)
    planner, policy, tracked = run_policy(schedule, steps=12, mppi=MPPI(prefer_last, k=2, combine="select"),
                                          keep_previous=True)
    assert len(planner.calls) == 3 and policy.stats.kept_previous == 2 * 2  # 2 replans x 2 eps
    assert tracked == [min(t + 1, H - 1) for t in range(12)]  # as if never replanned
    with pytest.raises(ValueError, match="scorer"):
        PlannerPolicy(RecordingPlanner(), keep_previous=True)


def test_arrival_fractions_give_each_candidate_a_goal_row_after_the_current_state():
    """k = 5 over fractions (1, 0.5, 0.25): goal rows 15, 8, 4, 15, 8 (round(f * 15), cycled);
    an anchored replan at t = 8 spreads them over what is left: 8 + round(f * 7) = 15, 12,
    10 (at least t + 1); warm replans too."""
    mppi = MPPI(lambda states, ctx: np.zeros(states.shape[:2]), k=5, combine="select")
    planner, policy, _ = run_policy(build_replanning("anchored", H, every=8), steps=9,
                                    mppi=mppi, arrival_fractions=[1.0, 0.5, 0.25])
    assert [c["rows"] for c in planner.calls] == [[0, H - 1], [0, 8, H - 1]]
    assert planner.calls[0]["goal_rows"].tolist() == [15, 8, 4, 15, 8]
    assert planner.calls[1]["goal_rows"].tolist() == [15, 12, 10, 15, 12]
    assert policy.goal_rows(14).tolist() == [15] * 5  # never on or before the current row
    planner, _, _ = run_policy(build_replanning("receding", H, every=4), steps=5, mppi=mppi,
                               warm_start=WarmStart(0.5), arrival_fractions=[0.5])
    assert planner.calls[1]["x_init"] is not None
    assert all(c["goal_rows"].tolist() == [8] * 5 for c in planner.calls)
    with pytest.raises(ValueError, match="arrival_fractions"):
        PlannerPolicy(RecordingPlanner(), arrival_fractions=[0.0, 1.0])


def test_keep_previous_keeps_the_followed_plan_on_a_tie():
    """Equal scores (common with integer step counts): the plan being followed stays. The
    previous plan is the last candidate, so a plain argmax would switch to candidate 0."""
    def flat(states, ctx):
        return np.full(states.shape[:2], 7.0)

    flat.reads = frozenset()
    schedule = build_replanning("receding", H, every=5)
    planner, policy, tracked = run_policy(schedule, steps=12, mppi=MPPI(flat, k=3, combine="select"),
                                          keep_previous=True)
    assert len(planner.calls) == 3 and policy.stats.kept_previous == 2 * 2  # 2 replans x 2 eps
    assert (policy.plans[..., 3] == 0).all()  # still the reset's plan (y = its call index)
    assert tracked == [min(t + 1, H - 1) for t in range(12)]  # as if never replanned


@pytest.mark.parametrize("horizon", [16, 32, 64, 128, 256, 384])
def test_anchored_replans_when_the_seed_paper_does(horizon):
    """The seed's code replans when t % (H // num_segments) == 0 and t < H; ours (t > 0:
    t = 0 is the reset's plan) stops before row t reaches the goal row H - 1, which differs
    only where H // num_segments divides H - 1, never for H divisible by num_segments."""
    t = np.arange(1, 3 * horizon)
    seed = t[(t % (horizon // 4) == 0) & (t < horizon)]
    ours = t[build_replanning("anchored", horizon, num_segments=4).due(t, horizon)]
    assert ours.tolist() == seed.tolist() == [horizon // 4, horizon // 2, 3 * horizon // 4]


def test_cold_stall_samples_from_noise_only_where_the_particle_left_its_plan():
    # plans move one unit of x per row; episode 0 keeps up with its plan, episode 1 is pinned
    planner = RecordingPlanner()
    policy = PlannerPolicy(planner, replanning=build_replanning("receding", H, every=5),
                           warm_start=WarmStart(0.5), clip=None, cold_stall=0.5)
    policy.reset(np.zeros((2, 4)), np.ones((2, 2)))
    for t in range(6):
        obs = np.array([[float(t), 0.0, 1.0, 0.0], [0.1 * t, 0.0, 0.0, 0.0]])
        if t == 5:  # moved 5 and 0.5 of the plan's 5: only episode 1 is below half
            np.testing.assert_array_equal(policy.stalled(np.arange(2), obs), [False, True])
        policy.act(obs)
    warm, cold = planner.calls[1:]
    assert warm["n"] == cold["n"] == 1 and warm["x_init"] is not None and cold["x_init"] is None
    assert policy.stats.warm_plans == 1 and policy.stats.episode_plans == 4
    # the cold plan starts where the pinned particle is, the warm one where the other is
    np.testing.assert_allclose(cold["start"][0], [0.5, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(warm["states"][0][0], [5.0, 0.0, 1.0, 0.0])
    with pytest.raises(ValueError, match="cold_stall"):
        PlannerPolicy(planner, cold_stall=1.0)
    with pytest.raises(ConfigError, match="^eval.planner.replan.cold_stall: needs eval.planner.replan.warm_start"):
        ReplanConfig(kind="receding", cold_stall=0.5).validate()
    ReplanConfig(kind="receding", cold_stall=0.5, warm_start=0.25).validate()
    with pytest.raises(ConfigError, match="^eval.planner.replan.cold_stall: applies to "
                                          r"eval.planner.replan.kind=anchored\|receding only"):
        PlannerConfig(replan=ReplanConfig(cold_stall=0.5)).validate()
