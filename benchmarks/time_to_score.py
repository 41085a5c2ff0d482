"""Score against training minutes, from the runs' ``eval_history.jsonl``, beside the
reference Diffuser recipe's curve.

    .venv/bin/python benchmarks/time_to_score.py [runs/umaze/*/seed*]

Each training run appends one line per in-training evaluation (open loop, `eval.episodes`
episodes) with its step and training seconds. The reference curve was measured with an
independent harness on a machine whose 2-core matmul rate was ~300 GFLOP/s (
x0, H 128, T 64, dim 32, mults 1,4,8, batch 32, Adam 2e-4, 150 episodes per point); this
script prints this machine's matmul rate so the minutes can be compared fairly.
"""

from __future__ import annotations

import glob
import json
import sys
import time
from pathlib import Path

import torch

REFERENCE = {8: 0.12, 16: 0.26, 24: 0.93, 32: 1.20, 40: 1.16}  # minutes: score
REFERENCE_GFLOPS = 300.0


def matmul_gflops(n: int = 2048, reps: int = 5) -> float:
    a, b = torch.randn(n, n), torch.randn(n, n)
    a @ b
    start = time.perf_counter()
    for _ in range(reps):
        a @ b
    return 2 * n**3 * reps / (time.perf_counter() - start) / 1e9


def main(patterns: list[str]) -> None:
    torch.set_num_threads(2)
    gflops = matmul_gflops()
    print(f"this machine: {gflops:.0f} GFLOP/s (2048^2 matmul, 2 threads); "
          f"reference machine: ~{REFERENCE_GFLOPS:.0f}")
    print("reference Diffuser recipe: " + ", ".join(f"{m} min {s:.2f}" for m, s in REFERENCE.items()))
    runs = sorted({p for pat in patterns or ["runs/*/*/seed*"] for p in glob.glob(pat)})
    for run in runs:
        history = Path(run) / "eval_history.jsonl"
        if not history.is_file():
            continue
        rows = [json.loads(line) for line in history.read_text().splitlines() if line.strip()]
        print(f"{run}:")
        for r in rows:
            print(f"  step {int(r['step']):6d}  {r['train_seconds'] / 60:5.1f} min  score "
                  f"{r['score_mean']:.3f} +- {r['score_se']:.3f}  ({int(r['episodes'])} episodes)")


if __name__ == "__main__":
    main(sys.argv[1:])
