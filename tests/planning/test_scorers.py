"""Scorers: the simulator scorer leaves the real env untouched and prefers a plan that
works; the plan scorer penalises walls and infeasible steps; the point-mass model."""

import numpy as np
import pytest

from vdiff.envs.maze2d import GOAL_RADIUS, MAX_VELOCITY, Maze2DEnv
from vdiff.envs.pointmass import PointMassLimits
from vdiff.envs.policies import ExpertPolicy
from vdiff.planning import (
    KNOWLEDGE,
    SCORERS,
    D4RLNormalized,
    PlanScorer,
    ScoreContext,
    SimScorer,
    knowledge_of,
    track,
)
from vdiff.planning.scorers import GOAL_RADIUS as SCORER_RADIUS
from vdiff.planning.scorers import ModelScorer, Rollout

START = np.array([3.0, 1.0, 0.0, 0.0])  # U-Maze, bottom-left; the goal (1, 1) is behind a wall
GOAL = np.array([1.0, 1.0])


def expert_states(steps=160, start=START, goal=GOAL) -> np.ndarray:
    """The waypoint expert's visited states [steps, 4] from `start` (row 0 = start)."""
    env = Maze2DEnv("umaze")
    obs, _ = env.reset(options={"start": tuple(start), "goal": tuple(goal)})
    expert = ExpertPolicy("umaze", seed=0)
    expert.reset(obs[None], goal[None])
    rows = [obs]
    for _ in range(steps - 1):
        obs = env.step(expert.act(obs[None])[0])[0]
        rows.append(obs)
    return np.array(rows)


def polyline_states(points, steps=160, dt=0.01) -> np.ndarray:
    """States [steps, 4] at constant speed along a polyline; v_{t+1} = (x_{t+1} - x_t) / dt."""
    points = np.asarray(points, dtype=float)
    seg = np.r_[0, np.cumsum(np.hypot(*np.diff(points, axis=0).T))]
    s = np.linspace(0, seg[-1], steps)
    xy = np.stack([np.interp(s, seg, points[:, i]) for i in range(2)], axis=1)
    vel = np.vstack([np.zeros((1, 2)), np.diff(xy, axis=0) / dt])
    return np.hstack([xy, vel])


def test_constants_match_the_environment():
    env = Maze2DEnv("umaze")
    assert PointMassLimits() == pytest.approx(PointMassLimits.from_model(env.model))
    assert PointMassLimits.from_model(env.model).mass == pytest.approx(4.18879, abs=1e-5)
    assert (PointMassLimits().max_velocity, SCORER_RADIUS) == (MAX_VELOCITY, GOAL_RADIUS)


def test_point_mass_model_explains_the_simulator_exactly():
    states = expert_states(120)
    pos, action = PointMassLimits().residuals(states)
    assert pos.max() < 1e-12  # x' = x + dt v' (semi-implicit Euler)
    assert action.max() <= 1 + 1e-9  # every velocity change within the action box
    # and a teleport is not
    jump = states.copy()
    jump[60:, 0] += 0.3
    pos_j, _ = PointMassLimits().residuals(jump)
    assert pos_j[59] == pytest.approx(0.3, abs=1e-9)


def test_sim_scorer_returns_what_scratch_envs_stepped_one_by_one_return():
    """The batched simulations give every candidate the return K scratch envs, each set to
    the episode's state and stepped with ``sim_step``, give it: the same bits."""
    env = Maze2DEnv("umaze")
    obs, _ = env.reset(options={"start": tuple(START), "goal": tuple(GOAL)})
    for _ in range(5):
        obs = env.step(np.array([0.8, -0.4]))[0]
    rng = np.random.default_rng(0)
    good = expert_states(200, start=obs)
    cands = np.stack([good] + [good + rng.normal(0, 0.3, good.shape) for _ in range(5)])
    row, steps = 0, 180
    expected = np.zeros(len(cands))
    for j, plan in enumerate(cands):
        scratch = Maze2DEnv("umaze")
        scratch.set_sim_state(env.get_sim_state())
        o, t = scratch.observation(), np.array([row])
        for _ in range(steps):
            o = scratch.sim_step(track(plan[None], t, o[None])[0])
            expected[j] += np.hypot(o[0] - GOAL[0], o[1] - GOAL[1]) <= GOAL_RADIUS
            t += 1
    got = SimScorer()(cands[None], ScoreContext(obs[None], GOAL[None], np.array([row]),
                                                envs=[env], steps_left=np.array([steps])))
    np.testing.assert_array_equal(got[0], expected)
    assert expected[0] > 0 and len(set(expected.tolist())) > 1  # the scores tell plans apart


def test_sim_scorer_leaves_the_env_untouched_and_prefers_the_working_plan():
    env = Maze2DEnv("umaze")
    obs, _ = env.reset(options={"start": tuple(START), "goal": tuple(GOAL)})
    for _ in range(3):  # a state with velocity, not the reset state
        obs = env.step(np.array([0.3, 0.5]))[0]
    good = expert_states(240, start=obs)  # from the current state; at the goal by row ~165
    stay = np.repeat(obs[None], 240, axis=0)  # never moves
    through = polyline_states([obs[:2], GOAL], steps=240)  # straight through the wall
    cands = np.stack([good, stay, through])[None]  # [1, 3, H, 4]
    before = env.get_sim_state().copy()
    before_obs = env.observation().copy()
    ctx = ScoreContext(obs[None], GOAL[None], np.zeros(1, int), envs=[env])
    scores = SimScorer()(cands, ctx)
    np.testing.assert_array_equal(env.get_sim_state(), before)  # bitwise
    np.testing.assert_array_equal(env.observation(), before_obs)
    assert scores[0, 0] > 20 and scores[0, 0] > scores[0, 2] and scores[0, 1] == 0
    # the score is the return of tracking that plan in the real env (gymnasium's step)
    ref = Maze2DEnv("umaze")
    ref.reset(options={"goal": tuple(GOAL)})
    ref.set_sim_state(before)
    o, ret = ref.observation(), 0.0
    for t in range(239):
        o, r, *_ = ref.step(track(good[None], np.array([t]), o[None])[0])
        ret += r
    assert scores[0, 0] == ret
    # from a later row (anchored replanning) it rolls out the remaining rows only
    at_goal = Maze2DEnv("umaze")
    g_obs, _ = at_goal.reset(options={"start": tuple(GOAL), "goal": tuple(GOAL)})
    hold = np.repeat(g_obs[None], 240, axis=0)[None, None]
    late = SimScorer()(hold, ScoreContext(g_obs[None], GOAL[None], np.array([230]), envs=[at_goal]))
    assert late.tolist() == [[9.0]]  # rows 231..239: nine steps, all on the goal
    # knowing the episode's steps left, it rolls out to the episode's end
    left = ScoreContext(g_obs[None], GOAL[None], np.array([230]), envs=[at_goal],
                        steps_left=np.array([50]))
    assert SimScorer()(hold, left).tolist() == [[50.0]]
    assert SimScorer(rollout_steps=20)(hold, left).tolist() == [[20.0]]
    with pytest.raises(ValueError, match="bind_envs"):
        SimScorer()(cands, ScoreContext(obs[None], GOAL[None], np.zeros(1, int)))


def test_plan_scorer_penalises_a_plan_through_a_wall():
    around = polyline_states([START[:2], (3, 3), (1, 3), GOAL])
    through = polyline_states([START[:2], GOAL])
    cands = np.stack([around, through])[None]
    scorer = PlanScorer("umaze")
    ctx = ScoreContext(START[None], GOAL[None], np.zeros(1, int))
    terms = scorer.terms(cands, ctx)
    assert terms["wall_states"][0, 0] == 0 and terms["wall_states"][0, 1] > 50
    assert terms["goal_steps"][0, 1] > terms["goal_steps"][0, 0]  # the shortcut arrives sooner
    scores = scorer(cands, ctx)
    assert scores[0, 0] > scores[0, 1]
    # only future rows count: from row 159 on, only the last (goal) row is left
    late = scorer.terms(cands, ScoreContext(START[None], GOAL[None], np.array([159])))
    assert late["goal_steps"].tolist() == [[1.0, 1.0]] and late["wall_states"].sum() == 0


def test_plan_scorer_penalises_infeasible_steps():
    feasible = expert_states(160)
    jump = feasible.copy()
    jump[80:, :2] += np.array([0.0, 0.2])
    scorer = PlanScorer("umaze")
    ctx = ScoreContext(START[None], GOAL[None], np.zeros(1, int))
    terms = scorer.terms(np.stack([feasible, jump])[None], ctx)
    assert terms["dynamics"][0, 0] < 1e-9 and terms["dynamics"][0, 1] > 0.05


def test_model_scorer_predicts_the_simulator_without_touching_it():
    env = Maze2DEnv("umaze")
    obs, _ = env.reset(options={"start": tuple(START), "goal": tuple(GOAL)})
    good = expert_states(240)
    stay = np.repeat(obs[None], 240, axis=0)
    through = polyline_states([START[:2], GOAL], steps=240)
    cands = np.stack([good, stay, through])[None]
    left = np.array([300])
    sim = SimScorer()(cands, ScoreContext(obs[None], GOAL[None], np.zeros(1, int), envs=[env],
                                          steps_left=left))
    model = ModelScorer("umaze")
    assert model.knowledge == "dynamics+map" and SCORERS["model"] is not None
    pred = model(cands, ScoreContext(obs[None], GOAL[None], np.zeros(1, int), steps_left=left))
    # free-space steps are exact; wall contact is approximated (the plan through the wall)
    assert abs(pred[0, 0] - sim[0, 0]) <= 2 and pred[0, 1] == sim[0, 1] == 0
    assert pred[0, 0] > 100 and pred[0, 2] < pred[0, 0]


def test_sim_scorer_scores_each_episode_from_its_own_env_goal_row_and_steps_left():
    """N = 2 episodes in different states (own env, goal, current row, steps left): each row
    of the batched scores is that episode scored alone, and the rows differ."""
    envs, obs, goals = [], [], [GOAL, np.array([3.0, 3.0])]
    for start, push, goal in ((START, [0.3, 0.5], goals[0]), ((1.0, 3.0, 0.0, 0.0), [-0.4, 0.2],
                                                               goals[1])):
        env = Maze2DEnv("umaze")
        o, _ = env.reset(options={"start": tuple(start), "goal": tuple(goal)})
        for _ in range(4):
            o = env.step(np.array(push))[0]
        envs.append(env)
        obs.append(o)
    obs, goals = np.stack(obs), np.stack(goals)
    rows, left = np.array([0, 20]), np.array([280, 200])
    cands = []
    for e in range(2):
        good = expert_states(240 - rows[e], start=obs[e], goal=goals[e])
        good = np.vstack([np.repeat(obs[e][None], rows[e], 0), good])  # the plan from row rows[e]
        cands.append([good, np.repeat(obs[e][None], 240, axis=0)])
    cands = np.array(cands)  # [2, 2, 240, 4]
    before = [env.get_sim_state().copy() for env in envs]
    scorer = SimScorer()
    scores = scorer(cands, ScoreContext(obs, goals, rows, envs=envs, steps_left=left))
    assert scores.shape == (2, 2)
    for e in range(2):
        np.testing.assert_array_equal(envs[e].get_sim_state(), before[e])
        alone = SimScorer()(cands[e:e + 1], ScoreContext(obs[e:e + 1], goals[e:e + 1],
                                                         rows[e:e + 1], envs=[envs[e]],
                                                         steps_left=left[e:e + 1]))
        np.testing.assert_array_equal(scores[e], alone[0])
    # ep 0 drives round the U (~165 steps) to (1, 1); ep 1 is two cells from (3, 3)
    assert 50 < scores[0, 0] < scores[1, 0] <= 200 and scores[1, 0] > 120
    assert scores[:, 1].tolist() == [0.0, 0.0]  # staying put never reaches either goal
    # and it is not the first episode's setting applied to the second
    swapped = SimScorer()(cands[1:], ScoreContext(obs[1:], goals[1:], rows[:1], envs=[envs[1]],
                                                  steps_left=left[:1]))
    assert swapped[0, 0] != scores[1, 0]


def test_each_scorer_declares_what_it_knows_beyond_the_dataset_and_the_goal():
    assert KNOWLEDGE == ("simulator", "dynamics+map", "map", "none")
    assert SimScorer().knowledge == "simulator"
    assert ModelScorer("umaze").knowledge == "dynamics+map"
    # the plan scorer's wall penalty reads the map, its dynamics hinge point.xml's constants
    assert PlanScorer("umaze").knowledge == "dynamics+map"
    assert PlanScorer("umaze", dynamics_weight=0.0).knowledge == "map"
    assert PlanScorer("umaze", dynamics_weight=0.0, wall_weight=0.0).knowledge == "none"
    assert D4RLNormalized(SimScorer(), "umaze").knowledge == "simulator"
    assert D4RLNormalized(SimScorer(), "umaze").reads == SimScorer.reads | {"task: reference returns"}
    with pytest.raises(ValueError, match="declares reads None"):
        knowledge_of(lambda states, ctx: None)
    with pytest.raises(ValueError, match="declares reads .*the map"):  # not an item
        knowledge_of(type("Odd", (), {"reads": frozenset({"the map"})})())


def test_normalized_scores_are_d4rl_s_normalized_returns():
    returns = np.array([[0.0, 23.85, 161.86, 100.0]])  # U-Maze's ref_min 23.85, ref_max 161.86

    def stub(states, ctx):
        return returns

    stub.reads = frozenset()
    scores = D4RLNormalized(stub, "umaze")(np.zeros((1, 4, 3, 4)), None)
    np.testing.assert_allclose(scores, (returns - 23.85) / (161.86 - 23.85), atol=1e-12)
    np.testing.assert_allclose(scores[0, 1:3], [0.0, 1.0], atol=1e-12)


def test_rollouts_run_from_the_current_row_or_the_seeds_row_zero_for_at_most_their_steps():
    ctx = ScoreContext(np.zeros((2, 4)), np.zeros((2, 2)), np.array([5, 9]),
                       steps_left=np.array([100, 3]))
    rows, steps = Rollout(rollout_steps=10).rows_and_steps(ctx, horizon=16)
    assert rows.tolist() == [5, 9] and steps.tolist() == [10, 3]
    rows, steps = Rollout(from_start=True).rows_and_steps(ctx, horizon=16)
    assert rows.tolist() == [0, 0] and steps.tolist() == [100, 3]
    unknown = ScoreContext(ctx.obs, ctx.goal, ctx.rows)  # no steps_left: the plan's rows
    assert Rollout().rows_and_steps(unknown, 16)[1].tolist() == [10, 6]
    assert Rollout(from_start=True).rows_and_steps(unknown, 16)[1].tolist() == [15, 15]


def test_sim_scorer_from_start_tracks_row_zero_on_from_the_current_state():
    """A plan re-sampled at t = 20 holds the current state on row 20; from_start (the seed
    paper's code) tracks its rows 1.. from that state instead, scoring it as if row 0 held it."""
    env = Maze2DEnv("umaze")
    obs, _ = env.reset(options={"start": tuple(START), "goal": tuple(GOAL)})
    row = 20
    good = expert_states(240 - row)
    plan = np.vstack([np.repeat(np.array([[1.0, 3.0, 0, 0]]), row, 0), good])  # rows 0..19 away
    cands = plan[None, None]
    ctx = ScoreContext(obs[None], GOAL[None], np.array([row]), envs=[env], steps_left=[220])
    at_row = SimScorer()(cands, ctx)
    seed = SimScorer(from_start=True)(cands, ctx)
    zero = SimScorer()(cands, ScoreContext(obs[None], GOAL[None], np.zeros(1, int), envs=[env],
                                           steps_left=[220]))
    np.testing.assert_array_equal(seed, zero)
    assert at_row[0, 0] > 0 and seed[0, 0] < at_row[0, 0]
    model = ModelScorer("umaze", from_start=True)(cands, ctx)
    assert model[0, 0] == ModelScorer("umaze")(cands, ScoreContext(
        obs[None], GOAL[None], np.zeros(1, int), steps_left=[220]))[0, 0]
