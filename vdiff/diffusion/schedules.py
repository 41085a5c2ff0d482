"""Noise schedules. Computed in float64; GaussianDiffusion stores float32 copies."""

import math

import torch


def cosine_beta_schedule(
    n_timesteps: int, s: float = 0.008, max_beta: float = 0.999
) -> torch.Tensor:
    """Cosine schedule of Nichol & Dhariwal (2021), eq. 17, as Diffuser's cosine_beta_schedule.

    abar(u) = f(u) / f(0), f(u) = cos^2((u + s) / (1 + s) * pi / 2), u = k / T, k = 0..T;
    beta_k = 1 - abar(k / T) / abar((k - 1) / T), clipped to [0, max_beta] (the last beta would
    otherwise be 1). Returns betas [T] float64 (diffusers calls this "squaredcos_cap_v2").
    """
    if n_timesteps < 1:
        raise ValueError(f"n_timesteps must be >= 1, got {n_timesteps}")
    if not 0.0 < max_beta <= 1.0:
        raise ValueError(f"max_beta must be in (0, 1], got {max_beta}")
    u = torch.arange(n_timesteps + 1, dtype=torch.float64) / n_timesteps  # [T + 1]
    f = torch.cos((u + s) / (1 + s) * math.pi / 2) ** 2
    abar = f / f[0]
    betas = 1 - abar[1:] / abar[:-1]  # [T]
    return betas.clamp(0.0, max_beta)
