"""The training loss: weights W, the conditioning mask, timestep weightings and the VLB term."""

import pytest
import torch

from vdiff.diffusion import (
    PARAMETERIZATIONS,
    TIMESTEP_WEIGHTINGS,
    Conditioning,
    GaussianDiffusion,
    get_parameterization,
    loss_weights,
    x0_to_eps,
)

T, B, H, A, OBS = 32, 8, 16, 2, 4
D = A + OBS
F64 = torch.float64
KINDS = list(PARAMETERIZATIONS)


@pytest.fixture
def data():
    g = torch.Generator().manual_seed(0)
    x0 = torch.rand(B, H, D, generator=g, dtype=F64) * 2 - 1
    noise = torch.randn(B, H, D, generator=g, dtype=F64)
    t = torch.randint(0, T, (B,), generator=g)
    t[:2] = torch.tensor([0, T - 1])  # both ends of the chain
    return x0, noise, t, Conditioning.from_trajectory(x0, A)


def wrong_x0_model(x_t, t):
    """Some x0 estimate that depends on x_t and t (and is wrong)."""
    return torch.tanh(x_t) * 0.7 + 0.01 * t.view(-1, 1, 1)


def as_kind(kind, d, x0_model):
    """The model of `kind` whose output means the same x0_hat as `x0_model`."""

    def model(x_t, t):
        sa, s1m = d._scales(t)
        x0_hat = x0_model(x_t, t)
        return get_parameterization(kind).target(x0_hat, x0_to_eps(x_t, x0_hat, sa, s1m), sa, s1m)

    return model


def test_loss_weights_match_hand_computation():
    w = loss_weights(4, 2, 2, discount=0.5, action_weight=10.0, dim_weights={1: 3.0})
    disc = torch.tensor([1, 0.5, 0.25, 0.125]) / 0.46875  # mean of 0.5^h, h = 0..3
    expected = disc[:, None] * torch.tensor([1.0, 1.0, 1.0, 3.0])
    expected[0, :2] = 10.0  # set on the first action, as Diffuser
    torch.testing.assert_close(w, expected)
    assert w.dtype == torch.float32
    torch.testing.assert_close(loss_weights(5, 2, 4), torch.ones(5, 6))
    w = loss_weights(64, 2, 4, discount=0.99, action_weight=5.0)
    torch.testing.assert_close(w[:, 2:].mean(dim=0), torch.ones(4))  # discount normalised to mean 1
    with pytest.raises(ValueError, match="not an observation index"):
        loss_weights(4, 2, 2, dim_weights={2: 1.0})


@pytest.mark.parametrize("loss_type", ["l1", "l2"])
def test_x0_loss_with_mask_equals_seed_overwrite(data, loss_type):
    """The seed overwrote the x0 network output with the condition; our mask gives the same value."""
    x0, noise, t, cond = data
    W = loss_weights(H, A, OBS, discount=0.97, action_weight=10.0).double()
    d = GaussianDiffusion(T, "x0", loss_type=loss_type, dtype=F64)
    ours, _ = d.loss(wrong_x0_model, x0, cond, W, t=t, noise=noise)

    x_t = cond.apply(d.q_sample(x0, t, noise))  # the seed's p_losses
    out = cond.apply(wrong_x0_model(x_t, t))
    err = (out - x0).abs() if loss_type == "l1" else (out - x0) ** 2
    seed = (err * W).mean()
    torch.testing.assert_close(ours, seed, rtol=1e-12, atol=0)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("weighting", ["none", "min_snr_5"])
@pytest.mark.parametrize("vlb_term", [False, True])
def test_loss_ignores_conditioned_entries(data, kind, weighting, vlb_term):
    x0, noise, t, cond = data
    d = GaussianDiffusion(T, kind, vlb_term=vlb_term, timestep_weighting=weighting, dtype=F64)
    out = torch.randn(B, H, D, dtype=F64, requires_grad=True)
    loss, _ = d.loss(lambda x_t, tt: out, x0, cond, t=t, noise=noise)
    (grad,) = torch.autograd.grad(loss, out)
    assert (grad[cond.mask] == 0).all()
    assert (grad[~cond.mask] != 0).all()
    perturbed = out.detach() + 100.0 * cond.mask  # change the output only where conditioned
    loss2, _ = d.loss(lambda x_t, tt: perturbed, x0, cond, t=t, noise=noise)
    assert loss2 == loss.detach()


def test_model_sees_x_t_with_clean_conditioned_entries(data):
    x0, noise, t, cond = data
    seen = {}

    def model(x_t, tt):
        seen["x_t"] = x_t
        return torch.zeros_like(x_t)

    GaussianDiffusion(T, "v", dtype=F64).loss(model, x0, cond, t=t, noise=noise)
    assert torch.equal(seen["x_t"][cond.mask], x0[cond.mask])


@pytest.mark.parametrize("loss_type", ["l1", "l2"])
@pytest.mark.parametrize("weighting", [w for w in TIMESTEP_WEIGHTINGS if w != "none"])
def test_snr_weightings_give_the_same_loss_for_every_parameterization(data, loss_type, weighting):
    """A timestep weighting is a weight on the x0 error, so it names one objective: eps, x0
    and v networks that mean the same x0_hat get the same loss, per sample."""
    x0, noise, t, cond = data
    losses = []
    for kind in KINDS:
        d = GaussianDiffusion(T, kind, loss_type=loss_type, timestep_weighting=weighting, dtype=F64)
        losses.append(d.loss(as_kind(kind, d, wrong_x0_model), x0, cond, t=t, noise=noise)[0])
    torch.testing.assert_close(losses[1], losses[0], rtol=1e-9, atol=0)
    torch.testing.assert_close(losses[2], losses[0], rtol=1e-9, atol=0)


@pytest.mark.parametrize("loss_type", ["l1", "l2"])
@pytest.mark.parametrize(
    "native, weighting", [("eps", "snr"), ("x0", "uniform"), ("v", "snr_plus_one")]
)
def test_each_plain_loss_is_a_named_weighting(data, loss_type, native, weighting):
    """eps-loss = "snr", x0-loss = "uniform", v-loss = "snr_plus_one" (weights on the x0 error):
    e.g. an x0 network trained with "snr" has the eps loss, a v network with "uniform" the x0 loss."""
    x0, noise, t, cond = data
    d = GaussianDiffusion(T, native, loss_type=loss_type, dtype=F64)
    plain = d.loss(as_kind(native, d, wrong_x0_model), x0, cond, t=t, noise=noise)[0]
    for kind in KINDS:
        d = GaussianDiffusion(T, kind, loss_type=loss_type, timestep_weighting=weighting, dtype=F64)
        loss = d.loss(as_kind(kind, d, wrong_x0_model), x0, cond, t=t, noise=noise)[0]
        torch.testing.assert_close(loss, plain, rtol=1e-9, atol=0)


def test_timestep_weights_for_min_snr_match_hang_et_al():
    """min(snr, 5) on the x0 error is min(snr, 5) / snr for eps and min(snr, 5) / (snr + 1) for v."""
    for kind, scale in [("eps", lambda s: s), ("x0", lambda s: 1.0), ("v", lambda s: s + 1)]:
        d = GaussianDiffusion(T, kind, timestep_weighting="min_snr_5", dtype=F64)
        torch.testing.assert_close(
            d.loss_timestep_weights, d.snr.clamp(max=5) / scale(d.snr), rtol=1e-9, atol=0
        )


@pytest.mark.parametrize("eta", [0.0, 0.5, 1.0])
def test_vlb_weights_match_the_paper(eta):
    d = GaussianDiffusion(T, "eps", eta=eta, dtype=F64)
    b, a, abar = d.betas, 1 - d.betas, d.alphas_cumprod
    abar_prev = torch.cat([torch.ones(1, dtype=F64), abar[:-1]])
    sigma2 = (1 - eta) * b * (1 - abar_prev) / (1 - abar) + eta * b  # eq. 3
    w = b**2 / (2 * sigma2 * (1 - abar) * a)
    torch.testing.assert_close(d.vlb_weights[1:], w[1:], rtol=1e-9, atol=0)
    assert d.vlb_weights[0] == d.vlb_weights[1] and torch.isfinite(d.vlb_weights).all()
    torch.testing.assert_close(
        GaussianDiffusion(T, "x0", eta=eta, dtype=F64).vlb_weights, d.vlb_weights
    )
    assert (GaussianDiffusion(T, "v", eta=eta).vlb_weights == 1).all()


@pytest.mark.parametrize("kind", KINDS)
def test_vlb_switch_adds_w_t_times_the_loss(data, kind):
    x0, noise, t, cond = data
    off = GaussianDiffusion(T, kind, dtype=F64)
    on = GaussianDiffusion(T, kind, vlb_term=True, dtype=F64)
    l_off, i_off = off.loss(wrong_x0_model, x0, cond, t=t, noise=noise)
    assert i_off["vlb"] == 0
    # per-sample losses: one sample at a time
    per = torch.stack(
        [
            off.loss(
                wrong_x0_model,
                x0[i : i + 1],
                cond_i(cond, i),
                t=t[i : i + 1],
                noise=noise[i : i + 1],
            )[0]
            for i in range(B)
        ]
    )
    l_on, i_on = on.loss(wrong_x0_model, x0, cond, t=t, noise=noise)
    torch.testing.assert_close(i_on["vlb"], (on.vlb_weights[t] * per).mean(), rtol=1e-9, atol=0)
    torch.testing.assert_close(l_on, l_off + i_on["vlb"], rtol=1e-12, atol=0)


def cond_i(cond, i):
    return Conditioning(cond.mask[i : i + 1], cond.values[i : i + 1])


def test_info_diagnostics(data):
    x0, noise, t, cond = data
    d = GaussianDiffusion(T, "x0", loss_type="l2", dtype=F64)
    W = loss_weights(H, A, OBS, action_weight=10.0).double()
    loss, info = d.loss(wrong_x0_model, x0, cond, W, t=t, noise=noise)
    assert set(info) >= {"a0_loss", "vlb", "x0_mse", "eps_mse", "v_mse"}
    x_t = cond.apply(d.q_sample(x0, t, noise))
    out = wrong_x0_model(x_t, t)
    torch.testing.assert_close(info["a0_loss"], ((out - x0)[:, 0, :A] ** 2).mean())  # unweighted
    torch.testing.assert_close(info["x0_mse"], ((out - x0) ** 2)[~cond.mask].mean())
    assert all(not v.requires_grad for v in info.values())
    perfect, info = d.loss(lambda x_t, tt: x0, x0, cond, W, t=t, noise=noise)
    assert perfect == 0 and info["x0_mse"] == 0 and info["eps_mse"] < 1e-20


def test_loss_draws_t_and_noise_from_the_generator(data):
    x0, _, _, cond = data
    d = GaussianDiffusion(T, "v")
    x0 = x0.float()
    a = d.loss(wrong_x0_model, x0, cond, generator=torch.Generator().manual_seed(3))[0]
    b = d.loss(wrong_x0_model, x0, cond, generator=torch.Generator().manual_seed(3))[0]
    assert a == b and a.dtype == torch.float32 and a.dim() == 0


def test_bad_arguments_are_clear_errors(data):
    x0, noise, t, cond = data
    with pytest.raises(ValueError, match=r"weights must be \[H=16, D=6\]"):
        GaussianDiffusion(T, "v").loss(wrong_x0_model, x0, cond, torch.ones(8, 6))
    with pytest.raises(ValueError, match=r"eta \(v_posterior\) must be in \[0, 1\]"):
        GaussianDiffusion(T, "v", eta=1.5)
    with pytest.raises(ValueError, match="unknown loss_type"):
        GaussianDiffusion(T, "v", loss_type="huber")
    with pytest.raises(ValueError, match="unknown timestep_weighting"):
        GaussianDiffusion(T, "v", timestep_weighting="p2")
    with pytest.raises(ValueError, match="n_timesteps must be >= 2"):
        GaussianDiffusion(1, "v")


@pytest.mark.parametrize("loss_type", ["l1", "l2"])
def test_truncated_snr_weights_are_max_snr_1_on_the_x0_error(data, loss_type):
    """truncated_snr (Salimans & Ho 2022) weighs the squared x0 error by max(snr, 1): as a
    factor on each kind's own loss, max(snr, 1) for x0, max(snr, 1) / (snr + 1) for v and
    max(snr, 1) / snr for eps (the square root of these for l1)."""
    x0, noise, t, cond = data
    snr = GaussianDiffusion(T, "x0", dtype=F64).snr
    assert (snr < 1).any() and (snr > 1).any()  # the truncation matters on this schedule
    lam = torch.where(snr > 1, snr, torch.ones_like(snr))
    torch.testing.assert_close(TIMESTEP_WEIGHTINGS["truncated_snr"](snr), lam, rtol=0, atol=0)
    power = 1.0 if loss_type == "l1" else 2.0
    for kind, per_kind in [("x0", lam), ("v", lam / (snr + 1)), ("eps", lam / snr)]:
        d = GaussianDiffusion(T, kind, loss_type=loss_type, timestep_weighting="truncated_snr",
                              dtype=F64)
        torch.testing.assert_close(d.loss_timestep_weights, per_kind ** (power / 2),
                                   rtol=1e-9, atol=0)
    # e.g. the last step (snr ~ 0): weight 1 on the x0 error, where "snr" would give ~0
    assert lam[-1] == 1.0 and snr[-1] < 1e-3
    # and the loss of an x0 network is the per-sample loss times max(snr_t, 1), averaged
    d = GaussianDiffusion(T, "x0", loss_type=loss_type, timestep_weighting="truncated_snr",
                          dtype=F64)
    loss, _ = d.loss(wrong_x0_model, x0, cond, t=t, noise=noise)
    x_t = cond.apply(d.q_sample(x0, t, noise))
    err = (wrong_x0_model(x_t, t) - x0).abs() ** power * (~cond.mask)
    expected = (lam[t] ** (power / 2) * err.mean(dim=(1, 2))).mean()
    torch.testing.assert_close(loss, expected, rtol=1e-12, atol=0)
    # v: the same x0_hat gives the same loss (the weight is on the x0 error)
    dv = GaussianDiffusion(T, "v", loss_type=loss_type, timestep_weighting="truncated_snr",
                           dtype=F64)
    loss_v, _ = dv.loss(as_kind("v", dv, wrong_x0_model), x0, cond, t=t, noise=noise)
    torch.testing.assert_close(loss_v, expected, rtol=1e-9, atol=0)
