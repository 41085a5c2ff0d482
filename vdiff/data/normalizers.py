"""Per-dimension normalizers that live inside a checkpoint.

Each normalizer is a ``torch.nn.Module`` whose statistics are *buffers*, so they are saved
in a model's ``state_dict`` and move with ``.to(device)``: a checkpoint can plan (normalize a
start and goal, unnormalize a plan) without the dataset it was trained on.

Both normalizers are affine maps ``z = (x - center) / scale`` on the last dimension, applied
in the input's precision (float64 inputs round-trip to float64 accuracy).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from torch import Tensor, nn

# A dimension whose range (or standard deviation) is below this is treated as constant:
# it is mapped to 0 instead of dividing by ~0.
_MIN_SCALE = 1e-8


def _as_tensor(x: Tensor | np.ndarray) -> Tensor:
    """Accept numpy arrays too: fitting often starts from the loaded numpy stream."""
    return x if isinstance(x, Tensor) else torch.from_numpy(np.asarray(x))


class Normalizer(nn.Module):
    """Affine per-dimension normalizer ``z = (x - center) / scale`` over the last axis.

    Subclasses only define how ``fit`` chooses ``center`` and ``scale``; the maps and the
    checkpoint layout (``center``, ``scale``, ``fitted`` buffers) are shared.
    """

    kind: str = ""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.dim = int(dim)
        self.register_buffer("center", torch.zeros(self.dim, dtype=torch.float32))
        self.register_buffer("scale", torch.ones(self.dim, dtype=torch.float32))
        # A buffer, not a Python flag, so a normalizer restored from a checkpoint knows it
        # was fitted.
        self.register_buffer("fitted", torch.zeros((), dtype=torch.bool))

    def _stats(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Return ``(center, scale)`` for data ``x [N, D]`` (float64)."""
        raise NotImplementedError

    @torch.no_grad()
    def fit(self, x: Tensor | np.ndarray) -> Normalizer:
        """Fit the statistics on ``x [N, D]`` (any leading shape, flattened); returns self."""
        data = _as_tensor(x).reshape(-1, self.dim).to(torch.float64)
        if data.shape[0] == 0:
            raise ValueError(f"{type(self).__name__}.fit: no rows to fit on")
        if not torch.isfinite(data).all():
            raise ValueError(f"{type(self).__name__}.fit: data contains NaN or inf")
        center, scale = self._stats(data)
        scale = torch.where(scale > _MIN_SCALE, scale, torch.ones_like(scale))
        self.center.copy_(center.to(self.center.dtype))
        self.scale.copy_(scale.to(self.scale.dtype))
        self.fitted.fill_(True)
        return self

    def _check(self, x: Tensor) -> None:
        if not bool(self.fitted):
            raise RuntimeError(f"{type(self).__name__} used before fit() or load_state_dict()")
        if x.shape[-1] != self.dim:
            raise ValueError(f"{type(self).__name__}: last dim {x.shape[-1]} != {self.dim}")

    def _params(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Statistics in the input's dtype (float64 inputs keep float64 accuracy)."""
        dtype = x.dtype if x.is_floating_point() else torch.float32
        return self.center.to(x.device, dtype), self.scale.to(x.device, dtype)

    def normalize(self, x: Tensor) -> Tensor:
        """``[..., D]`` raw -> ``[..., D]`` normalized."""
        self._check(x)
        center, scale = self._params(x)
        return (x - center) / scale

    def unnormalize(self, x: Tensor) -> Tensor:
        """``[..., D]`` normalized -> ``[..., D]`` raw."""
        self._check(x)
        center, scale = self._params(x)
        return x * scale + center

    def forward(self, x: Tensor) -> Tensor:
        return self.normalize(x)

    def extra_repr(self) -> str:
        return f"dim={self.dim}, fitted={bool(self.fitted)}"


class LimitsNormalizer(Normalizer):
    """Diffuser's default: each dimension's [min, max] maps to [-1, 1].

    A constant dimension (zero range) maps to 0 rather than dividing by zero.
    """

    kind = "limits"

    def _stats(self, x: Tensor) -> tuple[Tensor, Tensor]:
        lo, hi = x.min(dim=0).values, x.max(dim=0).values
        return (lo + hi) / 2, (hi - lo) / 2


class GaussianNormalizer(Normalizer):
    """Zero mean, unit standard deviation per dimension (constant dimensions map to 0)."""

    kind = "gaussian"

    def _stats(self, x: Tensor) -> tuple[Tensor, Tensor]:
        return x.mean(dim=0), x.std(dim=0, correction=0)


NORMALIZERS: dict[str, Callable[[int], Normalizer]] = {
    LimitsNormalizer.kind: LimitsNormalizer,
    GaussianNormalizer.kind: GaussianNormalizer,
}


def _make(kind: str, dim: int) -> Normalizer:
    try:
        return NORMALIZERS[kind](dim)
    except KeyError:
        raise ValueError(f"unknown normalizer {kind!r}; choose from {sorted(NORMALIZERS)}") from None


def build_normalizer(kind: str, data: Tensor | np.ndarray) -> Normalizer:
    """A normalizer of ``kind`` ("limits" or "gaussian") fitted on ``data [N, D]``."""
    tensor = _as_tensor(data)
    return _make(kind, tensor.shape[-1]).fit(tensor)


def normalizer_from_state(kind: str, state_dict: dict[str, Tensor]) -> Normalizer:
    """Rebuild a normalizer from its ``state_dict`` (e.g. the ``normalizer.*`` entries of a
    checkpoint), without the data it was fitted on."""
    if "center" not in state_dict:
        raise ValueError(f"normalizer state has no 'center' buffer (keys: {sorted(state_dict)})")
    normalizer = _make(kind, int(state_dict["center"].shape[-1]))
    normalizer.load_state_dict(state_dict)
    return normalizer
