import math

import pytest

from vdiff.config import ConfigError, load_config
from vdiff.training.system import lr_factor


def test_warmup_is_linear_then_constant():
    assert lr_factor(0, 100, 1000) == pytest.approx(0.01)
    assert lr_factor(49, 100, 1000) == pytest.approx(0.5)
    assert [lr_factor(s, 100, 1000) for s in (99, 100, 999, 5000)] == [1.0] * 4
    assert lr_factor(0, 0, 1000) == 1.0  # no warm-up


def test_cosine_decays_to_the_floor_at_max_steps_and_stays():
    f = [lr_factor(s, 100, 1100, "cosine", 0.1) for s in range(0, 1300)]
    assert f[100] == pytest.approx(1.0)
    assert f[600] == pytest.approx(0.1 + 0.9 * 0.5)  # half way: the mean of 1 and the floor
    assert f[1100] == pytest.approx(0.1) and f[1299] == pytest.approx(0.1)
    after = f[100:1101]
    assert all(a >= b for a, b in zip(after, after[1:], strict=False))  # monotone
    assert math.isclose(min(f), 0.01)  # the first warm-up step is the smallest


def test_cpu_budget_uses_cosine_and_bad_values_fail_by_name():
    cfg = load_config([])
    assert cfg.train.lr_schedule == "cosine" and 0 < cfg.train.min_lr_ratio < 1
    with pytest.raises(ConfigError, match="train.lr_schedule"):
        (load_config(["train.lr_schedule=linear"]))
    with pytest.raises(ConfigError, match="train.min_lr_ratio"):
        (load_config(["train.min_lr_ratio=1.5"]))
