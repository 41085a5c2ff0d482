"""Sampling with an exact denoiser on Gaussian data, plus the sampler's contract.

Data: every entry x0[h, j] ~ N(mu_j, s_j^2), independent. Then E[x0 | x_t] is closed-form,
  E[x0 | x_t] = mu + g (x_t - sqrt(abar) mu),  g = sqrt(abar) s^2 / (abar s^2 + 1 - abar),
and every sampler step is linear in x_t, so the exact mean and variance of a sampler's
output follow by propagating (m, v) through its plan. Empirical moments are checked against
them with tolerances from the sample count (4.5 standard errors per dimension).
"""

import math

import pytest
import torch

from vdiff.diffusion import Conditioning, GaussianDiffusion, get_parameterization, x0_to_eps

H, A, OBS = 16, 2, 4
D = A + OBS
MU = torch.tensor([-0.3, 0.2, 0.0, 0.3, -0.1, 0.1])  # [D]
S = torch.tensor([0.5, 0.4, 0.7, 0.6, 0.45, 0.55])  # [D]
Z = 4.5  # standard errors


def exact_denoiser(d, kind, mu=MU, s=S):
    """model(x_t, t) of `kind` whose x0_hat is the exact posterior mean E[x0 | x_t]."""
    p = get_parameterization(kind)

    def model(x_t, t):
        sa, s1m = d._scales(t)
        g = sa * s**2 / (sa**2 * s**2 + s1m**2)
        x0 = mu + g * (x_t - sa * mu)
        return p.target(x0, x0_to_eps(x_t, x0, sa, s1m), sa, s1m)

    return model


def shrink(x_t, t):
    return 0.1 * x_t


def trust_x_t(x_t, t):
    """An x0-model that takes x_t for the clean sample."""
    return x_t.clamp(-1, 1)


def propagate(plan, m, v, mu=MU, s=S):
    """The exact mean and variance [D] of a plan's output when its input has (m, v) per dim."""
    m, v, mu, s = m.double(), v.double(), mu.double(), s.double()
    for i in range(len(plan.c_x0)):
        sa = plan.sqrt_abar[i]
        g = sa * s**2 / (sa**2 * s**2 + 1 - sa**2)
        gain = plan.c_x0[i] * g + plan.c_xt[i]  # x_s = c_x0 (mu - g sa mu) + gain x_t + std z
        m = plan.c_x0[i] * (mu - g * sa * mu) + gain * m
        v = gain**2 * v + (plan.std[i] ** 2 if plan.noisy[i] else 0.0)
    return m, v


def check_moments(x, mean, var, slack=0.0):
    """x [B, H, D] (or [N, D]) has per-dim mean `mean` and variance `var` [D] up to Z SE."""
    x = x.reshape(-1, x.shape[-1]).double()
    n = x.shape[0]
    se_mean = (var / n).sqrt()
    assert ((x.mean(0) - mean).abs() <= Z * se_mean + slack * var.sqrt()).all(), (x.mean(0), mean)
    ratio = x.std(0) / var.sqrt()
    assert ((ratio - 1).abs() <= Z / math.sqrt(2 * n) + slack).all(), ratio


CONFIGS = [  # kind, eta (v_posterior), sampler, steps, ddim_eta
    ("v", 0.0, "ddpm", None, 0.0),
    ("eps", 1.0, "ddpm", None, 0.0),
    ("x0", 0.5, "ddpm", 16, 0.0),  # strided DDPM: respaced posterior
    ("v", 0.0, "ddim", None, 0.0),
    ("eps", 0.0, "ddim", 16, 0.0),
    ("x0", 0.0, "ddim", 16, 0.5),
]


@pytest.mark.parametrize("kind, eta, sampler, steps, ddim_eta", CONFIGS)
def test_samples_have_the_exact_moments_of_their_sampler(kind, eta, sampler, steps, ddim_eta):
    d = GaussianDiffusion(64, kind, eta=eta, clip_denoised=False)
    x = d.sample(
        exact_denoiser(d, kind), None, (1000, H, D), steps=steps, sampler=sampler,
        ddim_eta=ddim_eta, generator=torch.Generator().manual_seed(0),
    )  # fmt: skip
    plan = d.sampling_plan(d.sampling_timesteps(steps), sampler, ddim_eta)
    check_moments(x, *propagate(plan, torch.zeros(D), torch.ones(D)))


@pytest.mark.parametrize("kind, eta, sampler, steps, ddim_eta", CONFIGS)
def test_sampler_moments_converge_to_the_data_as_steps_grow(kind, eta, sampler, steps, ddim_eta):
    """No sampling: the exact output moments at T = 1000 (steps x 16) are the data's to < 1%.
    (At T = 64 DDPM's std is ~10% low on this narrow data: a discretization error of DDPM
    with few steps, which the previous test reproduces exactly.)"""
    d = GaussianDiffusion(1000, kind, eta=eta)
    plan = d.sampling_plan(d.sampling_timesteps(steps and steps * 16), sampler, ddim_eta)
    m, v = propagate(plan, torch.zeros(D), torch.ones(D))
    assert ((m - MU).abs() < 1e-4).all()
    assert ((v.sqrt() / S - 1).abs() < 0.01).all(), v.sqrt() / S


@pytest.mark.parametrize("kind, sampler", [("v", "ddpm"), ("eps", "ddim")])
def test_samples_have_the_data_mean_and_variance(kind, sampler):
    """T = 1000, all steps: the samples are N(mu, s^2) up to sampling error (+0.5%: the
    discretization bound of the previous test); conditioned entries are exact."""
    d = GaussianDiffusion(1000, kind, clip_denoised=False)
    start, goal = torch.full((400, OBS), 0.25), torch.full((400, OBS), -0.5)
    cond = Conditioning.start_goal(start, goal, H, A)
    x = d.sample(exact_denoiser(d, kind), cond, (400, H, D), sampler=sampler)
    assert torch.equal(x[:, 0, A:], start) and torch.equal(x[:, -1, A:], goal)
    check_moments(x[:, 1:-1], MU, S**2, slack=0.005)  # entries are independent of the condition
    check_moments(x[:, [0, -1], :A], MU[:A], S[:A] ** 2, slack=0.005)


def test_warm_start_from_data_re_noised_keeps_the_data_distribution():
    d = GaussianDiffusion(64, "v", clip_denoised=False)
    g = torch.Generator().manual_seed(1)
    x_init = MU + S * torch.randn(1000, H, D, generator=g)  # a "previous plan" from the data
    x = d.sample(exact_denoiser(d, "v"), None, (1000, H, D), x_init=x_init, t_start=20, generator=g)
    plan = d.sampling_plan(d.sampling_timesteps(t_start=20), "ddpm")
    sa = plan.sqrt_abar[0]
    m, v = propagate(plan, sa * MU, sa**2 * S**2 + 1 - sa**2)  # the exact marginal at t = 20
    check_moments(x, m, v)
    _, v_cold = propagate(
        d.sampling_plan(d.sampling_timesteps(), "ddpm"), torch.zeros(D), torch.ones(D)
    )
    assert (
        (v.sqrt() / S - 1).abs() < (v_cold.sqrt() / S - 1).abs()
    ).all()  # fewer steps, less error


def test_warm_start_from_low_noise_stays_near_the_previous_plan():
    d = GaussianDiffusion(64, "x0")
    x_init = torch.rand(4, H, D) * 2 - 1
    rms = {
        t: (d.sample(trust_x_t, None, (4, H, D), x_init=x_init, t_start=t) - x_init)
        .pow(2)
        .mean()
        .sqrt()
        for t in (1, 30)
    }
    assert rms[1] < 0.1 and rms[1] < rms[30] / 3
    assert d.sampling_timesteps(steps=2, t_start=2) == [2, 0]


def test_conditioning_is_applied_to_the_initial_noise_and_after_every_step():
    d = GaussianDiffusion(16, "eps")
    start, goal = torch.rand(3, OBS) - 0.5, torch.rand(3, OBS) - 0.5
    cond = Conditioning.start_goal(start, goal, H, A)
    seen = []

    def model(x_t, t):
        seen.append(x_t)
        return torch.randn_like(x_t)

    x, chain = d.sample(model, cond, (3, H, D), steps=5, return_chain=True)
    assert chain.shape == (3, 6, H, D) and torch.equal(chain[:, -1], x)
    assert len(seen) == 5 and all(torch.equal(s[cond.mask], cond.values[cond.mask]) for s in seen)
    assert all(torch.equal(chain[:, k][cond.mask], cond.values[cond.mask]) for k in range(6))


def test_model_gets_descending_long_timesteps_on_the_batch():
    d = GaussianDiffusion(64, "v")
    calls = []
    d.sample(lambda x, t: calls.append(t.clone()) or torch.zeros_like(x), None, (2, H, D), steps=8)
    assert [int(t[0]) for t in calls] == d.sampling_timesteps(8)
    assert all(t.dtype == torch.long and t.shape == (2,) and (t == t[0]).all() for t in calls)
    ts = d.sampling_timesteps(8)
    assert ts[0] == 63 and ts[-1] == 0 and len(set(ts)) == 8
    assert d.sampling_timesteps(1) == [63] and d.sampling_timesteps() == list(range(63, -1, -1))


def test_generator_makes_runs_reproducible_and_inference_mode_works():
    d = GaussianDiffusion(32, "v")
    a = d.sample(shrink, None, (2, H, D), generator=torch.Generator().manual_seed(0))
    b = d.sample(shrink, None, (2, H, D), generator=torch.Generator().manual_seed(0))
    c = d.sample(shrink, None, (2, H, D), generator=torch.Generator().manual_seed(1))
    assert torch.equal(a, b) and not torch.equal(a, c)
    with torch.inference_mode():
        e = d.sample(shrink, None, (2, H, D), generator=torch.Generator().manual_seed(0))
    assert torch.equal(a, e) and a.dtype == torch.float32 and not a.requires_grad
    # a plan first built under inference mode holds normal tensors, usable outside it
    fresh = GaussianDiffusion(32, "v")
    with torch.inference_mode():
        fresh.sample(shrink, None, (2, H, D), steps=4)
    assert not fresh.sampling_plan(fresh.sampling_timesteps(4)).timesteps.is_inference()


def test_sampling_plans_reduce_to_the_posterior_and_to_each_other():
    d = GaussianDiffusion(64, "eps", eta=0.3, dtype=torch.float64)
    full = d.sampling_plan(d.sampling_timesteps(), "ddpm")
    ts = d.sampling_timesteps()  # 63..0

    def close(a, b):
        torch.testing.assert_close(torch.tensor(a, dtype=torch.float64), b, rtol=1e-9, atol=1e-12)

    close(full.c_x0, d.posterior_mean_coef1[ts])
    close(full.c_xt, d.posterior_mean_coef2[ts])
    close(full.std[:-1], d.posterior_variance[ts[:-1]].sqrt())
    assert full.noisy == (True,) * 63 + (False,)  # no noise at t = 0
    # DDIM with ddim_eta = 1 is the DDPM posterior (eta = 0), at any stride
    ddpm0 = GaussianDiffusion(64, "eps", eta=0.0).sampling_plan(d.sampling_timesteps(10), "ddpm")
    ddim1 = d.sampling_plan(d.sampling_timesteps(10), "ddim", ddim_eta=1.0)
    for a, b in [(ddpm0.c_x0, ddim1.c_x0), (ddpm0.c_xt, ddim1.c_xt), (ddpm0.std, ddim1.std)]:
        torch.testing.assert_close(torch.tensor(a), torch.tensor(b), rtol=1e-9, atol=1e-12)
    # deterministic DDIM adds no noise at all
    assert not any(d.sampling_plan(d.sampling_timesteps(10), "ddim").noisy)
    assert d.sampling_plan(ts, "ddpm") is full  # cached


def test_bad_sampling_arguments_are_clear_errors():
    d = GaussianDiffusion(32, "v")
    shape = (2, H, D)
    cases = [
        (dict(steps=33), r"steps must be in \[1, 32\]"),
        (dict(steps=0), r"steps must be in \[1, 32\]"),
        (dict(t_start=3), "t_start needs x_init"),
        (dict(x_init=torch.zeros(2, H, D), t_start=32), r"t_start must be in \[0, 31\]"),
        (dict(x_init=torch.zeros(1, H, D)), "x_init has shape"),
        (dict(sampler="euler"), "unknown sampler 'euler'"),
        (dict(sampler="ddim", ddim_eta=1.5), r"ddim_eta must be in \[0, 1\]"),
        (dict(timesteps=[3, 5]), "strictly descending"),
        (dict(timesteps=[40, 5]), r"must lie in \[0, 31\]"),
        (dict(timesteps=[5, 0], steps=2), "either timesteps or steps"),
    ]
    for kwargs, match in cases:
        with pytest.raises(ValueError, match=match):
            d.sample(shrink, None, shape, **kwargs)
    bad = Conditioning.start_goal(torch.zeros(2, OBS), torch.zeros(2, OBS), H + 1, A)
    with pytest.raises(ValueError, match="does not fit samples"):
        d.sample(shrink, bad, shape)
