"""Planning speed: ms per plan (batch 1 and 64) for each maze's paper config, vdiff's
sampler beside a Diffuser-style sampling loop on the same U-Net in the same run.

    .venv/bin/python benchmarks/bench_planning.py [--mazes umaze medium large] [--reps 3]

The Diffuser-style loop restates jannerm/diffuser's `p_sample_loop` (a fresh timestep
tensor, buffer gathers, exp(0.5 log-variance) and a noise mask every step); vdiff's
`GaussianDiffusion.sample` precomputes the per-step coefficients. Both use the same
weights, so the difference is the sampler alone. Untrained weights: speed only.
The machine may be shared: medians, and compare the two columns, not absolute numbers.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from vdiff.diffusion import Conditioning, GaussianDiffusion  # noqa: E402
from vdiff.models import TemporalUnet  # noqa: E402

PAPER = {  # maze: (horizon, T diffuser, T vd)
    "umaze": (128, 64, 32),
    "medium": (256, 256, 128),
    "large": (384, 256, 128),
}


def diffuser_style_sample(diffusion: GaussianDiffusion, model, cond: Conditioning, shape):
    """Diffuser's loop: per step, gather buffers by t, predict x0, posterior, add noise."""
    d = diffusion
    x = cond.apply(torch.randn(shape))
    for i in reversed(range(d.n_timesteps)):
        t = torch.full((shape[0],), i, dtype=torch.long)
        out = model(x, t)
        pred = d.predict(out, x, t)
        x0 = pred.x0.clamp(-1, 1)
        c1 = d.posterior_mean_coef1[t].view(-1, 1, 1)
        c2 = d.posterior_mean_coef2[t].view(-1, 1, 1)
        logvar = d.posterior_log_variance_clipped[t].view(-1, 1, 1)
        mean = c1 * x0 + c2 * x
        nonzero = (t != 0).float().view(-1, 1, 1)
        x = mean + nonzero * (0.5 * logvar).exp() * torch.randn_like(x)
        x = cond.apply(x)
    return x


def time_it(fn, reps: int) -> float:
    fn()  # warm-up (oneDNN primitive creation)
    times = []
    for _ in range(reps):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--mazes", nargs="+", default=["umaze", "medium", "large"])
    parser.add_argument("--batches", nargs="+", type=int, default=[1, 64])
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    model = TemporalUnet(6, dim=32, dim_mults=(1, 4, 8)).eval()
    print(f"Diffuser's U-Net (dim 32, mults 1,4,8), {args.threads} threads; ms per plan, median")
    print(f"{'maze':8s} {'variant':9s} {'H':>4s} {'T':>4s} {'batch':>5s} {'diffuser loop':>14s} "
          f"{'vdiff':>8s} {'ratio':>6s}")
    for maze in args.mazes:
        horizon, t_diffuser, t_vd = PAPER[maze]
        for variant, steps, param in (("diffuser", t_diffuser, "x0"), ("vd", t_vd, "v")):
            diffusion = GaussianDiffusion(steps, param)
            for batch in args.batches:
                cond = Conditioning.start_goal(torch.zeros(batch, 4), torch.zeros(batch, 4),
                                               horizon, 2)
                shape = (batch, horizon, 6)
                with torch.inference_mode():
                    ref = time_it(lambda d=diffusion, c=cond, s=shape:
                                  diffuser_style_sample(d, model, c, s), args.reps)
                    ours = time_it(lambda d=diffusion, c=cond, s=shape: d.sample(model, c, s),
                                   args.reps)
                print(f"{maze:8s} {variant:9s} {horizon:4d} {steps:4d} {batch:5d} {ref:14.0f} "
                      f"{ours:8.0f} {ref / ours:6.2f}")


if __name__ == "__main__":
    main()
