"""The eps / x0 / v conversions are consistent with each other and with the forward process."""

import pytest
import torch

from vdiff.diffusion import (
    PARAMETERIZATIONS,
    GaussianDiffusion,
    eps_to_x0,
    get_parameterization,
    predict,
    target,
    v_target,
    v_to_eps,
    v_to_x0,
    x0_to_eps,
)

T = 64


@pytest.fixture
def batch():
    """x0, eps, x_t at every timestep of a T = 64 schedule, float64; sa, s1m [T, 1, 1]."""
    d = GaussianDiffusion(T, "eps", dtype=torch.float64)
    g = torch.Generator().manual_seed(0)
    x0, eps = torch.randn(2, T, 16, 6, generator=g, dtype=torch.float64).unbind(0)
    t = torch.arange(T)
    sa = d.sqrt_alphas_cumprod[t].view(-1, 1, 1)
    s1m = d.sqrt_one_minus_alphas_cumprod[t].view(-1, 1, 1)
    return x0, eps, sa * x0 + s1m * eps, sa, s1m


def close(a, b, tol=1e-5):
    torch.testing.assert_close(a, b, rtol=0, atol=tol)


def test_named_conversions_round_trip(batch):
    x0, eps, x_t, sa, s1m = batch
    v = v_target(x0, eps, sa, s1m)
    close(eps_to_x0(x_t, eps, sa, s1m), x0)
    close(x0_to_eps(x_t, x0, sa, s1m), eps)
    close(v_to_x0(x_t, v, sa, s1m), x0)
    close(v_to_eps(x_t, v, sa, s1m), eps)
    close(v, sa * eps - s1m * x0)


@pytest.mark.parametrize("kind", list(PARAMETERIZATIONS))
def test_each_kind_reads_its_own_target_back_as_x0_and_eps(kind, batch):
    """predict(kind, target(kind, x0, eps)) recovers (x0, eps) exactly, at every t."""
    x0, eps, x_t, sa, s1m = batch
    pred = predict(kind, target(kind, x0, eps, sa, s1m), x_t, sa, s1m)
    close(pred.x0, x0)
    close(pred.eps, eps)


@pytest.mark.parametrize("kind", list(PARAMETERIZATIONS))
def test_x0_error_scale_converts_errors_to_x0_units(kind, batch):
    """|x0 - x0_hat| = c |target - out| for any wrong output, at every t."""
    x0, eps, x_t, sa, s1m = batch
    p = get_parameterization(kind)
    out = p.target(x0, eps, sa, s1m) + 0.1 * torch.randn_like(x0)
    x0_err = (predict(kind, out, x_t, sa, s1m).x0 - x0).abs()
    close(x0_err, p.x0_error_scale(sa, s1m) * (out - p.target(x0, eps, sa, s1m)).abs(), tol=1e-8)


def test_conversions_work_with_python_float_scales(batch):
    x0, eps, x_t, sa, s1m = batch
    a, b = float(sa[10]), float(s1m[10])
    close(eps_to_x0(x_t[10], eps[10], a, b), x0[10])


def test_unknown_kind_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown parameterization 'noise'"):
        get_parameterization("noise")
    with pytest.raises(ValueError, match="choose one of"):
        GaussianDiffusion(T, "velocity")
