"""Normalized scores with D4RL's reference returns, and their uncertainty.

D4RL normalizes a return R as (R - ref_min) / (ref_max - ref_min) (its
`get_normalized_score`, here without the factor 100: 1.0 = D4RL's expert, as in the
paper's Table I). D4RL's maze2d ref_max comes from an expert whose controller is reused
across episodes and fails about half of them, so a planner that reaches the goal reliably
scores well above 1.0 (see results/reference_scores.md).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vdiff.envs.maps import MazeSpec, get_maze, normalized_score


def _spec(spec: MazeSpec | str) -> MazeSpec:
    return get_maze(spec) if isinstance(spec, str) else spec


def standard_error(values: np.ndarray | Sequence[float]) -> float:
    """Standard error of the mean (sample std with ddof=1 over sqrt(n)); 0 for one value."""
    values = np.asarray(values, dtype=np.float64)
    if values.size < 2:
        return 0.0
    return float(values.std(ddof=1) / np.sqrt(values.size))


def summarize(returns: np.ndarray | Sequence[float], spec: MazeSpec | str) -> dict[str, float]:
    """Mean and standard error of the returns and scores over episodes, and the success
    rate (an episode succeeds when it is within 0.5 of the goal at least once: return > 0)."""
    returns = np.asarray(returns, dtype=np.float64)
    if returns.size == 0:
        raise ValueError("summarize needs at least one episode return")
    scores = normalized_score(returns, spec)
    return {
        "return_mean": float(returns.mean()),
        "return_se": standard_error(returns),
        "score_mean": float(scores.mean()),
        "score_se": standard_error(scores),
        "success_rate": float(np.mean(returns > 0)),
        "episodes": int(returns.size),
    }


def summarize_seeds(
    returns_per_seed: Sequence[np.ndarray | Sequence[float]], spec: MazeSpec | str
) -> dict[str, float]:
    """Summary over several training seeds: the mean of the per-seed mean scores, with the
    standard error *between* seeds (the uncertainty a reader of a table cares about), and
    the pooled per-episode numbers next to it."""
    if len(returns_per_seed) == 0:
        raise ValueError("summarize_seeds needs at least one seed")
    per_seed = [summarize(r, spec) for r in returns_per_seed]
    seed_scores = np.array([s["score_mean"] for s in per_seed])
    seed_returns = np.array([s["return_mean"] for s in per_seed])
    pooled = summarize(np.concatenate([np.asarray(r, float) for r in returns_per_seed]), spec)
    return {
        "episode_se": episode_se(returns_per_seed, spec),
        "score_mean": float(seed_scores.mean()),
        "score_se": standard_error(seed_scores),
        "return_mean": float(seed_returns.mean()),
        "return_se": standard_error(seed_returns),
        "success_rate": pooled["success_rate"],
        "pooled_score_se": pooled["score_se"],
        "seeds": len(per_seed),
        "episodes": pooled["episodes"],
    }


def episode_se(returns_per_seed: Sequence[np.ndarray | Sequence[float]],
               spec: MazeSpec | str) -> float | None:
    """The SE of a cell's score over its episodes: of the per-episode mean over seeds, when
    every seed played the same episodes (same count; a table's seeds share the evaluation
    seed's starts), else of the pooled episodes. The SE between seeds says how much another
    training would move the score; this one how much other starts would: an episode that is
    hard for one seed is hard for all, so it does not shrink with more seeds."""
    arrays = [np.asarray(r, dtype=np.float64) for r in returns_per_seed]
    if {a.size for a in arrays} == {arrays[0].size}:
        per_episode = np.mean([normalized_score(a, spec) for a in arrays], axis=0)
    else:
        per_episode = np.concatenate([normalized_score(a, spec) for a in arrays])
    return standard_error(per_episode)


def summarize_runs(
    returns_per_seed: Sequence[np.ndarray | Sequence[float]], spec: MazeSpec | str
) -> dict[str, float]:
    """A table cell over one or more training seeds: `summarize_seeds` (SE between seeds)
    when there are several, else `summarize` (SE over episodes); ``se_over`` says which,
    ``seeds`` how many."""
    if len(returns_per_seed) > 1:
        return {**summarize_seeds(returns_per_seed, spec), "se_over": "seeds"}
    if len(returns_per_seed) == 0:
        raise ValueError("summarize_runs needs at least one seed")
    one = summarize(returns_per_seed[0], spec)
    return {**one, "seeds": 1, "se_over": "episodes", "episode_se": one["score_se"]}
