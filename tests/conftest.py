"""Shared test settings: small thread counts so several test runs can share 2 cores."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # see vdiff.cli.main

import torch  # noqa: E402

torch.set_num_threads(1)
