"""The policy an ``EvalConfig`` describes, built on a trained planner (``PlannerBundle``):
Diffuser's open loop by default; MPPI over K candidates, replanning and warm starts by
config. One construction for ``vdiff eval``, ``vdiff plan``, the training callback, the
sweeps and the table."""

from __future__ import annotations

import statistics
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vdiff.checkpoints import RELEASES, dynamics_release
from vdiff.config.choices import Replanning, Rollout, RolloutFrom, ScoreScale, Subgoal, Waypoint
from vdiff.config.choices import Scorer as ScorerName
from vdiff.config.knowledge import Read, knowledge, union
from vdiff.config.planner import ROLLOUT_SCORERS, PlannerConfig
from vdiff.config.schema import ConfigError, EvalConfig, omit_neutral
from vdiff.envs.maps import get_maze
from vdiff.planning.bundle import PlannerBundle
from vdiff.planning.learned import GeodesicSubgoals, LearnedScorer, load_learned_dynamics
from vdiff.planning.mppi import MPPI, Decision
from vdiff.planning.planner import Planner
from vdiff.planning.policy import PlannerPolicy
from vdiff.planning.replanning import WarmStart, build_replanning
from vdiff.planning.scorers import (
    D4RLNormalized,
    Knowledge,
    ModelScorer,
    PlanScorer,
    Scorer,
    SimScorer,
    build_scorer,
)

#: ``eval.planner.scorer.dynamics`` as a preset writes it (conf/planner/vdiff.yaml, learned.yaml)
#: and the planner grid's rows: no file but the released dynamics model of the evaluated
#: model's budget and maze, so that one preset serves every maze and budget. Filled in where
#: that model is known (``on_model``; the table and the grid with their own releases folder).
RELEASED_DYNAMICS = "{dynamics}"


def released_dynamics(planner: PlannerConfig, budget: str, maze: str,
                      releases: str | Path = RELEASES, *, present: bool = False) -> PlannerConfig:
    """``planner`` with ``RELEASED_DYNAMICS`` replaced by ``releases/<budget>/<maze>/``'s
    dynamics model (``checkpoints.dynamics_release``); any other planner unchanged.
    ``present``: a file that is not there is refused in one line (before any work)."""
    if planner.scorer.dynamics != RELEASED_DYNAMICS:
        return planner
    path = dynamics_release(budget, maze, releases)
    if present and not path.is_file():
        raise ConfigError(f"eval.planner.scorer.dynamics: {planner.name} plans with the released "
                          f"dynamics model of budget {budget}, maze {maze}: no {path} here (run "
                          "from the repository's root, or give eval.planner.scorer.dynamics=PATH)")
    return replace(planner, scorer=replace(planner.scorer, dynamics=str(path)))


def on_model(eval_cfg: EvalConfig, bundle: PlannerBundle) -> EvalConfig:
    """``eval_cfg`` as it evaluates ``bundle``: a preset's ``{dynamics}`` is the released
    dynamics model of the bundle's budget and maze (under ./releases)."""
    planner = released_dynamics(eval_cfg.planner, bundle.cfg.budget.name, bundle.cfg.maze.name)
    return eval_cfg if planner is eval_cfg.planner else replace(eval_cfg, planner=planner)


def build_planner(bundle: PlannerBundle, eval_cfg: EvalConfig | None = None) -> Planner:
    eval_cfg = eval_cfg or bundle.cfg.eval
    return Planner(bundle.diffusion, bundle.model, bundle.normalizer, horizon=bundle.horizon,
                   action_dim=bundle.action_dim, obs_dim=bundle.obs_dim,
                   sampling_steps=eval_cfg.cold_steps(bundle.cfg.diffusion.n_timesteps),
                   sampler=eval_cfg.sampler,
                   device=str(bundle.device))


def build_policy(bundle: PlannerBundle, eval_cfg: EvalConfig | None = None, seed: int = 0,
                 keep_history: bool = False) -> PlannerPolicy:
    """The policy ``eval_cfg.planner`` describes (``on_model``, validated first), sampling
    with a generator seeded by ``seed`` so that an evaluation repeats."""
    eval_cfg = on_model(eval_cfg or bundle.cfg.eval, bundle).validate(bundle.cfg.diffusion.n_timesteps)
    p = eval_cfg.planner
    planner = build_planner(bundle, eval_cfg)
    scored = _scored(p)
    scorer = _scorer(p, bundle.cfg.maze.name, bundle.horizon) if scored else None
    mppi = MPPI(scorer, k=p.k, temperature=p.temperature, combine=p.combine, seed=seed)
    r = p.replan
    replanning = build_replanning(r.kind, bundle.horizon, r.every, r.num_segments)
    warm = WarmStart(r.warm_start) if r.warm_start > 0 and r.kind != Replanning.none else None
    generator = torch.Generator(device=planner.device).manual_seed(seed)
    # the task's time limit (Read.episode_length): the dataset cannot tell it, its expert
    # reaches every goal well within it
    return PlannerPolicy(planner, mppi, replanning, warm, generator=generator,
                         keep_history=keep_history,
                         episode_steps=get_maze(bundle.cfg.maze.name).max_episode_steps,
                         keep_previous=scored and r.keep_previous, cold_stall=r.cold_stall,
                         arrival_fractions=p.goals.arrival_fractions,
                         subgoals=_subgoals(p, bundle.cfg.maze.name))


def _scored(p: PlannerConfig) -> bool:
    """Whether plans are scored: several candidates, or the followed plan kept beside a new one."""
    return p.k > 1 or (p.replan.keep_previous and p.replan.kind != Replanning.none)


#: The class each scorer name builds (``build_scorer``), whose ``reads`` it declares.
SCORER_TYPES: dict[str, type] = {ScorerName.plan: PlanScorer, ScorerName.model: ModelScorer,
                                 ScorerName.sim: SimScorer, ScorerName.learned: LearnedScorer}


def declared_reads(p: PlannerConfig) -> frozenset[Read]:
    """What a policy built from ``p`` reads (its ``PlannerPolicy.reads``), from the
    declarations of the parts ``build_policy`` gives it, without building them (no model
    file is read): the table's columns and stored results are checked against it."""
    scorer = SCORER_TYPES[p.scorer.kind] if _scored(p) else None
    normalized = D4RLNormalized if scorer is not None and p.scorer.score == ScoreScale.normalized \
        else None
    subgoals = GeodesicSubgoals if p.goals.on_map else None
    # build_policy always gives the policy the episode's length, which its scorer sees
    length = {Read.episode_length} if scorer is not None else set()
    return PlannerPolicy.READS | length | union(scorer, normalized, subgoals)


def declared_knowledge(p: PlannerConfig) -> Knowledge:
    """The label of ``declared_reads(p)``."""
    return knowledge(declared_reads(p))


def _subgoals(p: PlannerConfig, maze: str) -> GeodesicSubgoals | None:
    """The subgoals ``p.goals.subgoal`` and waypoints ``p.goals.waypoint`` name, on the
    learned map the scorer walls with."""
    g, s = p.goals, p.scorer
    if not g.on_map:
        return None
    who = f"subgoal={g.subgoal}" if g.subgoal != Subgoal.none else f"waypoint={g.waypoint}"
    model = load_learned_dynamics(maze, s.dynamics, who=who)
    return GeodesicSubgoals(model, reach=g.reach, sigma=s.contact_sigma,
                            level=s.contact_level, holes=s.fill_holes,
                            heading=g.subgoal == Subgoal.geodesic, sight=g.waypoint == Waypoint.sight)


def _scorer(p: PlannerConfig, maze: str, horizon: int) -> Scorer:
    """The scorer ``p.scorer`` names, with its rollout settings and score scale."""
    s = p.scorer
    kwargs: dict[str, Any] = {}
    if s.kind == ScorerName.learned:
        kwargs = {"dynamics": s.dynamics, "uncertainty_weight": s.uncertainty_weight,
                  "tie_break": s.tie_break, "terminal": s.terminal, "contact": s.contact,
                  "contact_sigma": s.contact_sigma, "contact_level": s.contact_level,
                  "contact_levels": s.contact_levels, "fill_holes": s.fill_holes,
                  "rollout_steps": horizon - 1 if s.rollout == Rollout.horizon else None}
    if s.kind in ROLLOUT_SCORERS:
        kwargs = {"rollout_steps": horizon - 1 if s.rollout == Rollout.horizon else None,
                  "from_start": s.rollout_from == RolloutFrom.start}
    scorer = build_scorer(s.kind, maze, **kwargs)
    return D4RLNormalized(scorer, maze) if s.score == ScoreScale.normalized else scorer


def planner_meta(policy: PlannerPolicy, eval_cfg: EvalConfig) -> dict[str, Any]:
    """The planner settings a result must carry: ``reads``, what choosing actions read,
    ``knowledge``, their label, and ``privileged`` when that was the simulator."""
    return {"planner": eval_cfg.planner.name,
            "planner_settings": omit_neutral(asdict(eval_cfg.planner), "eval.planner"),
            "sampling_steps": policy.planner.sampling_steps, "sampler": eval_cfg.sampler,
            "replan_every": getattr(policy.replanning, "every", None),
            "reads": sorted(policy.reads), "knowledge": policy.knowledge,
            "privileged": policy.privileged}


def plan_decision(bundle: PlannerBundle, start, goal, eval_cfg: EvalConfig | None = None,
                  seed: int = 0) -> tuple[Decision, Knowledge]:
    """One MPPI decision from `start` ((x, y) at rest or (x, y, vx, vy)) to `goal` (x, y)
    -> (the Decision over ``eval_cfg.planner.k`` candidates, the planner's knowledge). The `sim` scorer
    rolls the candidates out from an env reset to `start`."""
    from vdiff.envs.maze2d import Maze2DEnv

    policy = build_policy(bundle, eval_cfg, seed=seed, keep_history=True)
    env = Maze2DEnv(bundle.cfg.maze.name)
    obs, _ = env.reset(options={"start": tuple(start), "goal": tuple(goal)})
    policy.bind_envs([env])
    policy.reset(obs[None], np.asarray(goal, dtype=np.float64)[None])
    return policy.history[0][2], policy.knowledge


def decision_seconds(bundle: PlannerBundle, eval_cfg: EvalConfig, reps: int = 5,
                     seed: int = 0) -> float:
    """Median wall seconds of one planning decision (sample the K candidates, score and
    combine them) for one episode, from a reset of the maze, after one warm-up decision."""
    from vdiff.envs.maze2d import Maze2DEnv

    if reps < 1:
        raise ValueError(f"reps must be >= 1, got {reps}")
    policy = build_policy(bundle, eval_cfg, seed=seed)
    env = Maze2DEnv(bundle.cfg.maze.name)
    obs, _ = env.reset(seed=seed)
    goal = np.asarray(env.unwrapped.goal, dtype=np.float64)[None]
    policy.bind_envs([env])
    times = []
    for _ in range(reps + 1):
        start = time.perf_counter()
        policy.reset(obs[None], goal)
        times.append(time.perf_counter() - start)
    return statistics.median(times[1:])
