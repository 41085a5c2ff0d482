"""Whether a configured device is there: a run that asks for CUDA on a machine whose torch
sees none stops before any work, in one line naming the setting (Lightning's and torch's own
errors come after the dataset is loaded, as tracebacks)."""

from __future__ import annotations

from vdiff.config.schema import ConfigError


def wants_cuda(device: str) -> bool:
    """A Lightning accelerator (``gpu``, ``cuda``) or a torch device (``cuda:0``) on CUDA."""
    return device in ("gpu", "cuda") or device.startswith("cuda:")


def require_device(device: str, key: str) -> None:
    """ConfigError naming ``key`` when ``device`` is CUDA and torch sees no CUDA device."""
    if not wants_cuda(device):
        return
    import torch

    if not torch.cuda.is_available():
        raise ConfigError(f"{key}: {device!r} needs a CUDA GPU, and torch {torch.__version__} "
                          f"sees none (CUDA build: {torch.version.cuda}); use budget=cpu or "
                          f"smoke here")
