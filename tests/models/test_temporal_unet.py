"""TemporalUnet: Diffuser's parameter count and function, shapes, horizon errors."""

import importlib.util
from pathlib import Path

import pytest
import torch

from vdiff.models.temporal_unet import TemporalUnet

ROOT = Path(__file__).resolve().parents[2]


def diffuser_param_count(transition_dim, dim=32, dim_mults=(1, 4, 8), k=5):
    """Parameters of jannerm/diffuser's TemporalUnet, counted layer by layer from its
    definition (models/temporal.py, helpers.py), independently of vdiff's code."""

    def conv(cin, cout, kk):
        return cin * cout * kk + cout

    def gn(c):
        return 2 * c

    def lin(a, b):
        return a * b + b

    def res(cin, cout):
        n = conv(cin, cout, k) + gn(cout) + conv(cout, cout, k) + gn(cout) + lin(dim, cout)
        return n + (conv(cin, cout, 1) if cin != cout else 0)

    dims = [transition_dim, *(dim * m for m in dim_mults)]
    in_out = list(zip(dims[:-1], dims[1:], strict=True))
    n = lin(dim, 4 * dim) + lin(4 * dim, dim)  # time MLP
    for i, (cin, cout) in enumerate(in_out):
        n += res(cin, cout) + res(cout, cout)
        n += conv(cout, cout, 3) if i < len(in_out) - 1 else 0  # Downsample1d
    n += 2 * res(dims[-1], dims[-1])  # mid blocks
    for cin, cout in reversed(in_out[1:]):
        n += res(2 * cout, cin) + res(cin, cin) + (cin * cin * 4 + cin)  # Upsample1d
    n += conv(dim, dim, 5) + gn(dim) + conv(dim, transition_dim, 1)  # final conv
    return n


def n_params(m):
    return sum(p.numel() for p in m.parameters())


def test_parameter_count_matches_diffuser():
    model = TemporalUnet(6)
    assert n_params(model) == diffuser_param_count(6) == 3_682_118  # Diffuser's maze2d U-Net: ~3.68 M
    for d, mults in ((4, (1, 2)), (10, (1, 2, 4, 8))):
        assert n_params(TemporalUnet(d, dim=16, dim_mults=mults)) == diffuser_param_count(
            d, dim=16, dim_mults=mults
        )


def test_same_function_as_diffuser_layout():
    """The fused time projection and plain transposes compute exactly what Diffuser's
    module layout computes with the same weights (benchmarks/bench_model.py)."""
    spec = importlib.util.spec_from_file_location("bench_model", ROOT / "benchmarks/bench_model.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    torch.manual_seed(0)
    model = TemporalUnet(6, dim=16)
    ref = bench.reference_from(model)
    assert n_params(ref) == n_params(model)
    x = torch.randn(3, 16, 6)
    t = torch.tensor([0, 7, 63])
    with torch.no_grad():
        torch.testing.assert_close(model(x, t), ref(x, t), atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize(
    "dim_mults, horizons",
    [
        ((1, 4, 8), (4, 8, 12, 128, 384)),
        ((1, 2), (2, 6, 10)),
        ((1, 2, 4, 8), (8, 24)),
        ((1,), (1, 5)),
    ],
)
@pytest.mark.parametrize("transition_dim", [2, 6, 11])
def test_shapes_any_allowed_horizon(dim_mults, horizons, transition_dim):
    model = TemporalUnet(transition_dim, dim=8, dim_mults=dim_mults)
    for H in horizons:
        x = torch.randn(2, H, transition_dim)
        out = model(x, torch.tensor([3, 11]))
        assert out.shape == (2, H, transition_dim)
        assert torch.isfinite(out).all()


@pytest.mark.parametrize(
    "dim_mults, H, multiple",
    [
        ((1, 4, 8), 6, 4),
        ((1, 4, 8), 130, 4),
        ((1, 4, 8), 0, 4),
        ((1, 2, 4, 8), 12, 8),
        ((1, 2), 7, 2),
    ],
)
def test_unsupported_horizon_raises(dim_mults, H, multiple):
    model = TemporalUnet(6, dim=8, dim_mults=dim_mults)
    with pytest.raises(ValueError, match=rf"H={H}\b.*multiple of {multiple}\b"):
        model.check_horizon(H)
    if H > 0:
        with pytest.raises(ValueError, match=rf"H={H}\b"):
            model(torch.randn(1, H, 6), torch.tensor([0]))


def test_bad_inputs_raise():
    model = TemporalUnet(6, dim=8)
    with pytest.raises(ValueError, match=r"\[B, H, 6\]"):
        model(torch.randn(1, 8, 5), torch.tensor([0]))
    with pytest.raises(ValueError, match="n_groups"):
        TemporalUnet(6, dim=4)


def test_time_conditioning_and_gradients_reach_every_parameter():
    torch.manual_seed(0)
    model = TemporalUnet(6, dim=8)
    x = torch.randn(2, 16, 6)
    out0 = model(x, torch.tensor([0, 0]))
    out1 = model(x, torch.tensor([50, 50]))
    assert (out0 - out1).abs().max() > 1e-4  # the step embedding changes the output
    # a scalar step broadcasts over the batch
    torch.testing.assert_close(model(x, torch.tensor(50)), out1)
    (out0.square().mean() + out1.square().mean()).backward()
    missing = [
        n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0
    ]
    assert missing == []
