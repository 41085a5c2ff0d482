"""Timing of the temporal U-Net: training step and denoising step, vdiff vs Diffuser's layout.

    OMP_NUM_THREADS=2 .venv/bin/python benchmarks/bench_model.py [--reps 10] [--threads 2]
        [--horizon 128] [--device cpu|cuda] [--quick]

Prints ms per training step (forward + backward + AdamW, batch 32) and per denoising
step (forward only, batch 1 and 64) for
  - `diffuser`: Diffuser's module layout (per-block `Mish -> Linear` time MLPs,
    GroupNorm through a [B, C, 1, L] reshape as its einops Rearrange does), loaded with
    the same weights as the vdiff model (the outputs are checked to agree first);
  - `vdiff`: vdiff.models.TemporalUnet (one fused time projection, no reshapes);
and the cheap switches that keep the math identical: AdamW foreach vs fused,
inference_mode vs no_grad vs autograd on, oneDNN (mkldnn) on vs off.
Rows are timed interleaved (min and median), so a load spike on the shared machine hits
every row alike; the matmul line says how fast the machine is right now.

Measured on the 2-core machine while other jobs ran (1 thread, where min ~ median):
vdiff's layout is ~1-2% faster per training step and ~5% per batch-1 denoising step than
Diffuser's (Python overhead); fused AdamW ~1.5%; inference_mode ~6% over autograd on and
equal to no_grad; oneDNN off makes batch 64 ~7x slower (batch 1 uses the native conv
either way). Running the convs as 2-D channels-last [B, C, 1, L] gave nothing (train
+1.5%, batch 1 +35%), so it was dropped. The step is conv bound at ~70% of the matmul
rate; Mish (an unvectorised kernel here) is ~13% of it, which torch.compile would fuse.
"""

import argparse
import contextlib
import statistics
import sys
import time
from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from vdiff.models.temporal_unet import SinusoidalPosEmb, TemporalUnet  # noqa: E402

# ----------------------------------------------------------------------------------------
# Diffuser's layout (jannerm/diffuser models/temporal.py + helpers.py), restated: used as
# the timing baseline and, in tests/models, as an independent check of vdiff's forward.


class _RefConvBlock(nn.Module):
    def __init__(self, cin, cout, k, groups=8):
        super().__init__()
        self.conv = nn.Conv1d(cin, cout, k, padding=k // 2)
        self.norm = nn.GroupNorm(groups, cout)

    def forward(self, x):
        h = self.conv(x).unsqueeze(2)  # Rearrange 'b c h -> b c 1 h'
        h = self.norm(h).squeeze(2)  # Rearrange back
        return F.mish(h)


class _RefResBlock(nn.Module):
    def __init__(self, cin, cout, embed_dim, k=5):
        super().__init__()
        self.blocks = nn.ModuleList([_RefConvBlock(cin, cout, k), _RefConvBlock(cout, cout, k)])
        self.time_mlp = nn.Sequential(nn.Mish(), nn.Linear(embed_dim, cout))
        self.residual_conv = nn.Conv1d(cin, cout, 1) if cin != cout else nn.Identity()

    def forward(self, x, t):
        out = self.blocks[0](x) + self.time_mlp(t).unsqueeze(-1)
        out = self.blocks[1](out)
        return out + self.residual_conv(x)


class DiffuserReferenceUnet(nn.Module):
    """Diffuser's TemporalUnet module structure (attention off, as in its Maze2D config)."""

    def __init__(self, transition_dim, dim=32, dim_mults=(1, 4, 8)):
        super().__init__()
        dims = [transition_dim, *(dim * m for m in dim_mults)]
        in_out = list(zip(dims[:-1], dims[1:], strict=True))
        self.time_mlp = nn.Sequential(
            SinusoidalPosEmb(dim), nn.Linear(dim, dim * 4), nn.Mish(), nn.Linear(dim * 4, dim)
        )
        self.downs = nn.ModuleList()
        for i, (cin, cout) in enumerate(in_out):
            last = i >= len(in_out) - 1
            self.downs.append(
                nn.ModuleList(
                    [
                        _RefResBlock(cin, cout, dim),
                        _RefResBlock(cout, cout, dim),
                        nn.Identity(),
                        nn.Conv1d(cout, cout, 3, 2, 1) if not last else nn.Identity(),
                    ]
                )
            )
        mid = dims[-1]
        self.mid_block1 = _RefResBlock(mid, mid, dim)
        self.mid_attn = nn.Identity()
        self.mid_block2 = _RefResBlock(mid, mid, dim)
        self.ups = nn.ModuleList()
        for cin, cout in reversed(in_out[1:]):
            self.ups.append(
                nn.ModuleList(
                    [
                        _RefResBlock(cout * 2, cin, dim),
                        _RefResBlock(cin, cin, dim),
                        nn.Identity(),
                        nn.ConvTranspose1d(cin, cin, 4, 2, 1),
                    ]
                )
            )
        self.final_conv = nn.Sequential(
            _RefConvBlock(dim, dim, 5), nn.Conv1d(dim, transition_dim, 1)
        )

    def forward(self, x, t):
        x = x.permute(0, 2, 1)  # einops 'b h t -> b t h' is a permuted view as well
        t = self.time_mlp(t)
        h = []
        for resnet, resnet2, attn, downsample in self.downs:
            x = attn(resnet2(resnet(x, t), t))
            h.append(x)
            x = downsample(x)
        x = self.mid_block2(self.mid_attn(self.mid_block1(x, t)), t)
        for resnet, resnet2, attn, upsample in self.ups:
            x = torch.cat((x, h.pop()), dim=1)
            x = upsample(attn(resnet2(resnet(x, t), t)))
        return self.final_conv(x).permute(0, 2, 1)


def _ref_blocks(ref: DiffuserReferenceUnet):
    out = []
    for res1, res2, _, _ in ref.downs:
        out += [res1, res2]
    out += [ref.mid_block1, ref.mid_block2]
    for res1, res2, _, _ in ref.ups:
        out += [res1, res2]
    return out


def _vd_blocks(model: TemporalUnet):
    out = []
    for res1, res2, _ in model.downs:
        out += [res1, res2]
    out += [model.mid1, model.mid2]
    for res1, res2, _ in model.ups:
        out += [res1, res2]
    return out


@torch.no_grad()
def reference_from(model: TemporalUnet) -> DiffuserReferenceUnet:
    """A DiffuserReferenceUnet holding exactly `model`'s weights (the fused time
    projection split back into Diffuser's per-block Linears)."""
    ref = DiffuserReferenceUnet(model.transition_dim, model.dim, model.dim_mults)
    ref.time_mlp.load_state_dict(model.time_mlp.state_dict())
    w_chunks = model.time_proj.weight.split(model.time_proj_sizes, dim=0)
    b_chunks = model.time_proj.bias.split(model.time_proj_sizes, dim=0)
    pairs = zip(_ref_blocks(ref), _vd_blocks(model), w_chunks, b_chunks, strict=True)
    for rb, vb, w, b in pairs:
        for rconv, vconv in zip(rb.blocks, (vb.block1, vb.block2), strict=True):
            rconv.conv.load_state_dict(vconv.conv.state_dict())
            rconv.norm.load_state_dict(vconv.norm.state_dict())
        rb.time_mlp[1].weight.copy_(w)
        rb.time_mlp[1].bias.copy_(b)
        rb.residual_conv.load_state_dict(vb.residual.state_dict())
    for (_, _, _, rd), (_, _, vd) in zip(ref.downs, model.downs, strict=True):
        rd.load_state_dict(vd.state_dict())
    for (_, _, _, ru), (_, _, vu) in zip(ref.ups, model.ups, strict=True):
        ru.load_state_dict(vu.state_dict())
    ref.final_conv[0].conv.load_state_dict(model.final[0].conv.state_dict())
    ref.final_conv[0].norm.load_state_dict(model.final[0].norm.state_dict())
    ref.final_conv[1].load_state_dict(model.final[1].state_dict())
    return ref


# ----------------------------------------------------------------------------------------


def _sync(device):
    if device.type == "cuda":
        torch.cuda.synchronize()


def race(fns, reps, device, warmup=2):
    """Time the callables interleaved (so load spikes on a shared machine hit all alike);
    returns (min, median) ms per callable."""
    for fn in fns:
        for _ in range(warmup):
            fn()
    _sync(device)
    times = [[] for _ in fns]
    for _ in range(reps):
        for k, fn in enumerate(fns):
            t0 = time.perf_counter()
            fn()
            _sync(device)
            times[k].append((time.perf_counter() - t0) * 1e3)
    return [(min(ts), statistics.median(ts)) for ts in times]


def train_step_fn(model, batch, horizon, dim, device, fused=False):
    opt = torch.optim.AdamW(model.parameters(), lr=2e-4, fused=fused, foreach=not fused)
    x = torch.randn(batch, horizon, dim, device=device)
    target = torch.randn(batch, horizon, dim, device=device)
    t = torch.randint(0, 64, (batch,), device=device)

    def step():
        loss = F.mse_loss(model(x, t), target)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    return step


def denoise_step_fn(model, batch, horizon, dim, device, mode="inference_mode", mkldnn=True):
    x = torch.randn(batch, horizon, dim, device=device)
    t = torch.full((batch,), 10, device=device)
    grad_ctx = {
        "inference_mode": torch.inference_mode,
        "no_grad": torch.no_grad,
        "grad": contextlib.nullcontext,
    }[mode]

    def step():
        with grad_ctx(), torch.backends.mkldnn.flags(enabled=mkldnn):
            model(x, t)

    return step


def matmul_gflops(device, n=2048, reps=5):
    a, b = torch.randn(n, n, device=device), torch.randn(n, n, device=device)
    (best,) = race([lambda: a @ b], reps, device)
    return 2 * n**3 / (best[0] * 1e-3) / 1e9


def main():
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--horizon", type=int, default=128)
    p.add_argument("--transition-dim", type=int, default=6)
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--reps", type=int, default=10)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--device", default="cpu")
    p.add_argument("--quick", action="store_true", help="only Diffuser's layout vs vdiff")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    H, D, B = args.horizon, args.transition_dim, args.batch
    device = torch.device(args.device)
    cpu = device.type == "cpu"

    model = TemporalUnet(D).to(device)
    ref = reference_from(model.cpu()).to(device)
    model.to(device)
    x = torch.randn(4, H, D, device=device)
    t = torch.randint(0, 64, (4,), device=device)
    with torch.no_grad():
        out = model(x, t)
        diff = (out - ref(x, t)).abs().max().item()
    n_params = sum(p.numel() for p in model.parameters())
    n_ref = sum(p.numel() for p in ref.parameters())
    where = f"{torch.get_num_threads()} threads" if cpu else torch.cuda.get_device_name(device)
    print(
        f"torch {torch.__version__} on {args.device} ({where}); a shared machine: min and "
        f"median of {args.reps} interleaved reps, expect +-20% noise on the median"
    )
    print(f"2048^2 fp32 matmul: {matmul_gflops(device):.0f} GFLOP/s (the reference machine: ~300)")
    print(f"params: vdiff {n_params:,}  diffuser layout {n_ref:,}; max |out diff| {diff:.1e}")
    print("Reference (Diffuser's model, a ~300 GFLOP/s machine): ~180 ms/train step at B 32, H 128")
    print()

    groups = []
    train = [
        ("diffuser layout, AdamW foreach", train_step_fn(ref, B, H, D, device)),
        ("vdiff, AdamW foreach", train_step_fn(model, B, H, D, device)),
    ]
    if not args.quick:
        train += [
            ("vdiff, AdamW fused", train_step_fn(model, B, H, D, device, fused=True)),
        ]
    groups.append((f"train step B={B} H={H}", train, args.reps))
    for b in (1, 64):
        rows = [
            ("diffuser layout, inference_mode", denoise_step_fn(ref, b, H, D, device)),
            ("vdiff, inference_mode", denoise_step_fn(model, b, H, D, device)),
        ]
        if not args.quick:
            rows += [
                ("vdiff, no_grad", denoise_step_fn(model, b, H, D, device, "no_grad")),
                ("vdiff, autograd on", denoise_step_fn(model, b, H, D, device, "grad")),
            ]
            if cpu:
                rows.append(
                    (
                        "vdiff, oneDNN (mkldnn) off",
                        denoise_step_fn(model, b, H, D, device, mkldnn=False),
                    )
                )
        groups.append((f"denoise step B={b} H={H}", rows, args.reps * (4 if b == 1 else 1)))

    for title, rows, reps in groups:
        results = race([fn for _, fn in rows], reps, device)
        print(f"{title}: min / median ms")
        for (label, _), (lo, med) in zip(rows, results, strict=True):
            print(f"  {label:44s} {lo:8.1f} {med:8.1f}")


if __name__ == "__main__":
    main()
