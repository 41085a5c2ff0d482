"""Diffusion math for trajectory planning, pure torch (imports nothing else from vdiff)."""

from .conditioning import Conditioning
from .gaussian import LOSSES, GaussianDiffusion, ReverseStep, SamplingPlan
from .parameterization import (
    PARAMETERIZATIONS,
    Parameterization,
    Prediction,
    eps_to_x0,
    get_parameterization,
    predict,
    target,
    v_target,
    v_to_eps,
    v_to_x0,
    x0_to_eps,
)
from .samplers import SAMPLERS, ddim_coefficients, ddpm_coefficients
from .schedules import cosine_beta_schedule
from .weights import TIMESTEP_WEIGHTINGS, loss_weights, timestep_weights

__all__ = [
    "Conditioning",
    "GaussianDiffusion",
    "LOSSES",
    "PARAMETERIZATIONS",
    "Parameterization",
    "Prediction",
    "ReverseStep",
    "SAMPLERS",
    "SamplingPlan",
    "TIMESTEP_WEIGHTINGS",
    "cosine_beta_schedule",
    "ddim_coefficients",
    "ddpm_coefficients",
    "eps_to_x0",
    "get_parameterization",
    "loss_weights",
    "predict",
    "target",
    "timestep_weights",
    "v_target",
    "v_to_eps",
    "v_to_x0",
    "x0_to_eps",
]
