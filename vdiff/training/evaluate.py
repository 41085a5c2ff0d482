"""Evaluate a trained system in the real environment, one code path for the training
callback, ``vdiff eval`` and the sweeps (Diffuser's open-loop protocol by default)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vdiff import __version__
from vdiff.config.schema import EvalConfig
from vdiff.envs.maps import get_maze
from vdiff.evaluation.runner import evaluate
from vdiff.planning.planner import Planner
from vdiff.planning.policy import OpenLoopPlannerPolicy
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
    plans: Any = None  # [N, H, D] the plans, when kept
    goals: Any = None  # [N, 2]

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


def evaluate_system(system: DiffuserSystem, episodes: int, seed: int = 0, task: str = "single",
                    progress: bool = True, eval_cfg: EvalConfig | None = None,
                    keep_paths: bool = False) -> EvalReport:
    """Open loop (Diffuser's protocol): one plan per episode, all episodes planned in one batch."""
    maze = system.cfg.maze.name
    policy = OpenLoopPlannerPolicy(build_planner(system, eval_cfg))
    start = time.perf_counter()
    result = evaluate(policy, maze, episodes=episodes, seed=seed, task=task, progress=progress,
                      record_paths=keep_paths)
    wall = time.perf_counter() - start
    meta = {
        "maze": maze, "env_id": get_maze(maze).env_id, "task": task, "episodes": episodes,
        "eval_seed": seed, "planner": "open_loop", "vdiff_version": __version__,
        "commit": git_commit(), "train_seed": system.cfg.seed,
        "action_dim": system.action_dim, "config": system.hparams["config"],
    }
    return EvalReport(summary=dict(result.summary), returns=list(result.returns),
                      successes=list(result.success), wall_seconds=wall, meta=meta,
                      paths=result.paths, plans=policy.plans if keep_paths else None,
                      goals=result.goals)


def evaluate_checkpoint(path: str | Path, episodes: int = 100, seed: int = 0,
                        task: str = "single", progress: bool = True,
                        eval_cfg: EvalConfig | None = None) -> EvalReport:
    system = load_system(path)
    report = evaluate_system(system, episodes=episodes, seed=seed, task=task, progress=progress,
                             eval_cfg=eval_cfg)
    report.meta["checkpoint"] = str(path)
    report.meta["checkpoint_step"] = system.checkpoint_meta.get("global_step")
    report.meta["checkpoint_commit"] = system.checkpoint_meta.get("commit")
    return report
