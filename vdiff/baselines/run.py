"""``run_baseline(cfg) -> result``: train where needed, evaluate, write the result.

One entry point for the CLI and scripts. A run lives in the planners' layout,
``runs/<maze>/<name>-<budget>/seed<k>/``: ``config.yaml``, ``checkpoints/last.pt`` and
``tensorboard/`` (CQL / IQL), and ``eval.json``, the JSON of ``vdiff eval``
(``EvalReport.to_json``: config, commit, seeds, episodes, wall time, per-episode returns)
plus the baseline's own keys (``baseline``, ``budget``, ``privileged``, training steps).
Evaluation is ``vdiff.evaluation.evaluate`` with the planners' episodes (same seed, same
starts). A rerun trains only what is missing and reuses an ``eval.json`` made with the
same settings from the same checkpoint.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vdiff.atomic import write_text_atomic
from vdiff.baselines.config import (
    BaselineConfig,
    MPPIConfig,
    baseline_config_to_dict,
    baseline_config_to_yaml,
    comparable,
)
from vdiff.config.choices import MPPICost, Task
from vdiff.config.registry import BASELINES
from vdiff.envs.policies import Policy
from vdiff.locks import writer_lock

log = logging.getLogger("vdiff.baselines")

EVAL_FILE = "eval.json"

def paper_score(cfg: BaselineConfig) -> float | None:
    """The paper's score for this row (its Table I, conf/table/paper.yaml), written beside
    ours; None for rows it does not have (dense MPPI, multi task)."""
    if cfg.eval.task != Task.single or (isinstance(cfg, MPPIConfig) and cfg.mppi.cost != MPPICost.sparse):
        return None
    from vdiff.config.table import load_table

    return load_table("paper").column(cfg.name).paper[cfg.maze]


@dataclass
class Prepared:
    """A baseline ready to evaluate: the policy and what the result should record of it."""

    policy: Policy
    meta: dict[str, Any] = field(default_factory=dict)


def run_dir(cfg: BaselineConfig) -> Path:
    return Path(cfg.run_dir) / cfg.run_name


def prepare_mppi(cfg: MPPIConfig, out: Path) -> Prepared:
    from vdiff.baselines.mppi import MPPIPolicy

    return Prepared(MPPIPolicy(cfg.mppi, seed=cfg.seed), {"mppi_cost": cfg.mppi.cost})


def prepare_offline(cfg: BaselineConfig, out: Path) -> Prepared:
    from vdiff.baselines.offline import load_offline_policy, train_offline

    outcome = train_offline(cfg, out)
    policy, ckpt = load_offline_policy(outcome.checkpoint, device=cfg.train.device)
    meta = {
        "checkpoint": str(outcome.checkpoint), "checkpoint_step": int(ckpt["step"]),
        "checkpoint_commit": ckpt["commit"], "train_steps": int(cfg.train.steps),
        "train_finished": outcome.finished, "train_wall_seconds": round(ckpt["elapsed_s"], 2),
    }
    return Prepared(policy, meta)


def prepare(cfg: BaselineConfig, out: Path) -> Prepared:
    """The baseline's policy: trained first (resuming) where the registry says it learns."""
    return (prepare_offline if BASELINES[cfg.name].trains else prepare_mppi)(cfg, out)


def _reusable(path: Path, config: dict[str, Any], meta: dict[str, Any]) -> dict[str, Any] | None:
    """The stored result when it was made with these settings from the same checkpoint."""
    if not path.is_file():
        return None
    try:
        old = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    same_config = comparable(old.get("config", {})) == comparable(config)
    same_ckpt = old.get("checkpoint_step") == meta.get("checkpoint_step")
    return old if same_config and same_ckpt else None


def run_baseline(cfg: BaselineConfig) -> dict[str, Any]:
    """Train (CQL / IQL, resuming), evaluate and write ``eval.json``; returns its content."""
    from vdiff.provenance import git_commit

    git_commit()  # pins the commit this process records to the code it started with
    out = run_dir(cfg)
    with writer_lock(out):  # one writer per run folder: a second run of it is refused
        prepared = prepare(cfg, out)
        write_text_atomic(out / "config.yaml", baseline_config_to_yaml(cfg))
        config = baseline_config_to_dict(cfg)
        result_path = out / EVAL_FILE
        old = _reusable(result_path, config, prepared.meta)
        if old is not None:
            log.info("%s: reusing %s (same settings, same checkpoint)", out, EVAL_FILE)
            return old
        data = evaluate_baseline(cfg, prepared)
        write_text_atomic(result_path, json.dumps(data, indent=2) + "\n")
        return data


def prepare_released(cfg: BaselineConfig, path: str | Path) -> Prepared:
    """A released CQL / IQL policy (``vdiff.release``), ready to evaluate; nothing trains."""
    from vdiff.baselines.offline import load_offline_policy

    policy, ckpt = load_offline_policy(path, device=cfg.train.device)
    return Prepared(policy, {
        "checkpoint": str(path), "checkpoint_step": int(ckpt["step"]),
        "checkpoint_commit": ckpt["commit"], "train_steps": int(cfg.train.steps),
        "train_finished": int(ckpt["step"]) >= int(cfg.train.steps),
        "train_wall_seconds": round(ckpt["elapsed_s"], 2)})


def evaluate_baseline(cfg: BaselineConfig, prepared: Prepared) -> dict[str, Any]:
    """Evaluate a prepared baseline with the planners' episodes -> the ``eval.json`` content."""
    from vdiff import __version__
    from vdiff.envs.maps import get_maze
    from vdiff.evaluation.report import EvalReport
    from vdiff.evaluation.runner import evaluate
    from vdiff.provenance import git_commit

    e = cfg.eval
    result = evaluate(prepared.policy, cfg.maze, episodes=e.episodes, seed=e.seed, task=e.task,
                      num_envs=e.num_envs, progress=e.progress, desc=f"eval {cfg.tag} {cfg.maze}")
    meta = {
        "maze": cfg.maze, "env_id": get_maze(cfg.maze).env_id, "task": e.task,
        "episodes": e.episodes, "eval_seed": e.seed, "planner": cfg.name,
        "vdiff_version": __version__, "commit": git_commit(), "train_seed": cfg.seed,
        "action_dim": 2, "baseline": cfg.name, "budget": cfg.budget,
        # MPPI plans on the true simulator (privileged); CQL and IQL see only the dataset.
        "privileged": cfg.privileged, "knowledge": BASELINES[cfg.name].knows,
        "paper_score": paper_score(cfg), "run_dir": str(run_dir(cfg)),
        **prepared.meta, "config": baseline_config_to_dict(cfg),
    }
    report = EvalReport(summary=dict(result.summary), returns=list(result.returns),
                        successes=list(result.success), wall_seconds=result.wall_time, meta=meta)
    return report.to_json()


def format_result(data: dict[str, Any]) -> str:
    """One line for people, as ``vdiff eval`` prints it."""
    tag = data["planner"] + (" (privileged: true dynamics)" if data.get("privileged") else "")
    paper = f" (paper {data['paper_score']:.3f})" if data.get("paper_score") is not None else ""
    return (f"{data['env_id']} {tag}, {data['budget']} budget, {data['episodes']} episodes: "
            f"return {data['return_mean']:.1f} +- {data['return_se']:.1f}, normalized score "
            f"{data['score_mean']:.3f} +- {data['score_se']:.3f}{paper}, success "
            f"{100 * data['success_rate']:.0f}%, wall {data['wall_seconds']:.1f} s")
