"""Gaussian diffusion over trajectories [B, H, D]: forward noising, reverse steps, sampling, loss.

Timesteps are 0-based as in Diffuser's code: index t = 0..T-1 has beta_t, abar_t = prod_{k<=t}
alpha_k and abar_{-1} = 1 (the paper's t = 1..T). The denoiser is any callable
`model(x_t [B, H, D], t [B] long) -> [B, H, D]`, read according to `parameterization`.
"""

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import nn

from .conditioning import Conditioning
from .parameterization import Prediction, get_parameterization, v_target
from .samplers import SAMPLERS
from .schedules import cosine_beta_schedule
from .weights import timestep_weights

Tensor = torch.Tensor
Denoiser = Callable[[Tensor, Tensor], Tensor]

LOG_VARIANCE_FLOOR = 1e-20  # Diffuser's posterior_log_variance_clipped: log(max(var, 1e-20))


@dataclass(frozen=True)
class BaseLoss:
    fn: Callable[[Tensor, Tensor], Tensor]  # elementwise
    power: float  # the loss is |error|^power (used to convert timestep weightings)


LOSSES = {
    "l1": BaseLoss(lambda out, y: (out - y).abs(), 1.0),
    "l2": BaseLoss(lambda out, y: (out - y) ** 2, 2.0),
}


def _paper_vlb_weight(betas: Tensor, alphas: Tensor, abar: Tensor, sigma2: Tensor) -> Tensor:
    # w_t = beta_t^2 / (2 sigma_t^2 (1 - abar_t) alpha_t) for t > 0, w_0 := w_1 (the paper):
    # with eta = 0, sigma_0^2 = 0 and the formula is infinite at t = 0. This is the eps-VLB
    # weight of Ho et al. eq. 12; the paper uses it for x0 too, where the true VLB weight
    # would differ.
    w = betas**2 / (2 * sigma2 * (1 - abar) * alphas)
    w[0] = w[1]
    return w


def _unit_vlb_weight(betas: Tensor, alphas: Tensor, abar: Tensor, sigma2: Tensor) -> Tensor:
    return torch.ones_like(betas)  # the paper: w_t = 1 for v


VLB_WEIGHTS = {"eps": _paper_vlb_weight, "x0": _paper_vlb_weight, "v": _unit_vlb_weight}


class ReverseStep(NamedTuple):
    mean: Tensor  # [B, H, D]
    variance: Tensor  # [B, 1, 1]
    log_variance: Tensor  # [B, 1, 1], clipped at log(1e-20)
    x0: Tensor  # [B, H, D], clipped to [-1, 1] when clip_denoised


@dataclass(frozen=True)
class SamplingPlan:
    """Everything one sampling run needs per step, computed once (float64, then Python floats)."""

    timesteps: Tensor  # [S] long, descending, on the sampling device
    sqrt_abar: tuple[float, ...]  # at each step's t
    sqrt_1m_abar: tuple[float, ...]
    c_x0: tuple[float, ...]  # x_s = c_x0 x0_hat + c_xt x_t + std z
    c_xt: tuple[float, ...]
    std: tuple[float, ...]
    noisy: tuple[bool, ...]  # False where no noise is added (the last step, deterministic DDIM)


class GaussianDiffusion(nn.Module):
    """Cosine-schedule diffusion with eps / x0 / v parameterizations (see module docstring).

    eta: the paper's v_posterior, sigma_t^2 = (1 - eta) beta_t (1 - abar_{t-1}) / (1 - abar_t)
        + eta beta_t (eq. 3). clip_denoised: clip x0_hat to [-1, 1] in reverse steps.
    loss_type: "l1" | "l2". vlb_term: add the paper's w_t L term. timestep_weighting: a name
        in weights.TIMESTEP_WEIGHTINGS, independent of the parameterization. action_dim: the
        number of leading action entries of a row (only for the "a0_loss" diagnostic).
    dtype: of the buffers (computed in float64 either way). Build with torch.float64 to work
        in float64: `.double()` only casts the float32-rounded values.
    """

    def __init__(
        self,
        n_timesteps: int,
        parameterization: str,
        eta: float = 0.0,
        clip_denoised: bool = True,
        loss_type: str = "l2",
        vlb_term: bool = False,
        timestep_weighting: str = "none",
        action_dim: int = 2,
        dtype: torch.dtype = torch.float32,
    ):
        super().__init__()
        if n_timesteps < 2:
            raise ValueError(f"n_timesteps must be >= 2, got {n_timesteps}")
        if not 0.0 <= eta <= 1.0:
            raise ValueError(f"eta (v_posterior) must be in [0, 1], got {eta}")
        if loss_type not in LOSSES:
            raise ValueError(f"unknown loss_type {loss_type!r}; choose one of {sorted(LOSSES)}")
        if action_dim < 0:
            raise ValueError(f"action_dim must be >= 0, got {action_dim}")
        self.kind = get_parameterization(parameterization)
        self.n_timesteps = n_timesteps
        self.parameterization = parameterization
        self.eta = float(eta)
        self.clip_denoised = clip_denoised
        self.loss_type = loss_type
        self.base_loss = LOSSES[loss_type]
        self.vlb_term = vlb_term
        self.timestep_weighting = timestep_weighting
        self.action_dim = action_dim

        # the schedule in float64; buffers hold float32 copies that move with .to(device)
        betas = cosine_beta_schedule(n_timesteps)  # [T]
        alphas = 1 - betas
        abar = torch.cumprod(alphas, 0)
        abar_prev = torch.cat([abar.new_ones(1), abar[:-1]])
        coef1, coef2, var = SAMPLERS["ddpm"](abar, abar_prev, self.eta)  # posterior, eq. 3-4
        sa, s1m = abar.sqrt(), (1 - abar).sqrt()
        snr = abar / (1 - abar)
        self._abar64 = abar  # CPU float64, for sampling plans at any stride
        self._plans: dict[tuple, SamplingPlan] = {}
        buffers = {
            "betas": betas,
            "alphas_cumprod": abar,
            "alphas_cumprod_prev": abar_prev,
            "sqrt_alphas_cumprod": sa,
            "sqrt_one_minus_alphas_cumprod": s1m,
            "snr": snr,
            "posterior_mean_coef1": coef1,
            "posterior_mean_coef2": coef2,
            "posterior_variance": var,
            "posterior_log_variance_clipped": var.clamp(min=LOG_VARIANCE_FLOOR).log(),
            "loss_timestep_weights": timestep_weights(
                timestep_weighting, snr, self.kind.x0_error_scale(sa, s1m), self.base_loss.power
            ),
            "vlb_weights": VLB_WEIGHTS[parameterization](betas, alphas, abar, var),
        }
        for name, value in buffers.items():
            # not persistent: a pure function of the constructor arguments
            self.register_buffer(name, value.to(dtype), persistent=False)

    def extra_repr(self) -> str:
        return (
            f"n_timesteps={self.n_timesteps}, parameterization={self.parameterization!r}, "
            f"eta={self.eta}, clip_denoised={self.clip_denoised}, loss_type={self.loss_type!r}, "
            f"vlb_term={self.vlb_term}, timestep_weighting={self.timestep_weighting!r}"
        )

    # ---- forward process and one reverse step ------------------------------------------

    def _at(self, buf: Tensor, t: Tensor) -> Tensor:
        return buf[t].view(-1, 1, 1)  # [B] -> [B, 1, 1]

    def _scales(self, t: Tensor) -> tuple[Tensor, Tensor]:
        return self._at(self.sqrt_alphas_cumprod, t), self._at(
            self.sqrt_one_minus_alphas_cumprod, t
        )

    def q_sample(self, x0: Tensor, t: Tensor, noise: Tensor | None = None) -> Tensor:
        """x_t = sqrt(abar_t) x0 + sqrt(1 - abar_t) eps (eq. 1); x0, noise [B, H, D], t [B] long."""
        noise = torch.randn_like(x0) if noise is None else noise
        sa, s1m = self._scales(t)
        return sa * x0 + s1m * noise

    def predict(self, model_out: Tensor, x_t: Tensor, t: Tensor) -> Prediction:
        """The network output at timesteps t [B] read as (x0_hat, eps_hat), unclipped."""
        sa, s1m = self._scales(t)
        return Prediction(
            self.kind.to_x0(x_t, model_out, sa, s1m), self.kind.to_eps(x_t, model_out, sa, s1m)
        )

    def p_mean_variance(self, model: Denoiser, x_t: Tensor, t: Tensor) -> ReverseStep:
        """The paper's Algorithm 1 for one full-chain step t -> t-1; x_t [B, H, D], t [B] long."""
        sa, s1m = self._scales(t)
        x0 = self.kind.to_x0(x_t, model(x_t, t), sa, s1m)
        if self.clip_denoised:
            x0 = x0.clamp(-1.0, 1.0)
        mean = (
            self._at(self.posterior_mean_coef1, t) * x0
            + self._at(self.posterior_mean_coef2, t) * x_t
        )
        return ReverseStep(
            mean,
            self._at(self.posterior_variance, t),
            self._at(self.posterior_log_variance_clipped, t),
            x0,
        )

    # ---- sampling ------------------------------------------------------------------------

    def sampling_timesteps(self, steps: int | None = None, t_start: int | None = None) -> list[int]:
        """`steps` timesteps spread evenly over t_start..0 (both included), descending.

        Defaults: t_start = T - 1 (sampling from noise), steps = t_start + 1 (every step).
        """
        t_start = self.n_timesteps - 1 if t_start is None else int(t_start)
        if not 0 <= t_start < self.n_timesteps:
            raise ValueError(f"t_start must be in [0, {self.n_timesteps - 1}], got {t_start}")
        steps = t_start + 1 if steps is None else int(steps)
        if not 1 <= steps <= t_start + 1:
            raise ValueError(
                f"steps must be in [1, {t_start + 1}] (t_start={t_start}), got {steps}"
            )
        return torch.linspace(t_start, 0, steps, dtype=torch.float64).round().long().tolist()

    def sampling_plan(
        self,
        timesteps: Sequence[int],
        sampler: str = "ddpm",
        ddim_eta: float = 0.0,
        device: torch.device | str | None = None,
    ) -> SamplingPlan:
        """Per-step coefficients for descending `timesteps`; the last step goes to abar = 1.

        "ddpm" uses the model's eta (v_posterior); "ddim" uses ddim_eta in [0, 1]. Cached.
        """
        if sampler not in SAMPLERS:
            raise ValueError(f"unknown sampler {sampler!r}; choose one of {sorted(SAMPLERS)}")
        if not 0.0 <= ddim_eta <= 1.0:
            raise ValueError(f"ddim_eta must be in [0, 1], got {ddim_eta}")
        ts = [int(t) for t in timesteps]
        if not ts or any(a <= b for a, b in zip(ts, ts[1:], strict=False)):
            raise ValueError(f"timesteps must be non-empty and strictly descending, got {ts}")
        if not 0 <= ts[-1] <= ts[0] < self.n_timesteps:
            raise ValueError(f"timesteps must lie in [0, {self.n_timesteps - 1}], got {ts}")
        device = torch.device(self.betas.device if device is None else device)
        eta = {"ddpm": self.eta, "ddim": float(ddim_eta)}[sampler]
        key = (tuple(ts), sampler, eta, str(device))
        if key not in self._plans:
            abar_t = self._abar64[ts]  # [S]
            abar_s = torch.cat([abar_t[1:], abar_t.new_ones(1)])  # after the last step: clean
            c_x0, c_xt, var = SAMPLERS[sampler](abar_t, abar_s, eta)
            std = (0.5 * var.clamp(min=LOG_VARIANCE_FLOOR).log()).exp()
            noisy = (var > 0).tolist()
            noisy[-1] = False  # no noise at the last step (t = 0)
            with torch.inference_mode(False):  # a normal tensor, usable outside inference mode
                ts_dev = torch.tensor(ts, dtype=torch.long, device=device)
            if len(self._plans) > 64:
                self._plans.clear()
            self._plans[key] = SamplingPlan(
                timesteps=ts_dev,
                sqrt_abar=tuple(abar_t.sqrt().tolist()),
                sqrt_1m_abar=tuple((1 - abar_t).sqrt().tolist()),
                c_x0=tuple(c_x0.tolist()),
                c_xt=tuple(c_xt.tolist()),
                std=tuple(std.tolist()),
                noisy=tuple(noisy),
            )
        return self._plans[key]

    @torch.no_grad()
    def sample(
        self,
        model: Denoiser,
        cond: Conditioning | None,
        shape: Sequence[int],
        steps: int | None = None,
        sampler: str = "ddpm",
        ddim_eta: float = 0.0,
        generator: torch.Generator | None = None,
        x_init: Tensor | None = None,
        t_start: int | None = None,
        timesteps: Sequence[int] | None = None,
        return_chain: bool = False,
    ) -> Tensor | tuple[Tensor, Tensor]:
        """Sample x0 [B, H, D] on this module's device.

        steps: number of reverse steps (default all, T); fewer gives a strided DDPM (respaced
            posterior) or DDIM run over evenly spaced timesteps. timesteps: explicit descending
            timesteps instead of `steps`.
        x_init, t_start: warm start from a previous plan [B, H, D], re-noised to t_start by
            q_sample, then denoised from t_start (default T - 1).
        cond: applied to the initial x and after every step. generator: on this module's
            device. return_chain: also return every x [B, S + 1, H, D].
        Call it under torch.inference_mode() for speed; it runs under no_grad regardless.
        """
        shape = tuple(shape)
        if len(shape) != 3:
            raise ValueError(f"shape must be (B, H, D), got {shape}")
        if cond is not None and (
            cond.mask.shape[1:] != shape[1:] or cond.mask.shape[0] not in (1, shape[0])
        ):
            raise ValueError(
                f"conditioning of shape {tuple(cond.mask.shape)} does not fit samples of shape {shape}"
            )
        if t_start is not None and x_init is None:
            raise ValueError("t_start needs x_init (the plan to re-noise)")
        if x_init is not None and tuple(x_init.shape) != shape:
            raise ValueError(f"x_init has shape {tuple(x_init.shape)}, expected {shape}")
        if timesteps is None:
            timesteps = self.sampling_timesteps(steps, t_start)
        elif steps is not None or t_start is not None:
            raise ValueError("give either timesteps or steps / t_start, not both")
        device = self.betas.device
        plan = self.sampling_plan(timesteps, sampler, ddim_eta, device)
        dtype = self.betas.dtype if x_init is None else x_init.dtype

        x = torch.randn(shape, generator=generator, device=device, dtype=dtype)  # [B, H, D]
        if x_init is not None:  # q_sample at the first timestep, eq. 1
            x = plan.sqrt_abar[0] * x_init.to(device) + plan.sqrt_1m_abar[0] * x
        x = x if cond is None else cond.apply(x)
        chain = [x] if return_chain else None
        t_all = plan.timesteps.view(-1, 1).expand(-1, shape[0]).unbind(0)  # S views [B], no copies
        for i, t in enumerate(t_all):
            out = model(x, t).to(dtype)  # the sampler state keeps its dtype under autocast
            x0 = self.kind.to_x0(x, out, plan.sqrt_abar[i], plan.sqrt_1m_abar[i])
            if self.clip_denoised:
                x0 = x0.clamp(-1.0, 1.0)
            # x_s = c_x0 x0_hat + c_xt x_t (+ std z); in place on fresh tensors only
            x_next = (x0 * plan.c_x0[i]).add_(x, alpha=plan.c_xt[i])
            if plan.noisy[i]:
                noise = torch.randn(shape, generator=generator, device=device, dtype=dtype)
                x_next.add_(noise, alpha=plan.std[i])
            x = x_next if cond is None else cond.apply(x_next)
            if chain is not None:
                chain.append(x)
        return (x, torch.stack(chain, 1)) if chain is not None else x

    # ---- training loss -------------------------------------------------------------------

    def loss(
        self,
        model: Denoiser,
        x0: Tensor,
        cond: Conditioning | None = None,
        weights: Tensor | None = None,
        t: Tensor | None = None,
        noise: Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> tuple[Tensor, dict[str, Tensor]]:
        """Diffusion loss on clean trajectories x0 [B, H, D]; returns (scalar, info).

        x_t's conditioned entries are overwritten with the clean values before the model sees
        them (Diffuser), and excluded from the loss by the mask for every parameterization
        (the seed instead overwrote the network output, which is only right for x0). The
        elementwise loss is weighted by W [H, D] (`weights`, default ones) and averaged over
        all B * H * D entries as in Diffuser's WeightedLoss, so for x0 the value equals the
        seed's. t [B] long and noise [B, H, D] are drawn when not given.
        info (detached): "a0_loss" (unweighted loss on the first action), "vlb" (the VLB term,
        0 when off) and masked MSEs "x0_mse", "eps_mse", "v_mse" of the model's estimates.
        """
        B, H, D = x0.shape
        if weights is None:
            weights = x0.new_ones(H, D)
        elif tuple(weights.shape) != (H, D):
            raise ValueError(f"weights must be [H={H}, D={D}], got {tuple(weights.shape)}")
        if t is None:
            t = torch.randint(0, self.n_timesteps, (B,), device=x0.device, generator=generator)
        if noise is None:
            noise = torch.randn(x0.shape, generator=generator, device=x0.device, dtype=x0.dtype)
        sa, s1m = self._scales(t)
        x_t = sa * x0 + s1m * noise  # eq. 1
        free = weights.to(x0)[None]  # [1, H, D], W with the conditioned entries zeroed below
        if cond is not None:
            x_t = cond.apply(x_t)
            free = free * (~cond.mask)  # [B, H, D]
        out = model(x_t, t)
        elementwise = self.base_loss.fn(out, self.kind.target(x0, noise, sa, s1m))  # [B, H, D]
        per_sample = (elementwise * free).mean(dim=(1, 2))  # [B]
        loss = (self.loss_timestep_weights[t] * per_sample).mean()
        vlb = (self.vlb_weights[t] * per_sample).mean() if self.vlb_term else loss.new_zeros(())

        with torch.no_grad():
            pred_x0 = self.kind.to_x0(x_t, out, sa, s1m)
            pred_eps = self.kind.to_eps(x_t, out, sa, s1m)
            keep = torch.ones_like(x0) if cond is None else (~cond.mask).to(x0.dtype).expand_as(x0)
            n_free = keep.sum().clamp(min=1)

            def masked_mse(a: Tensor, b: Tensor) -> Tensor:
                return ((a - b) ** 2 * keep).sum() / n_free

            info = {
                "a0_loss": elementwise[:, 0, : self.action_dim].mean().detach(),
                "vlb": vlb.detach(),
                "x0_mse": masked_mse(pred_x0, x0),
                "eps_mse": masked_mse(pred_eps, noise),
                "v_mse": masked_mse(
                    v_target(pred_x0, pred_eps, sa, s1m), v_target(x0, noise, sa, s1m)
                ),
            }
        return loss + vlb, info
