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
from vdiff.config.schema import (
    ROLLOUT_SCORERS,
    ConfigError,
    EvalConfig,
    PlannerConfig,
    omit_neutral,
)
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

#: ``eval.planner.dynamics`` as a preset writes it (conf/planner/vdiff.yaml, learned.yaml)
#: and the planner grid's rows: no file but the released dynamics model of the evaluated
#: model's budget and maze, so that one preset serves every maze and budget. Filled in where
#: that model is known (``on_model``; the table and the grid with their own releases folder).
RELEASED_DYNAMICS = "{dynamics}"


def released_dynamics(planner: PlannerConfig, budget: str, maze: str,
                      releases: str | Path = RELEASES, *, present: bool = False) -> PlannerConfig:
    """``planner`` with ``RELEASED_DYNAMICS`` replaced by ``releases/<budget>/<maze>/``'s
    dynamics model (``checkpoints.dynamics_release``); any other planner unchanged.
    ``present``: a file that is not there is refused in one line (before any work)."""
    if planner.dynamics != RELEASED_DYNAMICS:
        return planner
    path = dynamics_release(budget, maze, releases)
    if present and not path.is_file():
        raise ConfigError(f"eval.planner.dynamics: {planner.name} plans with the released "
                          f"dynamics model of budget {budget}, maze {maze}: no {path} here (run "
                          "from the repository's root, or give eval.planner.dynamics=PATH)")
    return replace(planner, dynamics=str(path))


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
    replanning = build_replanning(p.replan, bundle.horizon, p.replan_every, p.num_segments)
    warm = WarmStart(p.warm_start) if p.warm_start > 0 and p.replan != Replanning.none else None
    generator = torch.Generator(device=planner.device).manual_seed(seed)
    # the task's time limit (Read.episode_length): the dataset cannot tell it, its expert
    # reaches every goal well within it
    return PlannerPolicy(planner, mppi, replanning, warm, generator=generator,
                         keep_history=keep_history,
                         episode_steps=get_maze(bundle.cfg.maze.name).max_episode_steps,
                         keep_previous=scored and p.keep_previous, cold_stall=p.cold_stall,
                         arrival_fractions=p.arrival_fractions,
                         subgoals=_subgoals(p, bundle.cfg.maze.name))


def _scored(p: PlannerConfig) -> bool:
    """Whether plans are scored: several candidates, or the followed plan kept beside a new one."""
    return p.k > 1 or (p.keep_previous and p.replan != Replanning.none)


#: The class each scorer name builds (``build_scorer``), whose ``reads`` it declares.
SCORER_TYPES: dict[str, type] = {ScorerName.plan: PlanScorer, ScorerName.model: ModelScorer,
                                 ScorerName.sim: SimScorer, ScorerName.learned: LearnedScorer}


def declared_reads(p: PlannerConfig) -> frozenset[Read]:
    """What a policy built from ``p`` reads (its ``PlannerPolicy.reads``), from the
    declarations of the parts ``build_policy`` gives it, without building them (no model
    file is read): the table's columns and stored results are checked against it."""
    scorer = SCORER_TYPES[p.scorer] if _scored(p) else None
    normalized = D4RLNormalized if scorer is not None and p.score == ScoreScale.normalized else None
    subgoals = GeodesicSubgoals if _has_subgoals(p) else None
    # build_policy always gives the policy the episode's length, which its scorer sees
    length = {Read.episode_length} if scorer is not None else set()
    return PlannerPolicy.READS | length | union(scorer, normalized, subgoals)


def declared_knowledge(p: PlannerConfig) -> Knowledge:
    """The label of ``declared_reads(p)``."""
    return knowledge(declared_reads(p))


def _has_subgoals(p: PlannerConfig) -> bool:
    return p.subgoal != Subgoal.none or p.waypoint != Waypoint.none


def _subgoals(p: PlannerConfig, maze: str) -> GeodesicSubgoals | None:
    """The subgoals ``p.subgoal`` and waypoints ``p.waypoint`` name, on the learned map the
    scorer walls with."""
    if not _has_subgoals(p):
        return None
    who = f"subgoal={p.subgoal}" if p.subgoal != Subgoal.none else f"waypoint={p.waypoint}"
    model = load_learned_dynamics(maze, p.dynamics, who=who)
    return GeodesicSubgoals(model, reach=p.subgoal_reach, sigma=p.contact_sigma,
                            level=p.contact_level, holes=p.fill_holes,
                            heading=p.subgoal == Subgoal.geodesic, sight=p.waypoint == Waypoint.sight)


def _scorer(p: PlannerConfig, maze: str, horizon: int) -> Scorer:
    """The scorer ``p`` names, with its rollout settings (model / sim) and score scale."""
    kwargs: dict[str, Any] = {}
    if p.scorer == ScorerName.learned:
        kwargs = {"dynamics": p.dynamics, "uncertainty_weight": p.uncertainty_weight,
                  "tie_break": p.tie_break, "terminal": p.terminal, "contact": p.contact,
                  "contact_sigma": p.contact_sigma, "contact_level": p.contact_level,
                  "contact_levels": p.contact_levels, "fill_holes": p.fill_holes,
                  "rollout_steps": horizon - 1 if p.rollout == Rollout.horizon else None}
    if p.scorer in ROLLOUT_SCORERS:
        kwargs = {"rollout_steps": horizon - 1 if p.rollout == Rollout.horizon else None,
                  "from_start": p.rollout_from == RolloutFrom.start}
    scorer = build_scorer(p.scorer, maze, **kwargs)
    return D4RLNormalized(scorer, maze) if p.score == ScoreScale.normalized else scorer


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
