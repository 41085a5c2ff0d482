"""Rollouts of batched policies on Maze2D and D4RL-normalized scores with uncertainty."""

from vdiff.evaluation.runner import EvalResult, episode_seeds, evaluate
from vdiff.evaluation.scores import (
    normalized_score,
    standard_error,
    summarize,
    summarize_runs,
    summarize_seeds,
)

__all__ = [
    "EvalResult",
    "episode_seeds",
    "evaluate",
    "normalized_score",
    "standard_error",
    "summarize",
    "summarize_runs",
    "summarize_seeds",
]
