"""What one evaluation of a trained planner measured, and what produced it (``EvalReport``);
the one evaluation path of ``vdiff eval``, ``vdiff train``'s callback and final evaluation,
the sweeps and the table (``evaluate_planner``); pooling training seeds of one model."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vdiff import __version__
from vdiff.config.choices import privileged
from vdiff.config.identity import training_config, training_hash
from vdiff.config.loading import differences
from vdiff.config.schema import ConfigError, EvalConfig
from vdiff.envs.maps import get_maze
from vdiff.evaluation.runner import evaluate
from vdiff.evaluation.scores import summarize_seeds
from vdiff.planning.build import build_policy, on_model, planner_meta
from vdiff.planning.bundle import PlannerBundle, load_planner
from vdiff.planning.scorers import Knowledge
from vdiff.provenance import git_commit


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
        return privileged(self.knowledge)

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


def evaluate_planner(bundle: PlannerBundle, episodes: int, seed: int = 0, task: str = "single",
                     progress: bool = True, eval_cfg: EvalConfig | None = None,
                     keep_paths: bool = False, num_envs: int | None = None) -> EvalReport:
    """Roll the configured planner out (default: Diffuser's open loop) over ``episodes``
    episodes, ``num_envs`` at a time (default: all together); every planning call plans all
    episodes due at once. Plans are kept (``keep_paths``) only when one round plays them all."""
    eval_cfg = on_model(eval_cfg or bundle.cfg.eval, bundle)  # the results name the file
    maze = bundle.cfg.maze.name
    one_round = num_envs is None or num_envs >= episodes
    policy = build_policy(bundle, eval_cfg, seed=seed, keep_history=keep_paths and one_round)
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
        "vdiff_version": __version__, "commit": git_commit(), "train_seed": bundle.cfg.seed,
        "action_dim": bundle.action_dim, "config": bundle.config,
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
                        bundle: PlannerBundle | None = None) -> EvalReport:
    """Evaluate the checkpoint or released model at ``path`` (``bundle``: it, loaded already)."""
    bundle = load_planner(path) if bundle is None else bundle
    report = evaluate_planner(bundle, episodes=episodes, seed=seed, task=task, progress=progress,
                              eval_cfg=eval_cfg, keep_paths=keep_paths, num_envs=num_envs)
    report.meta["checkpoint"] = str(path)
    report.meta["checkpoint_step"] = bundle.meta.get("global_step")
    report.meta["checkpoint_commit"] = bundle.meta.get("commit")
    return report


def one_model(bundles: Sequence[tuple[str | Path, PlannerBundle]]) -> str:
    """The model, ``training_hash`` less the seed, of checkpoints to be pooled as training
    seeds of one model; a ConfigError names the first that is not a seed of the first's
    model: a model of another maze, or the training settings in which it differs."""
    if not bundles:
        raise ValueError("one_model needs at least one checkpoint")
    first_path, first = bundles[0]
    reference = training_config(first.cfg)
    reference.pop("seed", None)
    for path, bundle in bundles[1:]:
        mazes = first.cfg.maze.name, bundle.cfg.maze.name
        if mazes[0] != mazes[1]:
            raise ConfigError(f"{first_path} is a {mazes[0]} model and {path} a {mazes[1]} "
                              "one: only training seeds of one model are pooled")
        other = training_config(bundle.cfg)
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
