"""What a planner reads is what its parts declare: the dataset-only planners (the `learned`
and `vdiff` presets, Diffuser's open loop) plan the same with the maze layouts, the point
mass's equations and the simulator made unavailable to them, and a planner that reads one
of those fails under the same block. The episodes themselves step in the true simulator,
outside the block: it holds only while the planner is built and asked for actions."""

from __future__ import annotations

import dataclasses
from contextlib import contextmanager

import numpy as np
import pytest
import torch

from vdiff.config import config_to_dict, load_config
from vdiff.config.knowledge import LABEL, Read
from vdiff.data.generate import rollout_stream
from vdiff.data.normalizers import LimitsNormalizer
from vdiff.dynamics.io import save_dynamics
from vdiff.envs import maps, pointmass
from vdiff.envs.batch import EnvBatch
from vdiff.models.dynamics import DynamicsEnsemble
from vdiff.planning.build import build_policy, declared_reads
from vdiff.planning.bundle import PlannerBundle

TINY = ["budget=smoke", "diffusion.n_timesteps=4", "maze.horizon=16"]
STEPS = 33  # the first plan and one replan (the presets replan every 32 steps)
EPISODE = 40  # the task's episode length here: the scorers roll out to it (seconds, not minutes)
#: what a dataset-only planner may not read, and what stands for it under the block
FORBIDDEN = {Read.maze_layout: "the maze layout", Read.point_mass: "the point-mass equations",
             Read.simulator: "the simulator"}


class Blocked(RuntimeError):
    pass


class Unreadable:
    """Stands in for what the planner may not read: any use of it raises ``Blocked``."""

    def __init__(self, what: str) -> None:
        self.what = what

    def _refuse(self, *args, **kwargs):
        raise Blocked(f"the planner read {object.__getattribute__(self, 'what')}")

    __getattr__ = __len__ = __iter__ = __getitem__ = __array__ = _refuse


@contextmanager
def blocked(monkeypatch, *items: Read):
    """``items`` unavailable while the block holds: every maze's wall grid (its layout, which
    its walls, free cells and paths are made from), the point mass's constants (no
    ``PointMassLimits`` can be made), the episodes' simulators (what ``bind_envs`` hands)."""
    with monkeypatch.context() as m:
        if Read.maze_layout in items:
            for name, spec in maps.MAZES.items():
                m.setitem(maps.MAZES, name, dataclasses.replace(
                    spec, layout=Unreadable(FORBIDDEN[Read.maze_layout])))
        if Read.point_mass in items:
            m.setattr(pointmass.PointMassLimits, "__init__",
                      Unreadable(FORBIDDEN[Read.point_mass])._refuse)
        yield Unreadable(FORBIDDEN[Read.simulator]) if Read.simulator in items else None


def tiny_bundle(maze: str) -> PlannerBundle:
    torch.manual_seed(0)
    cfg = load_config([*TINY, f"maze={maze}"])
    lo = np.array([-1.0, -1.0, 0.4, 0.5, -5.0, -5.0])
    normalizer = LimitsNormalizer(6).fit(np.stack([lo, -lo + np.array([0, 0, 6.6, 9.7, 0, 0])]))
    return PlannerBundle(config_to_dict(cfg), 2, 4, normalizer).eval()


@pytest.fixture(autouse=True)
def short_episodes(monkeypatch):
    for name, spec in maps.MAZES.items():
        monkeypatch.setitem(maps.MAZES, name, dataclasses.replace(spec, max_episode_steps=EPISODE))


@pytest.fixture(scope="module")
def dynamics(tmp_path_factory):
    """maze -> a tiny untrained dynamics model whose learned map is a short generated
    dataset's visited grid (as `vdiff dynamics train` fits it)."""
    out = {}
    for maze in ("umaze", "medium"):
        obs = torch.as_tensor(rollout_stream(maze, 3000, seed=0)["observations"])
        torch.manual_seed(0)
        model = DynamicsEnsemble(4, 2, members=2, hidden=(8,))
        model.fit_normalization(obs[:-1], torch.zeros(len(obs) - 1, 2), obs[1:])
        model.fit_support(obs[:, :2], 0.05)
        out[maze] = save_dynamics(tmp_path_factory.mktemp("dyn") / f"{maze}.safetensors", model,
                                  {"maze": maze})
    return out


def plans(maze: str, preset: str, dynamics, block=None):
    """(plans [N, P, H, D], scores of every decision, reads) of ``preset`` over ``STEPS`` steps
    of two episodes, the planner built and asked under ``block`` (a context manager yielding the
    simulator's stand-in, or None), the episodes stepped by the simulator outside it."""
    bundle = tiny_bundle(maze)
    extra = [f"eval.planner.scorer.dynamics={dynamics}"] if dynamics else []
    eval_cfg = load_config([*TINY, f"maze={maze}", f"planner={preset}", *extra]).eval
    batch = EnvBatch(maze, n=2)
    obs, goal = batch.reset([0, 1])
    with block() if block else nullblock() as simulator:
        policy = build_policy(bundle, eval_cfg, seed=0, keep_history=True)
        assert policy.reads == declared_reads(eval_cfg.planner)  # declared as built
        policy.bind_envs(batch.envs if simulator is None else [simulator] * 2)
        policy.reset(obs, goal)
    for _ in range(STEPS):
        with block() if block else nullblock():
            actions = policy.act(obs)
        obs, _ = batch.step(actions)
    return policy.plan_history(), [d.scores for _, _, d in policy.history], policy.reads


@contextmanager
def nullblock():
    yield None


@pytest.mark.parametrize("maze, preset", [("umaze", "open_loop"), ("umaze", "vdiff"),
                                          ("umaze", "learned"), ("medium", "learned")])
def test_dataset_only_planners_plan_the_same_without_the_map_equations_and_simulator(
        monkeypatch, dynamics, maze, preset):
    file = dynamics[maze] if preset != "open_loop" else None
    seen, seen_scores, reads = plans(maze, preset, file)
    blind, blind_scores, _ = plans(maze, preset, file,
                                   block=lambda: blocked(monkeypatch, *FORBIDDEN))
    assert seen.shape[1] == (1 if preset == "open_loop" else 2)  # the first plan, a replan
    np.testing.assert_array_equal(blind, seen)
    for a, b in zip(blind_scores, seen_scores, strict=True):
        np.testing.assert_array_equal(a, b)
    assert not reads & set(FORBIDDEN) and {LABEL[r] for r in reads} == {"none"}


@pytest.mark.parametrize("preset, item", [("mppi", Read.point_mass), ("mppi", Read.maze_layout),
                                          ("paper", Read.simulator)])
def test_a_planner_that_reads_what_is_blocked_fails(monkeypatch, preset, item):
    """The block is no formality: the `model` scorer's planner (its equations, its map) and
    the paper's (the simulator) fail under it, whichever of the three is blocked."""
    with pytest.raises(Blocked, match=FORBIDDEN[item]):
        plans("umaze", preset, None, block=lambda: blocked(monkeypatch, item))


def test_the_declared_scorer_is_the_one_built(dynamics):
    """``declared_reads`` asks each scorer name's class: the class ``build_scorer`` builds."""
    from vdiff.planning.build import SCORER_TYPES
    from vdiff.planning.scorers import SCORERS, build_scorer

    assert set(SCORER_TYPES) == set(SCORERS)
    for name, cls in SCORER_TYPES.items():
        kwargs = {"dynamics": str(dynamics["umaze"])} if name == "learned" else {}
        assert type(build_scorer(name, "umaze", **kwargs)) is cls
