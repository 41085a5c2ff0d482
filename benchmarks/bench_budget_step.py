"""ms per training step of a configured model (DiffuserSystem's own loss, AdamW), per batch.

    OMP_NUM_THREADS=2 .venv/bin/python benchmarks/bench_budget_step.py [--batches 16,32,64]
        [--threads 2] [--reps 12] [key=value ...]      # default: the cpu budget's U-Maze model

What a budget's step count costs in minutes on this machine (docs/budgets.md). The batch
sizes are timed interleaved (median and min of --reps), so a load spike hits all alike.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from vdiff.config import load_config  # noqa: E402
from vdiff.training.steptime import step_timer  # noqa: E402


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--batches", default="16,32,64")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--reps", type=int, default=12)
    p.add_argument("overrides", nargs="*", help="config key=value (default: the cpu budget)")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    cfg = load_config(args.overrides)
    step = step_timer(cfg)

    batches = [int(b) for b in args.batches.split(",")]
    times: dict[int, list[float]] = {b: [] for b in batches}
    for b in batches:
        step(b)  # warm-up
    for _ in range(args.reps):
        for b in batches:
            times[b].append(step(b))
    print(f"{cfg.budget.name} budget model (dim {cfg.model.dim}, mults {cfg.model.dim_mults}, "
          f"H {cfg.maze.horizon}), {args.threads} threads; {cfg.train.max_steps} steps:")
    acc = cfg.train.accumulate_grad_batches  # batches a step adds up (paper: 2)
    for b, v in times.items():
        ms = statistics.median(v) * 1e3 * acc
        print(f"  batch {b} x {acc}: {ms:.0f} ms a step (min {min(v) * 1e3 * acc:.0f}); "
              f"{cfg.train.max_steps} steps ~{cfg.train.max_steps * ms / 6e4:.0f} min")


if __name__ == "__main__":
    main()
