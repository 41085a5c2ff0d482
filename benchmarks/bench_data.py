"""Data benchmarks: generation speed, and loading the 4M-step Large dataset.

    .venv/bin/python benchmarks/bench_data.py                 # all of it
    .venv/bin/python benchmarks/bench_data.py --skip-large    # generation speed only

Targets (issue 2): generation >= 5,000 env steps/s; the 4M-step maze2d-large-v1 dataset
loads into the DataModule in < 30 s and < 2 GB. The Large dataset is the default file
(``default_dataset_path("large")``), generated first when it is missing (~4-5 min here).
Loading runs in a fresh subprocess so its peak memory is measured alone.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

GEN_TARGET_STEPS_PER_S = 5_000
LOAD_TARGET_S = 30.0
LOAD_TARGET_GB = 2.0

# Run in a child process: import, then time DataModule.setup() and a few batches, report
# peak RSS (ru_maxrss is in KiB on Linux).
_LOAD_CHILD = r"""
import json, resource, sys, time
import torch
torch.set_num_threads(1)
from vdiff.data.datamodule import Maze2DDataModule
from vdiff.data.io import load_dataset
rss_imports = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
path, horizon, batch = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
t0 = time.perf_counter()
load_dataset(path)
t_read = time.perf_counter() - t0
t0 = time.perf_counter()
dm = Maze2DDataModule(path, horizon=horizon, batch_size=batch)
dm.setup("fit")
t_setup = time.perf_counter() - t0
it = iter(dm.train_dataloader())
next(it)
t0 = time.perf_counter()
n = 200
for _ in range(n):
    x = next(it)["x"]
t_batch = (time.perf_counter() - t0) / n
print(json.dumps({"read_s": t_read, "setup_s": t_setup, "batch_ms": 1e3 * t_batch,
                  "steps": len(dm.train_set.rows), "episodes": len(dm.bounds),
                  "train_windows": len(dm.train_set), "val_windows": len(dm.val_set),
                  "batch_shape": list(x.shape), "rss_imports_gb": rss_imports,
                  "rss_peak_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20}))
"""


def bench_generation(steps: int, maze: str) -> float:
    """Steps per second of ``generate_dataset`` (rollout + HDF5 write), printed."""
    from vdiff.data.generate import generate_dataset, rollout_stream

    rollout_stream(maze, 2000, seed=1)  # warm up imports and the MuJoCo model build
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        generate_dataset(maze, steps=steps, seed=0, out=Path(tmp) / "bench.hdf5", progress=False)
        seconds = time.perf_counter() - t0
    rate = steps / seconds
    verdict = "ok" if rate >= GEN_TARGET_STEPS_PER_S else "BELOW TARGET"
    print(f"generation {maze}: {steps:,} steps in {seconds:.1f} s = {rate:,.0f} steps/s "
          f"(target >= {GEN_TARGET_STEPS_PER_S:,}: {verdict})")
    return rate


def large_dataset(path: Path | None) -> Path:
    """The 4M-step Large dataset, generated (and timed) when it does not exist."""
    from vdiff.data.generate import generate_dataset
    from vdiff.data.io import default_dataset_path

    path = path or default_dataset_path("large")
    if not path.exists():
        print(f"{path} is missing: generating the 4M-step Large dataset ...", flush=True)
        t0 = time.perf_counter()
        generate_dataset("large", out=path, progress=True)
        seconds = time.perf_counter() - t0
        print(f"generation large: 4,000,000 steps in {seconds:.0f} s = {4e6 / seconds:,.0f} steps/s")
    return path


def bench_load(path: Path, horizon: int, batch: int) -> dict:
    """Load ``path`` into a DataModule in a fresh process; print time and peak memory."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", _LOAD_CHILD, str(path), str(horizon), str(batch)],
                         capture_output=True, text=True, env=env, check=True)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    ok_t = "ok" if r["setup_s"] < LOAD_TARGET_S else "OVER TARGET"
    ok_m = "ok" if r["rss_peak_gb"] < LOAD_TARGET_GB else "OVER TARGET"
    print(f"load {path.name}: {r['steps']:,} steps, {r['episodes']:,} episodes, "
          f"{r['train_windows']:,} train / {r['val_windows']:,} val windows (H={horizon})")
    print(f"  load_dataset alone {r['read_s']:.1f} s; DataModule.setup {r['setup_s']:.1f} s "
          f"(target < {LOAD_TARGET_S:.0f} s: {ok_t})")
    print(f"  peak RSS {r['rss_peak_gb']:.2f} GB, of which imports {r['rss_imports_gb']:.2f} GB "
          f"(target < {LOAD_TARGET_GB:.0f} GB: {ok_m})")
    print(f"  one batch {r['batch_shape']}: {r['batch_ms']:.2f} ms")
    return r


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--gen-steps", type=int, default=100_000, help="steps for the generation timing")
    parser.add_argument("--gen-maze", default="umaze")
    parser.add_argument("--large", type=Path, default=None, help="the 4M-step Large file (default: data dir)")
    parser.add_argument("--horizon", type=int, default=384, help="Diffuser's Large horizon")
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--skip-large", action="store_true")
    args = parser.parse_args()
    bench_generation(args.gen_steps, args.gen_maze)
    if not args.skip_large:
        bench_load(large_dataset(args.large), args.horizon, args.batch)


if __name__ == "__main__":
    main()
