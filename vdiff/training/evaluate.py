"""Evaluate a trained system in the real environment, one code path for the training
callback, ``vdiff eval`` and the sweeps: the planner ``eval.planner`` describes (Diffuser's
open loop by default; MPPI, replanning and warm starts by config)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vdiff import __version__
from vdiff.config.identity import training_config, training_hash
from vdiff.config.loading import differences
from vdiff.config.schema import (
    ROLLOUT_SCORERS,
    ConfigError,
    EvalConfig,
    PlannerConfig,
    omit_neutral,
)
from vdiff.envs.maps import get_maze
from vdiff.evaluation.runner import evaluate
from vdiff.evaluation.scores import summarize_seeds
from vdiff.planning.mppi import MPPI, Decision
from vdiff.planning.planner import Planner
from vdiff.planning.policy import PlannerPolicy
from vdiff.planning.replanning import WarmStart, build_replanning
from vdiff.planning.scorers import D4RLNormalized, Knowledge, Scorer, build_scorer
from vdiff.training.checkpoint import git_commit
from vdiff.training.loading import load_system
from vdiff.training.system import DiffuserSystem


@dataclass
class EvalReport:
    """What one evaluation measured, and what produced it."""

    summary: dict[str, Any]
    returns: list[float]
    successes: list[bool]
    wall_seconds: float
    meta: dict[str, Any] = field(default_factory=dict)
    paths: Any = None  # [N, T, 2] visited positions, when kept
    plans: Any = None  # [N, P, H, D] the followed plans (P decisions), when kept
    plan_steps: Any = None  # [P] the episode step of each decision, when kept
    goals: Any = None  # [N, 2]

    @property
    def knowledge(self) -> Knowledge:
        """What choosing plans used beyond the dataset and the goal (`KNOWLEDGE`)."""
        return self.meta["knowledge"]

    @property
    def privileged(self) -> bool:
        return self.knowledge == "simulator"

    def to_json(self) -> dict[str, Any]:
        return {**self.meta, **{k: _plain(v) for k, v in self.summary.items()},
                "wall_seconds": round(self.wall_seconds, 2),
                "returns": [float(r) for r in self.returns]}

    def figure(self, title: str = ""):
        if self.plans is None:
            return None
        from vdiff.planning.plotting import plot_plans

        action_dim = self.meta.get("action_dim", 2)
        return plot_plans(self.meta["maze"], self.plans[..., action_dim:], rollouts=self.paths,
                          goals=self.goals, title=title)


def _plain(value: Any) -> Any:
    try:
        return value.item()
    except AttributeError:
        return value


def build_planner(system: DiffuserSystem, eval_cfg: EvalConfig | None = None) -> Planner:
    eval_cfg = eval_cfg or system.cfg.eval
    return Planner(system.diffusion, system.model, system.normalizer, horizon=system.horizon,
                   action_dim=system.action_dim, obs_dim=system.obs_dim,
                   sampling_steps=eval_cfg.sampling_steps, sampler=eval_cfg.sampler,
                   device=str(system.device))


def build_policy(system: DiffuserSystem, eval_cfg: EvalConfig | None = None, seed: int = 0,
                 keep_history: bool = False) -> PlannerPolicy:
    """The policy ``eval_cfg.planner`` describes (validated first), sampling with a
    generator seeded by ``seed`` so that an evaluation repeats."""
    eval_cfg = (eval_cfg or system.cfg.eval).validate(system.cfg.diffusion.n_timesteps)
    p = eval_cfg.planner
    planner = build_planner(system, eval_cfg)
    scored = p.k > 1 or (p.keep_previous and p.replan != "none")
    scorer = _scorer(p, system.cfg.maze.name, system.horizon) if scored else None
    mppi = MPPI(scorer, k=p.k, temperature=p.temperature, combine=p.combine, seed=seed)
    replanning = build_replanning(p.replan, system.horizon, p.replan_every, p.num_segments)
    warm = WarmStart(p.warm_start) if p.warm_start > 0 and p.replan != "none" else None
    generator = torch.Generator(device=planner.device).manual_seed(seed)
    return PlannerPolicy(planner, mppi, replanning, warm, generator=generator,
                         keep_history=keep_history,
                         episode_steps=get_maze(system.cfg.maze.name).max_episode_steps,
                         keep_previous=scored and p.keep_previous,
                         arrival_fractions=p.arrival_fractions)


def _scorer(p: PlannerConfig, maze: str, horizon: int) -> Scorer:
    """The scorer ``p`` names, with its rollout settings (model / sim) and score scale."""
    kwargs: dict[str, Any] = {}
    if p.scorer == "learned":
        kwargs = {"dynamics": p.dynamics, "uncertainty_weight": p.uncertainty_weight}
    if p.scorer in ROLLOUT_SCORERS:
        kwargs = {"rollout_steps": horizon - 1 if p.rollout == "horizon" else None,
                  "from_start": p.rollout_from == "start"}
    scorer = build_scorer(p.scorer, maze, **kwargs)
    return D4RLNormalized(scorer, maze) if p.score == "normalized" else scorer


def planner_meta(policy: PlannerPolicy, eval_cfg: EvalConfig) -> dict[str, Any]:
    """The planner settings a result must carry: ``knowledge``, what choosing plans used
    beyond the dataset and the goal, and ``privileged`` when that was the simulator."""
    return {"planner": eval_cfg.planner.name, "planner_settings": omit_neutral(asdict(eval_cfg.planner), "eval.planner"),
            "sampling_steps": eval_cfg.sampling_steps, "sampler": eval_cfg.sampler,
            "replan_every": getattr(policy.replanning, "every", None),
            "knowledge": policy.knowledge, "privileged": policy.privileged}


def evaluate_system(system: DiffuserSystem, episodes: int, seed: int = 0, task: str = "single",
                    progress: bool = True, eval_cfg: EvalConfig | None = None,
                    keep_paths: bool = False, num_envs: int | None = None) -> EvalReport:
    """Roll the configured planner out (default: Diffuser's open loop) over ``episodes``
    episodes, ``num_envs`` at a time (default: all together); every planning call plans all
    episodes due at once. Plans are kept (``keep_paths``) only when one round plays them all."""
    eval_cfg = eval_cfg or system.cfg.eval
    maze = system.cfg.maze.name
    one_round = num_envs is None or num_envs >= episodes
    policy = build_policy(system, eval_cfg, seed=seed, keep_history=keep_paths and one_round)
    start = time.perf_counter()
    result = evaluate(policy, maze, episodes=episodes, seed=seed, task=task, progress=progress,
                      record_paths=keep_paths, num_envs=num_envs)
    wall = time.perf_counter() - start
    decisions = episodes * get_maze(maze).max_episode_steps  # one env action per episode
    meta = {
        "maze": maze, "env_id": get_maze(maze).env_id, "task": task, "episodes": episodes,
        "eval_seed": seed, "num_envs": min(num_envs or episodes, episodes),
        **planner_meta(policy, eval_cfg),
        "decisions_per_second": round(decisions / wall, 2), "plan_stats": policy.stats.to_dict(),
        "vdiff_version": __version__, "commit": git_commit(), "train_seed": system.cfg.seed,
        "action_dim": system.action_dim, "config": system.hparams["config"],
    }
    return EvalReport(summary=dict(result.summary), returns=list(result.returns),
                      successes=list(result.success), wall_seconds=wall, meta=meta,
                      paths=result.paths, plans=policy.plan_history() if policy.keep_history else None,
                      plan_steps=[step for step, _, _ in policy.history] if policy.keep_history else None,
                      goals=result.goals)


def evaluate_checkpoint(path: str | Path, episodes: int = 100, seed: int = 0,
                        task: str = "single", progress: bool = True,
                        eval_cfg: EvalConfig | None = None,
                        keep_paths: bool = False, num_envs: int | None = None,
                        system: DiffuserSystem | None = None) -> EvalReport:
    """Evaluate the checkpoint at ``path`` (``system``: it, loaded already)."""
    system = load_system(path) if system is None else system
    report = evaluate_system(system, episodes=episodes, seed=seed, task=task, progress=progress,
                             eval_cfg=eval_cfg, keep_paths=keep_paths, num_envs=num_envs)
    report.meta["checkpoint"] = str(path)
    report.meta["checkpoint_step"] = system.checkpoint_meta.get("global_step")
    report.meta["checkpoint_commit"] = system.checkpoint_meta.get("commit")
    return report


def plan_decision(system: DiffuserSystem, start, goal, eval_cfg: EvalConfig | None = None,
                  seed: int = 0) -> tuple[Decision, Knowledge]:
    """One MPPI decision from `start` ((x, y) at rest or (x, y, vx, vy)) to `goal` (x, y)
    -> (the Decision over ``eval_cfg.planner.k`` candidates, the planner's knowledge). The `sim` scorer
    rolls the candidates out from an env reset to `start`."""
    from vdiff.envs.maze2d import Maze2DEnv

    policy = build_policy(system, eval_cfg, seed=seed, keep_history=True)
    env = Maze2DEnv(system.cfg.maze.name)
    obs, _ = env.reset(options={"start": tuple(start), "goal": tuple(goal)})
    policy.bind_envs([env])
    policy.reset(obs[None], np.asarray(goal, dtype=np.float64)[None])
    return policy.history[0][2], policy.knowledge


def one_model(systems: Sequence[tuple[str | Path, DiffuserSystem]]) -> str:
    """The model, ``training_hash`` less the seed, of checkpoints to be pooled as training
    seeds of one model; a ConfigError names the first that is not a seed of the first's
    model: a model of another maze, or the training settings in which it differs."""
    if not systems:
        raise ValueError("one_model needs at least one checkpoint")
    first_path, first = systems[0]
    reference = training_config(first.cfg)
    reference.pop("seed", None)
    for path, system in systems[1:]:
        mazes = first.cfg.maze.name, system.cfg.maze.name
        if mazes[0] != mazes[1]:
            raise ConfigError(f"{first_path} is a {mazes[0]} model and {path} a {mazes[1]} "
                              "one: only training seeds of one model are pooled")
        other = training_config(system.cfg)
        other.pop("seed", None)
        keys = [key for key, _, _ in differences(reference, other)]
        if keys:
            shown = ", ".join(keys[:6]) + (", ..." if len(keys) > 6 else "")
            raise ConfigError(f"{first_path} and {path} are not training seeds of one model "
                              f"(their training configs differ in {shown}): only training "
                              "seeds of one model are pooled")
    return training_hash(first.cfg, seed=False)


def pool_seeds(reports: list[EvalReport]) -> dict[str, Any]:
    """One JSON over several training seeds (checkpoints) evaluated alike: the mean of the
    per-seed scores with the standard error between seeds (`summarize_seeds`), the pooled
    numbers beside, the first report's settings, and each seed's own summary."""
    if not reports:
        raise ValueError("pool_seeds needs at least one report")
    first = reports[0].to_json()
    if len(reports) == 1:
        return first
    per_seed = [r.to_json() for r in reports]
    keys = ("checkpoint", "train_seed", "score_mean", "score_se", "return_mean",
            "success_rate", "decisions_per_second", "returns")
    pooled = summarize_seeds([r.returns for r in reports], first["maze"])
    dps = [d["decisions_per_second"] for d in per_seed]
    return {**{k: v for k, v in first.items() if k not in keys}, **pooled,
            "decisions_per_second": round(sum(dps) / len(dps), 2),
            "wall_seconds": round(sum(r.wall_seconds for r in reports), 2),
            "per_seed": [{k: d.get(k) for k in keys} for d in per_seed]}
