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
