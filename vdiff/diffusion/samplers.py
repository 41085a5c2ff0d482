"""One reverse step t -> s (s < t, possibly several training steps apart) as coefficients.

Every sampler here is linear in (x0_hat, x_t): x_s = c_x0 x0_hat + c_xt x_t + std z, so a
sampling run is a table of numbers computed once, in float64, before the loop. The
functions take abar_t, abar_s as float64 tensors [S] and return (c_x0, c_xt, var), each [S].
"""

import torch

Tensor = torch.Tensor


def ddpm_coefficients(abar_t: Tensor, abar_s: Tensor, eta: float) -> tuple[Tensor, Tensor, Tensor]:
    """Ancestral step from the posterior q(x_s | x_t, x0) (Ho et al. 2020, eq. 7; paper eq. 4).

    With beta = 1 - abar_t / abar_s (= beta_t when s = t - 1; for s < t - 1 this is the
    respacing of Nichol & Dhariwal 2021, sec. 4):
      mu    = sqrt(abar_s) beta / (1 - abar_t) x0_hat + sqrt(1 - beta) (1 - abar_s) / (1 - abar_t) x_t
      var   = (1 - eta) beta (1 - abar_s) / (1 - abar_t) + eta beta        (paper eq. 3)
    eta = 0 is the posterior variance, eta = 1 is beta (diffusers' fixed_small / fixed_large).
    """
    beta = 1 - abar_t / abar_s
    c_x0 = abar_s.sqrt() * beta / (1 - abar_t)
    c_xt = (1 - beta).sqrt() * (1 - abar_s) / (1 - abar_t)
    var = (1 - eta) * beta * (1 - abar_s) / (1 - abar_t) + eta * beta
    return c_x0, c_xt, var


def ddim_coefficients(abar_t: Tensor, abar_s: Tensor, eta: float) -> tuple[Tensor, Tensor, Tensor]:
    """DDIM step (Song et al. 2021, eq. 12 and 16), with eps_hat re-derived from the (clipped) x0_hat.

      sigma^2 = eta^2 (1 - abar_s) / (1 - abar_t) (1 - abar_t / abar_s)
      x_s     = sqrt(abar_s) x0_hat + sqrt(1 - abar_s - sigma^2) eps_hat + sigma z,
      eps_hat = (x_t - sqrt(abar_t) x0_hat) / sqrt(1 - abar_t)
    eta = 0 is deterministic (DDIM), eta = 1 has the DDPM posterior variance.
    """
    var = eta**2 * (1 - abar_s) / (1 - abar_t) * (1 - abar_t / abar_s)
    c_xt = (1 - abar_s - var).clamp(min=0).sqrt() / (1 - abar_t).sqrt()
    c_x0 = abar_s.sqrt() - c_xt * abar_t.sqrt()
    return c_x0, c_xt, var


SAMPLERS = {"ddpm": ddpm_coefficients, "ddim": ddim_coefficients}
