"""Normalized scores and their uncertainty."""

import numpy as np
import pytest

from vdiff.envs.maps import MAZES
from vdiff.evaluation.scores import normalized_score, standard_error, summarize, summarize_seeds


def test_normalized_score_uses_d4rl_references():
    for name, (rmin, rmax) in {
        "umaze": (23.85, 161.86),
        "medium": (13.13, 277.39),
        "large": (6.7, 273.99),
    }.items():
        np.testing.assert_allclose(normalized_score([rmin, rmax], name), [0.0, 1.0])
        mid = (rmin + rmax) / 2
        assert normalized_score([mid], MAZES[name])[0] == pytest.approx(0.5)
    # the fresh expert's ~214 on U-Maze is ~1.38 (why planners score above 1.0)
    assert normalized_score([214.0], "umaze")[0] == pytest.approx((214 - 23.85) / 138.01)


def test_standard_error():
    assert standard_error([1.0, 2.0, 3.0, 4.0]) == pytest.approx(np.std([1, 2, 3, 4], ddof=1) / 2)
    assert standard_error([5.0]) == 0.0


def test_summarize():
    returns = np.array([0.0, 0.0, 100.0, 200.0])
    s = summarize(returns, "umaze")
    assert s["return_mean"] == 75.0
    assert s["return_se"] == pytest.approx(np.std(returns, ddof=1) / 2)
    assert s["score_mean"] == pytest.approx((75.0 - 23.85) / (161.86 - 23.85))
    assert s["score_se"] == pytest.approx(s["return_se"] / (161.86 - 23.85))
    assert s["success_rate"] == 0.5
    assert s["episodes"] == 4
    with pytest.raises(ValueError):
        summarize([], "umaze")


def test_summarize_seeds_reports_between_seed_error():
    per_seed = [np.full(10, 100.0), np.full(10, 150.0), np.full(10, 200.0)]
    s = summarize_seeds(per_seed, "umaze")
    scores = normalized_score([100.0, 150.0, 200.0], "umaze")
    assert s["score_mean"] == pytest.approx(scores.mean())
    assert s["score_se"] == pytest.approx(np.std(scores, ddof=1) / np.sqrt(3))
    assert s["seeds"] == 3 and s["episodes"] == 30 and s["success_rate"] == 1.0


def test_summarize_seeds_means_seed_means_not_pooled_episodes():
    """Unequal episode counts and varied returns (U-Maze refs 23.85 / 161.86, range 138.01):
    seed A [0, 100] has mean return 50, score 26.15 / 138.01 = 0.189479; seed B
    [50, 150, 200, 250] has mean 162.5, score 138.65 / 138.01 = 1.004637. The pooled mean
    (750 / 6 = 125, score 0.732918) weighs B double and is not the table's number."""
    s = summarize_seeds([[0.0, 100.0], [50.0, 150.0, 200.0, 250.0]], "umaze")
    assert s["score_mean"] == pytest.approx(0.5970582, abs=1e-7)  # (0.189479 + 1.004637) / 2
    assert s["score_mean"] != pytest.approx(0.732918, abs=1e-3)  # not the pooled mean
    assert s["return_mean"] == pytest.approx(106.25)  # (50 + 162.5) / 2, not 125
    # between seeds, n = 2: SE = |a - b| / 2
    assert s["score_se"] == pytest.approx(0.4075792, abs=1e-7)  # 112.5 / 138.01 / 2
    assert s["return_se"] == pytest.approx(56.25)
    # pooled over the 6 episodes: deviations from 125 are +-125, +-75, +-25, so the sample
    # variance is 43750 / 5 = 8750 and SE = sqrt(8750 / 6) / 138.01
    assert s["pooled_score_se"] == pytest.approx(0.2767055, abs=1e-7)
    assert s["success_rate"] == pytest.approx(5 / 6)  # pooled: one 0 in six, not (1/2 + 1) / 2
    assert s["seeds"] == 2 and s["episodes"] == 6


def test_summarize_runs_uses_the_between_seed_error_only_with_several_seeds():
    from vdiff.evaluation.scores import summarize_runs

    one = summarize_runs([[23.85, 161.86]], "umaze")  # scores 0 and 1
    assert one["se_over"] == "episodes" and one["seeds"] == 1
    assert one["score_mean"] == pytest.approx(0.5) and one["score_se"] == pytest.approx(0.5)
    two = summarize_runs([[161.86, 161.86], [23.85, 23.85]], "umaze")  # seed means 1 and 0
    assert two["se_over"] == "seeds" and two["seeds"] == 2
    assert two["score_mean"] == pytest.approx(0.5) and two["score_se"] == pytest.approx(0.5)
    with pytest.raises(ValueError):
        summarize_runs([], "umaze")


def test_the_episode_se_of_seeds_on_the_same_starts_does_not_shrink_with_seeds():
    """Three seeds that score every episode alike (episode e: 150 or 50 in turn) differ
    between seeds by nothing, so the SE between seeds is 0, while the score still rests on
    ten starts: the SE over episodes is that of one seed's ten returns."""
    from vdiff.evaluation.scores import episode_se, summarize_runs

    one = np.array([150.0, 50.0] * 5)
    s = summarize_runs([one, one, one], "umaze")
    alone = summarize(one, "umaze")
    assert s["score_se"] == 0.0
    assert s["episode_se"] == pytest.approx(alone["score_se"]) and alone["score_se"] > 0.1
    # the pooled SE of 30 episodes would pretend the starts were three times as many
    assert s["pooled_score_se"] == pytest.approx(alone["score_se"] * np.sqrt(9 / 29))
    # seeds that differ on one episode only: the per-episode mean over seeds
    two = one.copy()
    two[0] = 0.0
    scores = normalized_score(np.vstack([one, two]), "umaze").mean(axis=0)
    assert episode_se([one, two], "umaze") == pytest.approx(scores.std(ddof=1) / np.sqrt(10))
    # a single seed: the SE over episodes is its own
    assert summarize_runs([one], "umaze")["episode_se"] == pytest.approx(alone["score_se"])
