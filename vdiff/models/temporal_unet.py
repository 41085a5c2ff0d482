"""Diffuser's temporal U-Net (Janner et al. 2022, jannerm/diffuser `models/temporal.py`).

A 1-D U-Net over the planning horizon: the trajectory [B, H, D] is read as D channels
of length H. Each resolution has two residual blocks (Conv1d k=5 -> GroupNorm(8) -> Mish,
twice, with the time embedding added after the first conv); the down path halves H
`len(dim_mults) - 1` times with a stride-2 conv, the up path doubles it with a
transposed conv and concatenates the skip of the same resolution. With dim 32 and
dim_mults (1, 4, 8) on D = 6 this is Diffuser's Maze2D network, 3,682,118 parameters.

It is fully convolutional: the weights do not depend on H, only H's divisibility does.
Differences from Diffuser's code that keep the math identical (same parameters, same
function): no einops (plain transposes), and the per-block time projections
`Linear(Mish(t_emb))` are one Linear over the concatenated output channels, because
every block applies Mish to the same embedding; Diffuser's unused `horizon` and
`cond_dim` arguments and its (off by default) linear attention are left out.
"""

import math

import torch
import torch.nn as nn
import torch.nn.functional as F


class SinusoidalPosEmb(nn.Module):
    """Transformer-style sinusoidal embedding of the diffusion step (Diffuser's variant:
    frequencies 10000^(-i / (half - 1)), sin half then cos half)."""

    def __init__(self, dim: int):
        super().__init__()
        if dim < 4 or dim % 2:
            raise ValueError(f"time embedding dim must be even and >= 4, got {dim}")
        half = dim // 2
        freqs = torch.exp(torch.arange(half) * (-math.log(10000.0) / (half - 1)))
        # a buffer so it follows .to(device); not persistent so checkpoints stay lean
        self.register_buffer("freqs", freqs, persistent=False)

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        args = t.float()[:, None] * self.freqs[None, :]  # [B, half]
        return torch.cat((args.sin(), args.cos()), dim=-1)  # [B, dim]


class Conv1dBlock(nn.Module):
    """Conv1d -> GroupNorm -> Mish, length preserving ('same' padding)."""

    def __init__(self, in_ch: int, out_ch: int, kernel_size: int, n_groups: int = 8):
        super().__init__()
        self.conv = nn.Conv1d(in_ch, out_ch, kernel_size, padding=kernel_size // 2)
        # GroupNorm on [B, C, L] normalises each group over (C / groups, L), exactly what
        # Diffuser's reshape to [B, C, 1, L] does
        self.norm = nn.GroupNorm(n_groups, out_ch)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.mish(self.norm(self.conv(x)))  # [B, out_ch, L]


class ResidualTemporalBlock(nn.Module):
    """Two Conv1dBlocks, the time embedding added between them, plus a 1x1-conv skip.

    The time projection is not owned here: TemporalUnet computes every block's
    projection in one Linear and hands each block its [B, out_ch, 1] slice.
    """

    def __init__(self, in_ch: int, out_ch: int, kernel_size: int, n_groups: int = 8):
        super().__init__()
        self.block1 = Conv1dBlock(in_ch, out_ch, kernel_size, n_groups)
        self.block2 = Conv1dBlock(out_ch, out_ch, kernel_size, n_groups)
        self.residual = nn.Conv1d(in_ch, out_ch, 1) if in_ch != out_ch else nn.Identity()
        self.out_ch = out_ch

    def forward(self, x: torch.Tensor, t_proj: torch.Tensor) -> torch.Tensor:
        # x [B, in_ch, L], t_proj [B, out_ch, 1]
        h = self.block1(x) + t_proj
        h = self.block2(h)
        return h + self.residual(x)  # [B, out_ch, L]


class TemporalUnet(nn.Module):
    """Denoiser `model(x [B, H, D], t [B]) -> [B, H, D]` (Diffuser's TemporalUnet).

    H must be a multiple of 2 ** (len(dim_mults) - 1): each stride-2 down-sampling
    rounds odd lengths up, and the transposed conv then returns an even length that no
    longer matches its skip connection.
    """

    def __init__(
        self,
        transition_dim: int,
        dim: int = 32,
        dim_mults: tuple[int, ...] = (1, 4, 8),
        kernel_size: int = 5,
        n_groups: int = 8,
    ):
        super().__init__()
        dim_mults = tuple(int(m) for m in dim_mults)
        if not dim_mults:
            raise ValueError("dim_mults must have at least one entry")
        if kernel_size % 2 == 0:
            raise ValueError(f"kernel_size must be odd to keep the length, got {kernel_size}")
        widths = [dim * m for m in dim_mults]
        for w in widths:
            if w % n_groups:
                raise ValueError(
                    f"channel width {w} (dim {dim} x mult) is not divisible by n_groups {n_groups}"
                )
        self.transition_dim = transition_dim
        self.dim = dim
        self.dim_mults = dim_mults
        self.kernel_size = kernel_size
        self.horizon_multiple = 2 ** (len(dim_mults) - 1)

        # Diffuser: time_dim = dim; sinusoid -> Linear(dim, 4 dim) -> Mish -> Linear(4 dim, dim)
        self.time_mlp = nn.Sequential(
            SinusoidalPosEmb(dim),
            nn.Linear(dim, dim * 4),
            nn.Mish(),
            nn.Linear(dim * 4, dim),
        )

        chans = [transition_dim, *widths]
        in_out = list(zip(chans[:-1], chans[1:], strict=True))
        n_res = len(in_out)
        blocks = []  # every ResidualTemporalBlock in forward order, for the fused projection

        def block(cin, cout):
            b = ResidualTemporalBlock(cin, cout, kernel_size, n_groups)
            blocks.append(b)
            return b

        self.downs = nn.ModuleList()
        for i, (cin, cout) in enumerate(in_out):
            last = i == n_res - 1
            self.downs.append(
                nn.ModuleList(
                    [
                        block(cin, cout),
                        block(cout, cout),
                        # kernel 3, stride 2, pad 1: L -> ceil(L / 2)
                        nn.Conv1d(cout, cout, 3, 2, 1) if not last else nn.Identity(),
                    ]
                )
            )

        mid = chans[-1]
        self.mid1 = block(mid, mid)
        self.mid2 = block(mid, mid)

        self.ups = nn.ModuleList()
        for cin, cout in reversed(in_out[1:]):
            self.ups.append(
                nn.ModuleList(
                    [
                        block(cout * 2, cin),  # input: upsampled features ++ skip
                        block(cin, cin),
                        # kernel 4, stride 2, pad 1: L -> 2 L
                        nn.ConvTranspose1d(cin, cin, 4, 2, 1),
                    ]
                )
            )

        self.final = nn.Sequential(
            Conv1dBlock(widths[0], widths[0], kernel_size, n_groups),
            nn.Conv1d(widths[0], transition_dim, 1),
        )

        # One Linear for all blocks' Diffuser `Mish -> Linear(dim, out_ch)` projections:
        # same parameters (weights stacked along the output), one matmul instead of 12.
        self.time_proj_sizes = [b.out_ch for b in blocks]
        self.time_proj = nn.Linear(dim, sum(self.time_proj_sizes))

    def check_horizon(self, horizon: int) -> None:
        """Raise ValueError unless the U-Net can process a trajectory of this length."""
        m = self.horizon_multiple
        if horizon < 1 or horizon % m:
            raise ValueError(
                f"horizon H={horizon} is not supported: with dim_mults={self.dim_mults} the "
                f"U-Net down-samples {len(self.dim_mults) - 1} times, so H must be a positive "
                f"multiple of {m}"
            )

    def forward(self, x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        if x.ndim != 3 or x.shape[-1] != self.transition_dim:
            raise ValueError(
                f"expected x of shape [B, H, {self.transition_dim}], got {tuple(x.shape)}"
            )
        B, H, _ = x.shape
        self.check_horizon(H)
        if t.ndim == 0:
            t = t.expand(B)

        temb = self.time_mlp(t)  # [B, dim]
        t_projs = self.time_proj(F.mish(temb)).unsqueeze(-1).split(self.time_proj_sizes, dim=1)
        t_iter = iter(t_projs)  # [B, out_ch, 1] per block, in forward order

        h = x.transpose(1, 2)  # [B, D, H]: channels = transition dims, length = horizon
        skips = []
        for res1, res2, down in self.downs:
            h = res1(h, next(t_iter))
            h = res2(h, next(t_iter))
            skips.append(h)
            h = down(h)  # [B, C, L / 2] except at the last resolution

        h = self.mid1(h, next(t_iter))
        h = self.mid2(h, next(t_iter))

        for res1, res2, up in self.ups:
            h = torch.cat((h, skips.pop()), dim=1)  # [B, 2 C, L]
            h = res1(h, next(t_iter))
            h = res2(h, next(t_iter))
            h = up(h)  # [B, C', 2 L]

        h = self.final(h)  # [B, D, H]
        return h.transpose(1, 2)  # [B, H, D]
