"""MPPI over candidate plans: score K plans per episode, weight them, combine them.

The paper samples K candidate trajectories from the diffusion model, scores each, turns
the scores into weights w = softmax(score / temperature) and follows the weighted mean
trajectory. The mean of two routes on either side of a wall runs through the wall, so
`select` (the best-weighted candidate) and `sample` (one candidate drawn by weight) are
offered beside it. Scorers live in `vdiff.planning.scorers`; sampling the candidates is
the caller's (one batched `Planner` call for N episodes x K candidates).

K = 1 is plain Diffuser: the one candidate is followed as it is, nothing is scored.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vdiff.planning.scorers import ScoreContext, Scorer

# (plans [N, K, H, D], weights [N, K], rng, prefer) -> (plan [N, H, D], chosen [N])
Combiner = Callable[..., tuple[np.ndarray, np.ndarray]]


def softmax_weights(scores, temperature: float) -> np.ndarray:
    """Weights [N, K] = softmax(scores [N, K] / temperature) over the K candidates.

    temperature = 0 is the limit: equal weight on the best candidates (one, without ties);
    temperature = inf is uniform. Computed after subtracting each row's max, so any score
    scale is safe.
    """
    scores = np.asarray(scores, dtype=np.float64)
    if scores.ndim != 2 or scores.shape[1] < 1:
        raise ValueError(f"scores must be [N, K >= 1], got {scores.shape}")
    if not temperature >= 0:
        raise ValueError(f"temperature must be >= 0, got {temperature}")
    if not np.isfinite(scores).all():
        raise ValueError("scores must be finite")
    shifted = scores - scores.max(axis=1, keepdims=True)  # [N, K], max 0
    if temperature == 0:
        w = (shifted == 0).astype(np.float64)
    elif math.isinf(temperature):
        w = np.ones_like(shifted)
    else:
        w = np.exp(shifted / temperature)
    return w / w.sum(axis=1, keepdims=True)


def combine_mean(plans: np.ndarray, weights: np.ndarray, rng: np.random.Generator,
                 prefer: int | None = None):
    """The paper's combination: the weighted mean trajectory; chosen = -1 (none)."""
    mean = np.einsum("nk,nk...->n...", weights, plans)  # [N, H, D]
    return mean, np.full(len(plans), -1, dtype=np.int64)


def combine_select(plans: np.ndarray, weights: np.ndarray, rng: np.random.Generator,
                   prefer: int | None = None):
    """The candidate of largest weight (the best score). Ties go to candidate `prefer` when
    it is among the best (the plan being followed: a replan switches only to a better
    plan), else to the first of them."""
    chosen = weights.argmax(axis=1)  # [N]
    if prefer is not None:
        tied = weights[:, prefer] == weights.max(axis=1)  # equal scores give equal weights
        chosen = np.where(tied, prefer, chosen)
    return plans[np.arange(len(plans)), chosen], chosen


def combine_sample(plans: np.ndarray, weights: np.ndarray, rng: np.random.Generator,
                   prefer: int | None = None):
    """One candidate drawn with probability = its weight (MPPI as a posterior sample)."""
    cdf = np.cumsum(weights, axis=1)  # [N, K]
    u = rng.random((len(plans), 1)) * cdf[:, -1:]
    chosen = np.minimum((u >= cdf).sum(axis=1), weights.shape[1] - 1)  # [N]
    return plans[np.arange(len(plans)), chosen], chosen


COMBINERS: dict[str, Combiner] = {
    "mean": combine_mean,
    "select": combine_select,
    "sample": combine_sample,
}


@dataclass
class Decision:
    """One MPPI decision for N episodes over K candidates (raw `[action, state]` rows)."""

    plans: np.ndarray  # [N, H, D] what the controller follows
    candidates: np.ndarray  # [N, K, H, D]
    scores: np.ndarray  # [N, K]
    weights: np.ndarray  # [N, K], rows sum to 1
    chosen: np.ndarray  # [N] int, the followed candidate; -1 for a weighted mean


class MPPI:
    """Score K candidate plans per episode and combine them by their softmax weights.

    scorer: a `Scorer` (see `vdiff.planning.scorers.SCORERS`); None is allowed for k = 1.
    k: candidates per episode; temperature: of the softmax, in the scorer's units (>= 0).
    combine: a name in `COMBINERS`. seed: of the generator `sample` draws with.
    """

    def __init__(
        self,
        scorer: Scorer | None,
        k: int = 16,
        temperature: float = 1.0,
        combine: str = "mean",
        seed: int = 0,
    ) -> None:
        if k < 1:
            raise ValueError(f"k must be >= 1, got {k}")
        if combine not in COMBINERS:
            raise ValueError(f"unknown combine {combine!r}; choose one of {sorted(COMBINERS)}")
        if scorer is None and k > 1:
            raise ValueError("MPPI with k > 1 needs a scorer")
        if not temperature >= 0:
            raise ValueError(f"temperature must be >= 0, got {temperature}")
        self.scorer = scorer
        self.k = int(k)
        self.temperature = float(temperature)
        self.combine = combine
        self.rng = np.random.default_rng(seed)

    def choose(self, candidates: np.ndarray, ctx: ScoreContext, action_dim: int,
               prefer: int | None = None) -> Decision:
        """candidates [N, K, H, D] -> the Decision; the scorer sees the states [N, K, H, S].
        prefer: the candidate that wins ties under `select` (the plan being followed)."""
        candidates = np.asarray(candidates, dtype=np.float64)
        if candidates.ndim != 4:
            raise ValueError(f"candidates must be [N, K, H, D], got {candidates.shape}")
        n, k = candidates.shape[:2]  # k may exceed self.k by the kept previous plan
        if k == 1:  # plain Diffuser: follow the one plan, exactly as sampled
            ones = np.ones((n, 1))
            return Decision(candidates[:, 0].copy(), candidates, np.zeros((n, 1)), ones,
                            np.zeros(n, dtype=np.int64))
        scores = np.asarray(self.scorer(candidates[..., action_dim:], ctx), dtype=np.float64)
        if scores.shape != (n, k):
            raise ValueError(f"scorer returned {scores.shape}, expected ({n}, {k})")
        weights = softmax_weights(scores, self.temperature)
        plans, chosen = COMBINERS[self.combine](candidates, weights, self.rng, prefer=prefer)
        return Decision(plans, candidates, scores, weights, chosen)
