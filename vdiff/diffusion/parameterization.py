"""What the network predicts: eps (noise), x0 (clean sample) or v (velocity).

All conversions follow from the forward process x_t = sqrt(abar) x0 + sqrt(1 - abar) eps
(paper eq. 1) and the velocity v = sqrt(abar) eps - sqrt(1 - abar) x0 (Salimans & Ho 2022).
`sa` = sqrt(abar_t) and `s1m` = sqrt(1 - abar_t) are tensors broadcastable to x ([B, 1, 1]
in training) or plain floats (one timestep for the whole batch while sampling).

Each kind is one `Parameterization` in `PARAMETERIZATIONS`; samplers and losses look the
kind up once and call its functions, so no code branches on the kind.
"""

from collections.abc import Callable
from dataclasses import dataclass

import torch

Tensor = torch.Tensor
Scale = Tensor | float


def eps_to_x0(x_t: Tensor, eps: Tensor, sa: Scale, s1m: Scale) -> Tensor:
    # x0 = (x_t - sqrt(1 - abar) eps) / sqrt(abar)
    return (x_t - s1m * eps) / sa


def x0_to_eps(x_t: Tensor, x0: Tensor, sa: Scale, s1m: Scale) -> Tensor:
    # eps = (x_t - sqrt(abar) x0) / sqrt(1 - abar)
    return (x_t - sa * x0) / s1m


def v_target(x0: Tensor, eps: Tensor, sa: Scale, s1m: Scale) -> Tensor:
    # v = sqrt(abar) eps - sqrt(1 - abar) x0
    return sa * eps - s1m * x0


def v_to_x0(x_t: Tensor, v: Tensor, sa: Scale, s1m: Scale) -> Tensor:
    # x0 = sqrt(abar) x_t - sqrt(1 - abar) v  (paper, Model Parameterization (iii))
    return sa * x_t - s1m * v


def v_to_eps(x_t: Tensor, v: Tensor, sa: Scale, s1m: Scale) -> Tensor:
    # eps = sqrt(1 - abar) x_t + sqrt(abar) v
    return s1m * x_t + sa * v


@dataclass(frozen=True)
class Prediction:
    """The network output read as both estimates: x0_hat and eps_hat, each [B, H, D]."""

    x0: Tensor
    eps: Tensor


@dataclass(frozen=True)
class Parameterization:
    """One kind of network output.

    to_x0 / to_eps: (x_t, model_out, sa, s1m) -> estimate.
    target: (x0, eps, sa, s1m) -> what the network is trained to output.
    x0_error_scale: (sa, s1m) -> c with |x0 - x0_hat| = c |target - model_out|; it turns a
        loss on this kind's target into a loss in x0 units (used by the timestep weightings).
    """

    name: str
    to_x0: Callable[[Tensor, Tensor, Scale, Scale], Tensor]
    to_eps: Callable[[Tensor, Tensor, Scale, Scale], Tensor]
    target: Callable[[Tensor, Tensor, Scale, Scale], Tensor]
    x0_error_scale: Callable[[Scale, Scale], Scale]


def _identity(x_t: Tensor, out: Tensor, sa: Scale, s1m: Scale) -> Tensor:
    return out


PARAMETERIZATIONS: dict[str, Parameterization] = {
    "eps": Parameterization(
        name="eps",
        to_x0=eps_to_x0,
        to_eps=_identity,
        target=lambda x0, eps, sa, s1m: eps,
        x0_error_scale=lambda sa, s1m: s1m / sa,  # x0 err = -(s1m / sa) eps err
    ),
    "x0": Parameterization(
        name="x0",
        to_x0=_identity,
        to_eps=x0_to_eps,
        target=lambda x0, eps, sa, s1m: x0,
        x0_error_scale=lambda sa, s1m: 1.0,
    ),
    "v": Parameterization(
        name="v",
        to_x0=v_to_x0,
        to_eps=v_to_eps,
        target=v_target,
        x0_error_scale=lambda sa, s1m: s1m,  # x0 err = -s1m v err
    ),
}


def get_parameterization(kind: str) -> Parameterization:
    if kind not in PARAMETERIZATIONS:
        raise ValueError(
            f"unknown parameterization {kind!r}; choose one of {sorted(PARAMETERIZATIONS)}"
        )
    return PARAMETERIZATIONS[kind]


def predict(
    kind: str, model_out: Tensor, x_t: Tensor, sqrt_abar: Scale, sqrt_1m_abar: Scale
) -> Prediction:
    """Read the network output `model_out` [B, H, D] of the given kind as (x0_hat, eps_hat)."""
    p = get_parameterization(kind)
    return Prediction(
        x0=p.to_x0(x_t, model_out, sqrt_abar, sqrt_1m_abar),
        eps=p.to_eps(x_t, model_out, sqrt_abar, sqrt_1m_abar),
    )


def target(kind: str, x0: Tensor, eps: Tensor, sqrt_abar: Scale, sqrt_1m_abar: Scale) -> Tensor:
    """The training target of the given kind for clean x0 and the noise eps that made x_t."""
    return get_parameterization(kind).target(x0, eps, sqrt_abar, sqrt_1m_abar)
