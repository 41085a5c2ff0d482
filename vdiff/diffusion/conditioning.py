"""Inpainting conditions as data: a boolean mask and the values to write where it is set.

Diffuser conditions a plan by overwriting the state part of some rows (row 0 = the current
state, row H-1 = the goal) after every reverse step and on x_t during training. Rows are
`[action, state]`; only the state part of a conditioned row is set, its action stays free.
"""

from collections.abc import Mapping
from dataclasses import dataclass

import torch

Tensor = torch.Tensor


@dataclass(frozen=True)
class Conditioning:
    """mask [B, H, D] bool (True = conditioned), values [B, H, D] (read where mask is True)."""

    mask: Tensor
    values: Tensor

    def __post_init__(self):
        if self.mask.dtype != torch.bool:
            raise ValueError(f"Conditioning.mask must be bool, got {self.mask.dtype}")
        if self.mask.shape != self.values.shape or self.mask.dim() != 3:
            raise ValueError(
                f"Conditioning.mask and .values must both be [B, H, D], got "
                f"{tuple(self.mask.shape)} and {tuple(self.values.shape)}"
            )

    @classmethod
    def from_states(
        cls,
        states: Mapping[int, Tensor],
        horizon: int,
        action_dim: int,
        obs_dim: int | None = None,
    ) -> "Conditioning":
        """{row: states [B, obs_dim]} -> Conditioning; negative rows count from the end; NaN
        entries stay free."""
        if not states:
            raise ValueError("from_states needs at least one {row: states} entry")
        first = next(iter(states.values()))
        obs_dim = first.shape[-1] if obs_dim is None else obs_dim
        batch = first.shape[0]
        dim = action_dim + obs_dim
        mask = torch.zeros(batch, horizon, dim, dtype=torch.bool, device=first.device)
        values = torch.zeros(batch, horizon, dim, dtype=first.dtype, device=first.device)
        for row, s in states.items():
            if not -horizon <= row < horizon:
                raise ValueError(f"conditioned row {row} is outside a horizon of {horizon}")
            if s.shape != (batch, obs_dim):
                raise ValueError(
                    f"states for row {row} must be [B={batch}, obs_dim={obs_dim}], got {tuple(s.shape)}"
                )
            known = ~torch.isnan(s)  # NaN: that dimension left free (a position without a velocity)
            mask[:, row, action_dim:] = known
            values[:, row, action_dim:] = torch.where(known, s, torch.zeros_like(s))
        return cls(mask, values)

    @classmethod
    def start_goal(
        cls, start: Tensor, goal_state: Tensor, horizon: int, action_dim: int
    ) -> "Conditioning":
        """Diffuser's planning condition {0: start [B, obs_dim], H-1: goal_state [B, obs_dim]}."""
        return cls.from_states({0: start, horizon - 1: goal_state}, horizon, action_dim)

    @classmethod
    def from_trajectory(
        cls, x: Tensor, action_dim: int, rows: tuple[int, ...] = (0, -1)
    ) -> "Conditioning":
        """Condition x [B, H, D] on its own states at `rows` (training: first and last state)."""
        horizon = x.shape[1]
        return cls.from_states({r: x[:, r, action_dim:] for r in rows}, horizon, action_dim)

    def apply(self, x: Tensor) -> Tensor:
        """x [B, H, D] with the conditioned entries overwritten (a new tensor)."""
        return torch.where(self.mask, self.values.to(x.dtype), x)

    def to(self, device: torch.device | str) -> "Conditioning":
        return Conditioning(self.mask.to(device), self.values.to(device))

    def repeat_interleave(self, k: int) -> "Conditioning":
        """Each condition k times in a row ([B, ...] -> [B * k, ...]), for k candidate plans."""
        return Conditioning(self.mask.repeat_interleave(k, 0), self.values.repeat_interleave(k, 0))
