"""The `learned` scorer: the `model` scorer's rollout with the dynamics swapped, so given
the model scorer's own step it scores the same; its penalty; its registration, config and
one-line refusals."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vdiff.cli import main
from vdiff.config import ConfigError
from vdiff.config.planner import PlannerConfig, ScorerConfig
from vdiff.dynamics import save_dynamics
from vdiff.envs.maps import get_maze, is_free
from vdiff.models.dynamics import DynamicsEnsemble
from vdiff.planning import ModelScorer, ScoreContext, build_scorer
from vdiff.planning.learned import LearnedScorer


def exact_step(scorer: ModelScorer):
    """ModelScorer's step (point mass, wall map) as a learned scorer's step function."""
    lim = scorer.limits

    def step(state: torch.Tensor, action: torch.Tensor):
        x, v = state[:, :2].numpy().copy(), state[:, 2:4].numpy()
        v = np.clip(v, -lim.max_velocity, lim.max_velocity) * (1 - lim.decay) + lim.gain * action.numpy()
        for axis in (0, 1):
            moved = x.copy()
            moved[..., axis] += lim.dt * v[..., axis]
            hit = scorer._blocked(moved)
            x = np.where(hit[..., None], x, moved)
            v[..., axis] = np.where(hit, 0.0, v[..., axis])
        nxt = torch.from_numpy(np.concatenate([x, v], -1))
        return nxt, torch.zeros(len(nxt), dtype=nxt.dtype)

    return step


def candidates(n: int = 3, k: int = 6, horizon: int = 64, seed: int = 0):
    """Plans from each start towards a goal ~1 cell away, some bent into the walls."""
    rng = np.random.default_rng(seed)
    starts = np.array([[3.0, 1.0], [1.0, 2.0], [3.0, 3.0]])[:n]
    goals = np.array([[3.0, 2.0], [1.0, 1.0], [2.0, 3.0]])[:n]
    s = np.linspace(0, 1, horizon)[None, None, :, None]
    path = starts[:, None, None] + s * (goals - starts)[:, None, None]  # [N, 1, H, 2]
    bend = rng.normal(scale=0.6, size=(n, k, 1, 2)) * np.sin(np.pi * s)
    xy = path + bend
    vel = np.gradient(xy, axis=2) / 0.01  # the point mass steps dt = 0.01
    obs = np.concatenate([starts, np.zeros((n, 2))], 1)
    return np.concatenate([xy, vel], -1), obs, goals


@pytest.mark.parametrize("steps_left,rollout_steps", [(None, None), (60, None), (60, 30)])
def test_with_the_model_scorers_step_it_scores_what_the_model_scorer_scores(steps_left, rollout_steps):
    plans, obs, goals = candidates()
    ctx = ScoreContext(obs=obs, goal=goals, rows=np.array([0, 3, 0]),
                       steps_left=None if steps_left is None else np.full(3, steps_left))
    model = ModelScorer("umaze", rollout_steps=rollout_steps)
    expected = model(plans, ctx)
    got = LearnedScorer(exact_step(model), dtype=torch.float64, rollout_steps=rollout_steps)(plans, ctx)
    np.testing.assert_array_equal(got, expected)
    if rollout_steps is not None:  # the rollout stops early, so fewer steps at the goal count
        assert (expected <= ModelScorer("umaze")(plans, ctx)).all()
        assert (expected < ModelScorer("umaze")(plans, ctx)).any()
    assert expected.max() > 5 and len(np.unique(expected)) > 3  # the scores tell plans apart
    # walls matter on these plans: free-space dynamics (no map) scores them otherwise
    free = ModelScorer(get_maze("umaze"), particle_radius=0.0)
    free._blocked = lambda xy: np.zeros(xy.shape[:-1], dtype=bool)
    assert not np.array_equal(LearnedScorer(exact_step(free))(plans, ctx), expected)
    assert (~is_free(get_maze("umaze"), plans[..., :2])).any()


def test_the_penalty_takes_off_the_weighted_disagreement_of_the_steps_scored():
    plans, obs, goals = candidates()
    ctx = ScoreContext(obs=obs, goal=goals, rows=np.zeros(3, dtype=int), steps_left=np.array([10, 20, 40]))
    model = ModelScorer("umaze")
    base = exact_step(model)

    def uncertain(state, action):
        nxt, _ = base(state, action)
        return nxt, torch.full((len(nxt),), 0.25, dtype=nxt.dtype)

    plain = LearnedScorer(uncertain)(plans, ctx)
    penalised = LearnedScorer(uncertain, uncertainty_weight=2.0)(plans, ctx)
    np.testing.assert_allclose(plain - penalised, np.repeat([[5.0], [10.0], [20.0]], 6, 1))
    np.testing.assert_array_equal(plain, model(plans, ctx))


def test_closest_tie_break_ranks_equal_returns_by_the_nearest_approach_only():
    """Two candidates that never reach the goal (return 0) and one that does: the tie-break
    orders the two by how close their rollouts come, by hand, and never above a return."""
    goal = np.array([[2.0, 2.0]])
    obs = np.array([[0.0, 0.0, 0.0, 0.0]])
    plans = np.zeros((1, 3, 4, 4))
    plans[0, :, :, :2] = [[0.0, 0.0], [1.0, 1.0], [1.9, 1.9], [2.0, 2.0]]  # unused: see step

    def step(state, action):  # candidate j moves to a fixed point: 2.0, 1.0, 0.0 from the goal
        far = torch.tensor([[0.0, 2.0, 0.0, 0.0], [1.0, 2.0, 0.0, 0.0], [2.0, 2.0, 0.0, 0.0]],
                           dtype=state.dtype)
        return far[torch.arange(len(state)) % 3], torch.zeros(len(state), dtype=state.dtype)

    ctx = ScoreContext(obs=obs, goal=goal, rows=np.zeros(1, int), steps_left=np.array([3]))
    plain = LearnedScorer(step, dtype=torch.float64)(plans, ctx)
    np.testing.assert_array_equal(plain, [[0.0, 0.0, 3.0]])  # only the last reaches the goal
    tied = LearnedScorer(step, dtype=torch.float64, tie_break="closest")(plans, ctx)
    np.testing.assert_allclose(tied, [[0.5 * np.exp(-2.0), 0.5 * np.exp(-1.0), 3.5]])
    assert tied[0].argmax() == 2 and tied[0, 1] > tied[0, 0]
    with pytest.raises(ConfigError, match=r"^eval.planner.scorer.tie_break: applies to "
                       r"eval.planner.scorer.kind=learned only, not eval.planner.scorer.kind=model"):
        ScorerConfig(kind="model", tie_break="closest").validate()


def test_the_geodesic_terminal_ranks_unfinished_rollouts_by_the_path_left_round_the_walls():
    """Rollouts that stop short of the goal: the closest approach prefers the one nearer in a
    straight line, across the learned wall; the geodesic terminal the one whose path left
    is shorter, by the return it promises after the rollout (computed by hand)."""
    model = DynamicsEnsemble(4, 2, members=2, hidden=(8,))
    x, y = torch.meshgrid(torch.arange(0, 3, 0.01), torch.arange(0, 3, 0.01), indexing="ij")
    keep = (y <= 1) | (x <= 1) | (x >= 2)  # a U: arms x <= 1 and x >= 2 joined at y <= 1
    model.fit_support(torch.stack([x[keep], y[keep]], -1), cell=0.05)
    model.tau.fill_(0.01)
    model.in_std[2:4] = torch.tensor([5.0, 0.0])  # the dataset's RMS step: 0.05
    goal, start = np.array([[0.5, 2.5]]), np.array([1.5, 0.5])
    ends = np.array([[0.5, 0.5], [2.1, 2.5], [0.5, 2.5]])  # left arm's foot, right arm's top, goal
    rows = np.linspace(0, 1, 21)[None, :, None]
    plans = np.zeros((1, 3, 21, 4))
    plans[0, :, :, :2] = start + rows * (ends - start)[:, None]  # at rest: track follows exactly

    def teleport(state, action):  # x' = x + a: the plan's rows exactly (steps of <= 0.1)
        return (torch.cat([state[:, :2] + action, torch.zeros_like(action)], -1),
                torch.zeros(len(state), dtype=state.dtype))

    ctx = ScoreContext(obs=np.array([[*start, 0.0, 0.0]]), goal=goal, rows=np.zeros(1, int),
                       steps_left=np.array([200]))
    scorers = {name: LearnedScorer(model.double(), dtype=torch.float64, rollout_steps=20, **kw)
               for name, kw in (("plain", {}), ("closest", {"tie_break": "closest"}),
                                ("geodesic", {"terminal": "geodesic"}),
                               ("geodesic_tie", {"tie_break": "geodesic"}))}
    for scorer in scorers.values():
        scorer.step = teleport
    scores = {name: scorer(plans, ctx)[0] for name, scorer in scorers.items()}
    reached = scores["plain"][2]
    assert scores["plain"][:2].tolist() == [0.0, 0.0] and reached >= 1  # only the third arrives
    assert scores["closest"][1] > scores["closest"][0]  # 1.6 from the goal, across the wall
    geodesic = scores["geodesic"]
    assert geodesic[0] > geodesic[1]  # 2.0 along the arm against ~4.6 round the wall
    # 180 steps after the rollout, less the path to the goal radius at 0.05 a step
    assert abs(geodesic[0] - (180 - (2.0 - 0.5) / 0.05)) < 2.0
    assert geodesic[2] == reached + 180  # at the goal: every step after the rollout counts
    # the tie-break on the same map: the nearest approach along the arms, not across the wall
    tie = scores["geodesic_tie"]
    assert tie[0] > tie[1] and reached < tie[2] < reached + 1  # a return is never outranked
    assert abs(tie[0] - 0.5 * np.exp(-2.0)) < 0.01
    with pytest.raises(ConfigError, match="^eval.planner.scorer.terminal: applies to "
                       "eval.planner.scorer.rollout=horizon only, not "
                       "eval.planner.scorer.rollout=episode"):
        ScorerConfig(kind="learned", dynamics="d.safetensors", terminal="geodesic").validate()
    with pytest.raises(ValueError, match="terminal='geodesic' needs a dynamics model"):
        LearnedScorer(teleport, terminal="geodesic")
    with pytest.raises(ValueError, match="tie_break='geodesic' needs a dynamics model"):
        LearnedScorer(teleport, tie_break="geodesic")


def test_contact_levels_average_each_candidates_scores_over_its_learned_walls():
    """With contact_levels, every candidate is scored against the wall at each level and the
    scores are averaged: the same as the mean of one scorer per level, in one batch."""
    torch.manual_seed(0)
    model = DynamicsEnsemble(4, 2, members=2, hidden=(8,))
    x, y = torch.meshgrid(torch.arange(0.6, 3.4, 0.02), torch.arange(0.6, 3.4, 0.02), indexing="ij")
    free = torch.as_tensor(is_free(get_maze("umaze"), torch.stack([x, y], -1).numpy()))
    model.fit_support(torch.stack([x[free], y[free]], -1), cell=0.05)
    model = model.double()
    states, obs, goals = candidates()
    ctx = ScoreContext(obs=obs, goal=goals, rows=np.zeros(3, int), steps_left=np.full(3, 80))
    levels = (0.2, 0.5, 0.8)
    one = [LearnedScorer(model, contact="smooth", contact_level=v, tie_break="closest")(states, ctx)
           for v in levels]
    together = LearnedScorer(model, contact="smooth", contact_levels=levels,
                             tie_break="closest")(states, ctx)
    np.testing.assert_allclose(together, np.mean(one, 0), rtol=0, atol=1e-9)
    assert together.shape == (3, 6) and not np.allclose(one[0], one[2])  # the walls differ
    with pytest.raises(ValueError, match="contact_levels needs a dynamics model with contact='smooth'"):
        LearnedScorer(model, contact="axis", contact_levels=(0.5,))
    with pytest.raises(ValueError, match="fill_holes needs a dynamics model with contact='smooth'"):
        LearnedScorer(model, contact="axis", fill_holes=1.0)
    with pytest.raises(ConfigError, match="^eval.planner.scorer.contact_levels: replaces contact_level"):
        ScorerConfig(kind="learned", dynamics="d.safetensors", contact="smooth",
                     contact_level=0.1, contact_levels=[0.2, 0.4]).validate()
    with pytest.raises(ValueError, match=r"contact_levels must be in \(0, 1\)"):
        LearnedScorer(model, contact="smooth", contact_levels=(0.5, 1.0))
    axis = "applies to eval.planner.scorer.contact=smooth only, not eval.planner.scorer.contact=axis"
    for key, value, contact, why in (("contact_levels", [0.5], "axis", axis),
                                     ("contact_levels", [], "smooth", "must be a non-empty list"),
                                     ("fill_holes", -1.0, "smooth", "must be >= 0"),
                                     ("fill_holes", 0.5, "axis", axis)):
        with pytest.raises(ConfigError, match=f"^eval.planner.scorer.{key}: {why}"):
            ScorerConfig(kind="learned", dynamics="d.safetensors", contact=contact,
                         **{key: value}).validate()
    ScorerConfig(kind="learned", dynamics="d.safetensors", contact="smooth",
                 contact_levels=[0.1, 0.5], fill_holes=1.0).validate()


@pytest.fixture(scope="module")
def dynamics_file(tmp_path_factory):
    torch.manual_seed(0)
    model = DynamicsEnsemble(4, 2, members=2, hidden=(8,))
    return save_dynamics(tmp_path_factory.mktemp("dyn") / "umaze.safetensors", model,
                         {"maze": "umaze"})


def test_registered_unprivileged_knowing_nothing_and_refusing_another_maze(dynamics_file):
    scorer = build_scorer("learned", "umaze", dynamics=str(dynamics_file), uncertainty_weight=0.5)
    assert isinstance(scorer, LearnedScorer) and scorer.privileged is False
    assert scorer.knowledge == "none" and scorer.uncertainty_weight == 0.5
    plans, obs, goals = candidates()
    scores = scorer(plans.astype(np.float32), ScoreContext(obs=obs, goal=goals, rows=np.zeros(3, int)))
    assert scores.shape == (3, 6) and np.isfinite(scores).all()
    from vdiff.planning.build import _scorer

    limited = PlannerConfig(scorer=ScorerConfig(kind="learned", dynamics=str(dynamics_file),
                                                rollout="horizon"))
    assert _scorer(limited, "umaze", horizon=32).rollout_steps == 31
    unlimited = PlannerConfig(scorer=ScorerConfig(kind="learned", dynamics=str(dynamics_file)))
    assert _scorer(unlimited, "umaze", horizon=32).rollout_steps is None
    smooth = build_scorer("learned", "umaze", dynamics=str(dynamics_file), contact="smooth",
                          contact_sigma=1.0)
    assert smooth.step.keywords == {"contact": "smooth", "contact_sigma": 1.0, "contact_level": 0.5,
                                    "holes": 0.0}
    wider = build_scorer("learned", "umaze", dynamics=str(dynamics_file), contact="smooth",
                         contact_level=0.1)
    assert wider.step.keywords["contact_level"] == 0.1
    with pytest.raises(ValueError, match=r"contact_level must be in \(0, 1\)"):
        build_scorer("learned", "umaze", dynamics=str(dynamics_file), contact="smooth",
                     contact_level=1.0)
    with pytest.raises(ValueError, match="contact must be one of"):
        build_scorer("learned", "umaze", dynamics=str(dynamics_file), contact="bounce")
    with pytest.raises(ValueError, match="learned on 'umaze', planning in 'medium'"):
        build_scorer("learned", "medium", dynamics=str(dynamics_file))
    with pytest.raises(FileNotFoundError, match="no such dynamics model file"):
        build_scorer("learned", "umaze", dynamics="nowhere.safetensors")
    with pytest.raises(ValueError, match="needs a dynamics model"):
        build_scorer("learned", "umaze")


def test_config_needs_the_model_file_and_a_non_negative_weight():
    with pytest.raises(ConfigError, match="^eval.planner.scorer.dynamics: the learned scorer needs"):
        PlannerConfig(scorer=ScorerConfig(kind="learned")).validate()
    with pytest.raises(ConfigError, match="^eval.planner.scorer.uncertainty_weight"):
        ScorerConfig(kind="learned", dynamics="m.safetensors", uncertainty_weight=-1).validate()
    assert ScorerConfig(kind="learned", dynamics="m.safetensors").validate().dynamics
    with pytest.raises(ConfigError, match="^eval.planner.scorer.contact: applies to "
                                          "eval.planner.scorer.kind=learned only"):
        ScorerConfig(kind="model", contact="smooth").validate()
    # it rolls out like the model scorer, so it may stop after H - 1 steps (rollout=horizon);
    # from row 0 of every plan (the seed's defect) is the model / sim scorers' only
    horizon = ScorerConfig(kind="learned", dynamics="m.safetensors", rollout="horizon")
    assert horizon.validate().rollout == "horizon"
    with pytest.raises(ConfigError, match=r"^eval.planner.scorer.rollout_from: applies to "
                                          r"eval.planner.scorer.kind=model\|sim only, not "
                                          r"eval.planner.scorer.kind=learned"):
        ScorerConfig(kind="learned", dynamics="m.safetensors", rollout_from="start").validate()
    with pytest.raises(ConfigError, match="^eval.planner.scorer.contact_level: applies to "
                                          "eval.planner.scorer.contact=smooth only"):
        ScorerConfig(kind="learned", dynamics="m.safetensors", contact_level=0.1).validate()
    with pytest.raises(ConfigError, match=r"^eval.planner.scorer.contact_level: must be in \(0, 1\)"):
        ScorerConfig(kind="learned", dynamics="m.safetensors", contact="smooth",
                     contact_level=0).validate()
    with pytest.raises(ConfigError, match="^eval.planner.scorer.contact_sigma: must be > 0"):
        ScorerConfig(kind="learned", dynamics="m.safetensors", contact="smooth",
                     contact_sigma=0).validate()


def test_mppi_preset_plans_with_the_learned_scorer(dynamics_file, tmp_path, capsys):
    from vdiff.config import config_to_dict, load_config
    from vdiff.data.normalizers import LimitsNormalizer
    from vdiff.training.system import DiffuserSystem

    torch.manual_seed(0)
    cfg = load_config(["budget=smoke", "diffusion.n_timesteps=4", "maze.horizon=16"])
    lo = np.array([-1.0, -1.0, 0.4, 0.5, -5.0, -5.0])
    norm = LimitsNormalizer(6).fit(np.stack([lo, -lo + np.array([0, 0, 3.6, 3.7, 0, 0])]))
    system = DiffuserSystem.from_run_config(cfg, 2, 4, norm)
    ckpt = tmp_path / "tiny.ckpt"
    torch.save({"state_dict": system.state_dict(), "global_step": 0,
                "vdiff": {"config": config_to_dict(cfg), "action_dim": 2, "obs_dim": 4,
                          "normalizer": "limits", "commit": "test"}}, ckpt)
    common = ["eval", str(ckpt), "planner=mppi", "--episodes", "1", "eval.planner.k=2", "--json"]
    assert main([*common, "eval.planner.scorer.kind=learned", f"eval.planner.scorer.dynamics={dynamics_file}"]) == 0
    import json

    out = json.loads(capsys.readouterr().out)
    assert out["privileged"] is False and out["planner_settings"]["scorer"]["kind"] == "learned"
    assert out["planner_settings"]["scorer"]["dynamics"] == str(dynamics_file)
    assert out["plan_stats"]["episode_plans"] >= 2  # it replanned, so it scored
    for extra, message in (([f"eval.planner.scorer.dynamics={tmp_path / 'gone.safetensors'}"], "no such dynamics"),
                           ([], "eval.planner.scorer.dynamics: the learned scorer needs")):
        assert main([*common, "eval.planner.scorer.kind=learned", *extra]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and "\n" not in err
