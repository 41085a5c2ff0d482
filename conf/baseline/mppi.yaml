# MPPI (Williams et al., 2017) on the true MuJoCo dynamics: privileged, no training.
# vdiff baseline mppi umaze [budget=smoke|cpu|paper] [mppi.cost=dense] [key=value ...]
#
# Defaults from a small search on U-Maze, sparse cost, 8 episodes of evaluation seed 100
# (not the reported seed 0), normalized score (N samples x L horizon, sigma, lambda):
#   64x64 0.5 0.1: 0.25 | 64x64 1.0 0.1: 0.32 | 64x64 1.0 1.0: 0.32 | 128x64 1.0 0.1: 0.45
#   256x32 1.0 0.1: 0.10 | 32x128 1.0 0.1: 0.71 | 64x128 0.5 0.1: 0.64 | 64x128 1.0 0.1: 0.93
#   32x256 1.0 0.1: 1.06 (8 of 8 episodes reach the goal)
# With a sparse reward a sample only counts once it reaches the goal within L steps, so
# the horizon matters far more than the number of samples (at equal cost, 32x256 beats
# 64x128 beats 128x64 beats 256x32); lambda hardly matters (returns are step counts).
budget: cpu
mppi:
  samples: 32
  horizon: 256
  noise_std: 1.0
  temperature: 0.1
  iterations: 1
  cost: sparse
budgets:
  smoke:
    mppi: {samples: 8, horizon: 8}
    eval: {episodes: 4}
  # 100 U-Maze episodes: 100 x 300 x 32 x 256 = 246M simulator steps, ~155k steps/s per
  # thread on U-Maze (fewer walls than Medium / Large, which step ~2x slower).
  cpu:
    mppi: {num_threads: 2}
    eval: {episodes: 100}
  # 4x the samples (a machine with more cores: the batch runs on mppi.num_threads).
  paper:
    mppi: {samples: 128, horizon: 256, num_threads: 0}
    eval: {episodes: 100}
