"""vdiff.diffusion against HuggingFace diffusers' DDPMScheduler / DDIMScheduler (test-only dependency).

diffusers' timestep t is ours (0-based); its prediction types "epsilon" / "sample" /
"v_prediction" are our "eps" / "x0" / "v"; "squaredcos_cap_v2" is our cosine schedule.
"""

import pytest
import torch

from vdiff.diffusion import GaussianDiffusion, cosine_beta_schedule, predict, v_target

diffusers = pytest.importorskip("diffusers")

T = 100
TOL = 1e-5
F64 = torch.float64
KINDS = {"eps": "epsilon", "x0": "sample", "v": "v_prediction"}


def exact_schedule(s):
    """Give a scheduler our float64 schedule, so step tests compare formulas, not roundings.

    diffusers keeps its schedule in float32 (compared with ours in the schedule test); at
    t ~ T-1 the step's terms reach ~1e2 and cancel, so float32 roundings alone differ by 1e-5.
    """
    s.betas = cosine_beta_schedule(T)
    s.alphas = 1 - s.betas
    s.alphas_cumprod = torch.cumprod(s.alphas, 0)
    s.one = torch.tensor(1.0, dtype=torch.float64)
    s.final_alpha_cumprod = s.one
    return s


def make_scheduler(cls, kind, clip, exact=True, **kw):
    s = cls(
        num_train_timesteps=T,
        beta_schedule="squaredcos_cap_v2",
        prediction_type=KINDS[kind],
        clip_sample=clip,
        **kw,
    )
    return exact_schedule(s) if exact else s


def ddpm_scheduler(kind="eps", variance_type="fixed_small", clip=False, exact=True):
    return make_scheduler(diffusers.DDPMScheduler, kind, clip, exact, variance_type=variance_type)


def ddim_scheduler(kind="eps", clip=False, steps=10):
    # "leading": prev = t - T // steps, consistent with what its step() assumes
    s = make_scheduler(
        diffusers.DDIMScheduler, kind, clip, set_alpha_to_one=True, timestep_spacing="leading"
    )
    s.set_timesteps(steps)
    return s


def model(x, t):
    """A smooth, t-dependent stand-in for a denoiser (only its determinism matters)."""
    return 0.5 * torch.sin(x) - 0.002 * t.view(-1, 1, 1)


def close(a, b, tol=TOL, rtol=0.0):
    torch.testing.assert_close(
        torch.as_tensor(a).double(), torch.as_tensor(b).double(), rtol=rtol, atol=tol
    )


def test_cosine_schedule_matches_squaredcos_cap_v2():
    s = ddpm_scheduler(exact=False)  # diffusers' own float32 schedule
    close(cosine_beta_schedule(T), s.betas)
    d = GaussianDiffusion(T, "eps")
    close(d.alphas_cumprod, s.alphas_cumprod)
    assert cosine_beta_schedule(T).dtype == torch.float64 and d.betas.dtype == torch.float32
    assert cosine_beta_schedule(T).max() == pytest.approx(0.999)  # the last beta is clipped


def test_q_sample_and_v_target_match_add_noise_and_get_velocity():
    s, d = ddpm_scheduler(exact=False), GaussianDiffusion(T, "v")
    g = torch.Generator().manual_seed(0)
    x0, noise = torch.randn(2, T, 8, 3, generator=g, dtype=torch.float64).unbind(0)
    t = torch.arange(T)  # every timestep, one sample each
    close(d.q_sample(x0, t, noise), s.add_noise(x0, noise, t))
    sa, s1m = (
        d.sqrt_alphas_cumprod[t].view(-1, 1, 1),
        d.sqrt_one_minus_alphas_cumprod[t].view(-1, 1, 1),
    )
    close(v_target(x0, noise, sa, s1m), s.get_velocity(x0, noise, t))


@pytest.mark.parametrize("kind", list(KINDS))
def test_x0_recovery_matches_pred_original_sample(kind):
    s, d = ddpm_scheduler(kind), GaussianDiffusion(T, kind, dtype=F64)
    g = torch.Generator().manual_seed(1)
    x_t, out = torch.randn(2, 1, 8, 3, generator=g, dtype=torch.float64).unbind(0)
    for t in range(T):
        ref = s.step(out, t, x_t, generator=torch.Generator().manual_seed(0)).pred_original_sample
        ours = predict(
            kind, out, x_t, d.sqrt_alphas_cumprod[t], d.sqrt_one_minus_alphas_cumprod[t]
        ).x0
        close(ours, ref)


def diffusers_mean_and_variance(s, out, t, x_t):
    """diffusers' step returns mean + std z; subtract the same z drawn from the same seed."""
    var = s._get_variance(t).double()
    z = torch.randn(x_t.shape, generator=torch.Generator().manual_seed(t), dtype=x_t.dtype)
    prev = s.step(out, t, x_t, generator=torch.Generator().manual_seed(t)).prev_sample
    return prev - (var.sqrt() * z if t > 0 else 0), var


@pytest.mark.parametrize("kind", list(KINDS))
@pytest.mark.parametrize("clip", [False, True])
@pytest.mark.parametrize("eta, variance_type", [(0.0, "fixed_small"), (1.0, "fixed_large")])
def test_posterior_mean_and_variance_match_ddpm_scheduler(kind, clip, eta, variance_type):
    """eta = 0 is fixed_small; diffusers clamps it at 1e-20 at t = 0, where ours is exactly 0
    (the log-variance is clipped there the same way). eta = 1 is fixed_large: beta_t at every
    t, t = 0 included, as ours (the original DDPM code instead used posterior_variance[1] at
    t = 0 in its log-likelihood). Neither adds noise at t = 0, so we compare every t."""
    s = ddpm_scheduler(kind, variance_type, clip)
    d = GaussianDiffusion(T, kind, eta=eta, clip_denoised=clip, dtype=F64)
    g = torch.Generator().manual_seed(2)
    x_t, out = torch.randn(2, 1, 8, 3, generator=g, dtype=torch.float64).unbind(0)
    for t in range(T):
        mean_ref, var_ref = diffusers_mean_and_variance(s, out, t, x_t)
        step = d.p_mean_variance(lambda x, tt: out, x_t, torch.tensor([t]))
        close(step.mean, mean_ref)
        close(step.variance.squeeze(), var_ref)
        close(step.log_variance.squeeze(), var_ref.clamp(min=1e-20).log())
    if eta == 1.0:
        close(d.posterior_variance, d.betas)


def test_posterior_variance_eta_interpolates_small_and_large():
    small, large = (
        ddpm_scheduler(variance_type="fixed_small"),
        ddpm_scheduler(variance_type="fixed_large"),
    )
    d = GaussianDiffusion(T, "eps", eta=0.5, dtype=F64)
    ref = torch.stack(
        [0.5 * small._get_variance(t) + 0.5 * large._get_variance(t) for t in range(1, T)]
    )
    close(d.posterior_variance[1:], ref)


@pytest.mark.parametrize("kind", list(KINDS))
def test_strided_ddpm_run_matches_ddpm_scheduler_with_fewer_steps(kind):
    """diffusers' DDPMScheduler.set_timesteps(S) respaces the posterior exactly as we do."""
    s, d = (
        ddpm_scheduler(kind, "fixed_small"),
        GaussianDiffusion(T, kind, clip_denoised=False, dtype=F64),
    )
    s.set_timesteps(20)
    g = torch.Generator().manual_seed(4)
    x = torch.randn(2, 8, 3, generator=g, dtype=torch.float64)
    ref = x
    for t in s.timesteps:
        ref = s.step(model(ref, t.expand(2)), t, ref, generator=g).prev_sample
    ours = d.sample(
        model,
        None,
        (2, 8, 3),
        timesteps=s.timesteps.tolist(),
        generator=torch.Generator().manual_seed(4),
    )
    close(ours, ref)


@pytest.mark.parametrize("kind", list(KINDS))
def test_full_ddpm_run_matches_ddpm_scheduler(kind):
    """Same seed, same draws: x_T, then one z per step t > 0 (no noise at t = 0)."""
    s, d = ddpm_scheduler(kind, "fixed_small", clip=True), GaussianDiffusion(T, kind, dtype=F64)
    g = torch.Generator().manual_seed(5)
    ref = torch.randn(2, 8, 3, generator=g, dtype=torch.float64)
    for t in range(T - 1, -1, -1):
        ref = s.step(model(ref, torch.tensor([t, t])), t, ref, generator=g).prev_sample
    ours = d.sample(model, None, (2, 8, 3), generator=torch.Generator().manual_seed(5))
    close(ours, ref)


@pytest.mark.parametrize("kind", list(KINDS))
@pytest.mark.parametrize("clip", [False, True])
@pytest.mark.parametrize("eta", [0.0, 0.5, 1.0])
def test_ddim_step_matches_ddim_scheduler(kind, clip, eta):
    s = ddim_scheduler(kind, clip, steps=10)
    d = GaussianDiffusion(T, kind, clip_denoised=clip, dtype=F64)
    g = torch.Generator().manual_seed(6)
    x_t, out, z = torch.randn(3, 2, 8, 3, generator=g, dtype=torch.float64).unbind(0)
    for t in s.timesteps.tolist():
        prev = t - T // 10
        ref = s.step(
            out, t, x_t, eta=eta, use_clipped_model_output=True, variance_noise=z
        ).prev_sample
        plan = d.sampling_plan([t, prev] if prev >= 0 else [t], "ddim", ddim_eta=eta)
        x0 = predict(kind, out, x_t, plan.sqrt_abar[0], plan.sqrt_1m_abar[0]).x0
        x0 = x0.clamp(-1, 1) if clip else x0
        ours = plan.c_x0[0] * x0 + plan.c_xt[0] * x_t + (plan.std[0] * z if plan.noisy[0] else 0)
        close(ours, ref)


@pytest.mark.parametrize("kind", list(KINDS))
def test_deterministic_ddim_run_matches_ddim_scheduler(kind):
    s = ddim_scheduler(kind, clip=True, steps=10)
    d = GaussianDiffusion(T, kind, dtype=F64)
    x = torch.randn(2, 8, 3, generator=torch.Generator().manual_seed(7), dtype=torch.float64)
    ref = x
    for t in s.timesteps:
        ref = s.step(
            model(ref, t.expand(2)), t, ref, eta=0.0, use_clipped_model_output=True
        ).prev_sample
    ours = d.sample(
        model,
        None,
        (2, 8, 3),
        sampler="ddim",
        timesteps=s.timesteps.tolist(),
        generator=torch.Generator().manual_seed(7),
    )
    close(ours, ref)
