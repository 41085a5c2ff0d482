"""MPPI: softmax weights, combiners, and K = 1 reducing exactly to Diffuser's open loop."""

import math

import numpy as np
import pytest
import torch

from vdiff.evaluation.runner import evaluate
from vdiff.planning import (
    COMBINERS,
    MPPI,
    OpenLoopPlannerPolicy,
    PlannerPolicy,
    PlanScorer,
    ScoreContext,
    softmax_weights,
)

SCORES = np.array([[1.0, 3.0, 2.0, -4.0], [10.0, 10.0, 0.0, 5.0]])


def test_softmax_weights_sum_to_one_and_match_the_formula():
    w = softmax_weights(SCORES, temperature=2.0)
    np.testing.assert_allclose(w.sum(1), 1.0, atol=1e-12)
    e = np.exp(SCORES[0] / 2.0)
    np.testing.assert_allclose(w[0], e / e.sum(), atol=1e-12)
    # a shift of all scores changes nothing; huge scores do not overflow
    np.testing.assert_allclose(softmax_weights(SCORES + 1e6, 2.0), w, atol=1e-12)
    assert np.isfinite(softmax_weights(SCORES * 1e300, 1.0)).all()


def test_temperature_limits_select_the_best_and_uniform():
    for cold in (0.0, 1e-6):
        w = softmax_weights(SCORES, cold)
        np.testing.assert_allclose(w[0], [0, 1, 0, 0], atol=1e-12)
        np.testing.assert_allclose(w[1], [0.5, 0.5, 0, 0], atol=1e-12)  # tie: shared
    for hot in (math.inf, 1e12):
        np.testing.assert_allclose(softmax_weights(SCORES, hot), 0.25, atol=1e-9)
    with pytest.raises(ValueError, match="temperature"):
        softmax_weights(SCORES, -1.0)
    with pytest.raises(ValueError, match="finite"):
        softmax_weights(np.array([[np.nan, 1.0]]), 1.0)


def test_combiners():
    rng = np.random.default_rng(0)
    plans = rng.normal(size=(2, 4, 5, 6))  # [N, K, H, D]
    w = softmax_weights(SCORES, 1.0)
    mean, chosen = COMBINERS["mean"](plans, w, rng)
    np.testing.assert_allclose(mean[1], sum(w[1, j] * plans[1, j] for j in range(4)), atol=1e-12)
    assert chosen.tolist() == [-1, -1]
    best, chosen = COMBINERS["select"](plans, w, rng)
    assert chosen.tolist() == [1, 0]
    np.testing.assert_array_equal(best[0], plans[0, 1])
    # sample: frequencies follow the weights
    w2 = np.tile([[0.1, 0.2, 0.0, 0.7]], (4000, 1))
    _, picks = COMBINERS["sample"](np.zeros((4000, 4, 1, 1)), w2, rng)
    np.testing.assert_allclose(np.bincount(picks, minlength=4) / 4000, w2[0], atol=0.03)


def test_mppi_scores_and_selects_and_k1_skips_scoring():
    calls = []

    def scorer(states, ctx):
        calls.append(states.shape)
        return states[..., -2, 0]  # the x of the second-to-last row, for a known answer

    scorer.reads = frozenset()
    cands = np.zeros((2, 3, 4, 6))
    cands[..., 2, 2] = [[0.0, 5.0, 1.0], [2.0, 0.0, -1.0]]  # state x at row 2
    ctx = ScoreContext(np.zeros((2, 4)), np.zeros((2, 2)), np.zeros(2, int))
    d = MPPI(scorer, k=3, temperature=0.0, combine="select").choose(cands, ctx, action_dim=2)
    assert calls == [(2, 3, 4, 4)] and d.chosen.tolist() == [1, 0]
    np.testing.assert_allclose(d.weights.sum(1), 1.0)
    single = MPPI(scorer, k=1).choose(cands[:, :1], ctx, action_dim=2)
    assert len(calls) == 1  # K = 1: nothing to score
    np.testing.assert_array_equal(single.plans, cands[:, 0])
    with pytest.raises(ValueError, match="needs a scorer"):
        MPPI(None, k=2)
    with pytest.raises(ValueError, match="combine"):
        MPPI(scorer, k=2, combine="median")


def test_k1_mppi_is_exactly_open_loop_diffuser(tiny_unet_planner):
    planner = tiny_unet_planner
    open_loop = OpenLoopPlannerPolicy(planner, generator=torch.Generator().manual_seed(5))
    mppi = PlannerPolicy(planner, MPPI(PlanScorer("umaze"), k=1),
                         generator=torch.Generator().manual_seed(5))
    a = evaluate(open_loop, "umaze", episodes=3, seed=4, progress=False, record_paths=True)
    b = evaluate(mppi, "umaze", episodes=3, seed=4, progress=False, record_paths=True)
    np.testing.assert_array_equal(open_loop.plans, mppi.plans)
    np.testing.assert_array_equal(a.paths, b.paths)
    np.testing.assert_array_equal(a.returns, b.returns)
    assert mppi.stats.sample_calls == 1 and mppi.stats.trajectories == 3


def test_select_breaks_ties_toward_the_preferred_candidate():
    rng = np.random.default_rng(0)
    plans = rng.normal(size=(3, 4, 2, 3))
    w = softmax_weights(np.array([[2.0, 5.0, 5.0, 5.0], [9.0, 1.0, 1.0, 1.0],
                                  [0.0, 0.0, 0.0, 0.0]]), 1.0)
    _, chosen = COMBINERS["select"](plans, w, rng)
    assert chosen.tolist() == [1, 0, 0]  # without a preference: the first best
    best, chosen = COMBINERS["select"](plans, w, rng, prefer=3)
    assert chosen.tolist() == [3, 0, 3]  # tied best: the preferred one; a better one wins
    np.testing.assert_array_equal(best[0], plans[0, 3])
    np.testing.assert_array_equal(best[1], plans[1, 0])
