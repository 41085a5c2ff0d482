"""Networks only (no diffusion knowledge): Diffuser's temporal U-Net."""

from vdiff.models.temporal_unet import TemporalUnet

__all__ = ["TemporalUnet"]
