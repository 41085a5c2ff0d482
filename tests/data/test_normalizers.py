"""Normalizers: [-1, 1] limits, Gaussian statistics, round trips to 1e-6, checkpoint state."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vdiff.data.normalizers import (
    GaussianNormalizer,
    LimitsNormalizer,
    build_normalizer,
    normalizer_from_state,
)


@pytest.fixture
def rows() -> np.ndarray:
    """Maze2D-like rows [ax, ay, x, y, vx, vy] with very different ranges per dimension."""
    rng = np.random.default_rng(0)
    return np.concatenate([rng.uniform(-1, 1, (5000, 2)), rng.uniform(0.4, 7.3, (5000, 2)),
                           rng.normal(0, 2.0, (5000, 2)).clip(-5.3, 5.3)], axis=1)


@pytest.mark.parametrize("kind", ["limits", "gaussian"])
def test_round_trip_float64_and_float32(rows: np.ndarray, kind: str) -> None:
    norm = build_normalizer(kind, rows)
    x64 = torch.from_numpy(rows)
    err64 = (norm.unnormalize(norm.normalize(x64)) - x64).abs().max().item()
    assert err64 < 1e-6, err64
    x32 = x64.float()
    err32 = (norm.unnormalize(norm.normalize(x32)) - x32).abs().max().item()
    assert err32 < 1e-6 * max(1.0, x32.abs().max().item()), err32  # float32 resolution at |x| ~ 7
    assert norm.normalize(x32).dtype == torch.float32


def test_limits_map_to_unit_interval(rows: np.ndarray) -> None:
    z = build_normalizer("limits", rows).normalize(torch.from_numpy(rows))
    np.testing.assert_allclose(z.min(0).values.numpy(), -1.0, atol=1e-6)
    np.testing.assert_allclose(z.max(0).values.numpy(), 1.0, atol=1e-6)


def test_gaussian_standardizes(rows: np.ndarray) -> None:
    z = build_normalizer("gaussian", rows).normalize(torch.from_numpy(rows))
    np.testing.assert_allclose(z.mean(0).numpy(), 0.0, atol=1e-6)
    np.testing.assert_allclose(z.std(0, correction=0).numpy(), 1.0, atol=1e-6)


@pytest.mark.parametrize("cls", [LimitsNormalizer, GaussianNormalizer])
def test_constant_dimension_is_guarded(cls: type) -> None:
    data = torch.tensor([[3.0, 0.0], [3.0, 1.0], [3.0, 2.0]], dtype=torch.float64)
    norm = cls(2).fit(data)
    z = norm.normalize(data)
    assert torch.isfinite(z).all()
    assert torch.equal(z[:, 0], torch.zeros(3, dtype=torch.float64))  # constant -> 0
    assert torch.allclose(norm.unnormalize(z), data, atol=1e-12)


def test_any_leading_shape(rows: np.ndarray) -> None:
    norm = build_normalizer("limits", rows)
    x = torch.from_numpy(rows[:64]).float().reshape(4, 16, 6)  # [B, H, D]
    assert torch.allclose(norm.normalize(x).reshape(64, 6), norm.normalize(x.reshape(64, 6)))


@pytest.mark.parametrize("kind", ["limits", "gaussian"])
def test_state_dict_rebuilds_without_data(rows: np.ndarray, kind: str) -> None:
    norm = build_normalizer(kind, rows)
    holder = torch.nn.Module()
    holder.normalizer = norm  # as inside a LightningModule
    state = {k.removeprefix("normalizer."): v for k, v in holder.state_dict().items()}
    assert set(state) == {"center", "scale", "fitted"}
    rebuilt = normalizer_from_state(kind, state)
    x = torch.from_numpy(rows[:100])
    assert torch.equal(rebuilt.normalize(x), norm.normalize(x))


def test_errors_are_clear(rows: np.ndarray) -> None:
    with pytest.raises(RuntimeError, match="before fit"):
        LimitsNormalizer(6).normalize(torch.zeros(2, 6))
    with pytest.raises(ValueError, match="last dim"):
        build_normalizer("limits", rows).normalize(torch.zeros(2, 5))
    with pytest.raises(ValueError, match="unknown normalizer"):
        build_normalizer("minmax", rows)
    with pytest.raises(ValueError, match="NaN"):
        build_normalizer("limits", np.array([[0.0, np.nan]]))
