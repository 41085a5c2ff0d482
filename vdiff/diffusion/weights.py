"""Loss weights: elementwise over the trajectory (W [H, D]) and over diffusion timesteps."""

from collections.abc import Callable, Mapping

import torch

Tensor = torch.Tensor


def loss_weights(
    horizon: int,
    action_dim: int,
    obs_dim: int,
    discount: float = 1.0,
    action_weight: float = 1.0,
    dim_weights: Mapping[int, float] | None = None,
) -> Tensor:
    """Diffuser's get_loss_weights: W [H, D] float32 for rows `[action, state]`.

    W[h, j] = discount^h / mean_h(discount^h) * w_dim[j]; `dim_weights` maps observation
    indices (0 = x, ...) to factors in w_dim. Then W[0, :action_dim] = action_weight (set,
    not multiplied, as in Diffuser), the weight on the first action, which is what the
    policy executes.
    """
    if horizon < 1 or action_dim < 0 or obs_dim < 1:
        raise ValueError(
            f"bad sizes: horizon={horizon}, action_dim={action_dim}, obs_dim={obs_dim}"
        )
    if discount <= 0:
        raise ValueError(f"discount must be > 0, got {discount}")
    w_dim = torch.ones(action_dim + obs_dim, dtype=torch.float64)  # [D]
    for j, w in (dim_weights or {}).items():
        if not 0 <= j < obs_dim:
            raise ValueError(f"dim_weights key {j} is not an observation index in [0, {obs_dim})")
        w_dim[action_dim + j] *= w
    discounts = discount ** torch.arange(horizon, dtype=torch.float64)  # [H]
    discounts = discounts / discounts.mean()
    w = discounts[:, None] * w_dim[None, :]  # [H, D]
    w[0, :action_dim] = action_weight
    return w.float()


# Timestep weightings lambda(snr) multiply the squared error in x0 units, ||x0 - x0_hat||^2,
# so one name means the same objective whatever the network predicts. Since
# ||eps err||^2 = snr ||x0 err||^2 and ||v err||^2 = (snr + 1) ||x0 err||^2, the plain losses
# of the three kinds are "uniform" (x0), "snr" (eps) and "snr_plus_one" (v). "none" means no
# reweighting: each kind's own unweighted loss (Diffuser, the paper). snr = abar / (1 - abar).
TIMESTEP_WEIGHTINGS: dict[str, Callable[[Tensor], Tensor] | None] = {
    "none": None,
    "uniform": torch.ones_like,
    "snr": lambda snr: snr,
    "snr_plus_one": lambda snr: snr + 1,
    "truncated_snr": lambda snr: snr.clamp(min=1.0),  # max(snr, 1), Salimans & Ho 2022
    "min_snr_5": lambda snr: snr.clamp(max=5.0),  # min(snr, 5), Hang et al. 2023
}


def timestep_weights(name: str, snr: Tensor, x0_error_scale: Tensor, power: float) -> Tensor:
    """Per-timestep factor [T] on a kind's elementwise loss |target - out|^power.

    With c = x0_error_scale (|x0 err| = c |out err|) the loss in x0 units is c^power |out err|^power,
    so the factor is (lambda(snr) c^2)^(power / 2): for l2 exactly lambda * ||x0 err||^2, and
    for l1 the same equivalences between kinds hold.
    """
    if name not in TIMESTEP_WEIGHTINGS:
        raise ValueError(
            f"unknown timestep_weighting {name!r}; choose one of {sorted(TIMESTEP_WEIGHTINGS)}"
        )
    fn = TIMESTEP_WEIGHTINGS[name]
    if fn is None:
        return torch.ones_like(snr)
    return (fn(snr) * x0_error_scale**2) ** (power / 2)
