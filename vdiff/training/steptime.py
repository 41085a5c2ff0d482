"""What one training step of a configured diffusion model costs on this machine.

``measure_step_seconds`` runs the system's own loss, backward and AdamW on random windows of
the configured shape (values do not change the cost), so a budget's step count can be turned
into minutes before anything trains (``vdiff reproduce-table --dry-run``,
``benchmarks/bench_budget_step.py``).
"""

from __future__ import annotations

import functools
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch

from vdiff.config import RunConfig
from vdiff.data.normalizers import LimitsNormalizer
from vdiff.training.system import DiffuserSystem


def step_timer(cfg: RunConfig, action_dim: int = 2, obs_dim: int = 4) -> Callable[[int], float]:
    """A function ``batch -> seconds`` timing one optimizer step on one batch."""
    lo = np.array([-1.0] * action_dim + [0.4, 0.5] + [-5.0] * (obs_dim - 2))  # Maze2D-like
    normalizer = LimitsNormalizer(action_dim + obs_dim).fit(np.stack([lo, -lo + 3]))
    system = DiffuserSystem.from_run_config(cfg, action_dim, obs_dim, normalizer)
    opt = torch.optim.AdamW(system.model.parameters(), lr=cfg.train.lr)

    def step(batch: int) -> float:
        x = torch.randn(batch, cfg.maze.horizon, action_dim + obs_dim)
        start = time.perf_counter()
        loss, _ = system._loss({"x": x})
        opt.zero_grad()
        loss.backward()
        opt.step()
        return time.perf_counter() - start

    return step


def measure_step_seconds(cfg: RunConfig, reps: int = 3) -> float:
    """Median seconds of one optimizer step of ``cfg`` (its batch size, gradient
    accumulation, horizon and network), after one warm-up step, with the torch threads the
    config asks for (restored afterwards)."""
    threads = torch.get_num_threads()
    if cfg.train.num_threads:
        torch.set_num_threads(cfg.train.num_threads)
    try:
        step = step_timer(cfg)
        step(cfg.train.batch_size)
        times = [step(cfg.train.batch_size) for _ in range(reps)]
    finally:
        torch.set_num_threads(threads)
    return statistics.median(times) * cfg.train.accumulate_grad_batches


@functools.cache
def machine_probe_seconds() -> float:
    """Seconds of one optimizer step of a fixed reference (U-Maze's `cpu` U-Net, batch 8,
    H = 64, one thread), measured once per process: how fast this machine is as it is now
    loaded. A record keeps it, so that its wall times can be rescaled to another machine
    (``vdiff reproduce-table --dry-run``)."""
    from vdiff.config import load_config

    cfg = load_config(["maze=umaze", "budget=cpu", "maze.horizon=64", "train.batch_size=8",
                       "train.num_threads=1", "train.accumulate_grad_batches=1"])
    return measure_step_seconds(cfg, reps=5)
