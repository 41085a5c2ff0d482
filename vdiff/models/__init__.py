"""Networks only (no diffusion knowledge): Diffuser's temporal U-Net and the learned
dynamics ensemble of the `learned` scorer."""

from vdiff.models.dynamics import DynamicsEnsemble
from vdiff.models.temporal_unet import TemporalUnet

__all__ = ["DynamicsEnsemble", "TemporalUnet"]
