"""Shared pieces of the planning tests."""

import numpy as np
import pytest
import torch

from vdiff.data.normalizers import LimitsNormalizer
from vdiff.diffusion import GaussianDiffusion
from vdiff.models import TemporalUnet
from vdiff.planning import Planner


@pytest.fixture
def tiny_unet_planner() -> Planner:
    """The real parts, untrained and tiny: a U-Net of dim 8, T = 4, H = 16, U-Maze limits."""
    torch.manual_seed(0)
    lo = np.array([-1.0, -1.0, 0.4, 0.5, -5.0, -5.0])
    normalizer = LimitsNormalizer(6).fit(np.stack([lo, -lo + np.array([0, 0, 3.6, 3.7, 0, 0])]))
    return Planner(GaussianDiffusion(4, "v"), TemporalUnet(6, dim=8), normalizer, 16)
