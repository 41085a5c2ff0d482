# MPPI (Williams et al., 2017) on the true MuJoCo dynamics: privileged, no training.
# vdiff baseline mppi umaze [budget=smoke|cpu|paper] [mppi.cost=dense] [key=value ...]
#
# Defaults from a small search on U-Maze (its scores: results/baselines/README.md): with
# a sparse reward a sample only counts once it reaches the goal within its horizon, so the
# horizon matters far more than the number of samples.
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
  # 100 U-Maze episodes: 100 x 300 x 32 x 256 = 246M simulator steps.
  cpu:
    mppi: {num_threads: 2}
    eval: {episodes: 100}
    # Medium and Large episodes are 2x and 2.7x U-Maze's 300 steps: fewer samples give
    # every maze the same simulator steps per 100 episodes, so one run costs about the same on every maze.
    per_maze:
      medium: {mppi: {samples: 16}}
      large: {mppi: {samples: 12}}
  # 4x the samples (a machine with more cores: the batch runs on mppi.num_threads).
  paper:
    mppi: {samples: 128, horizon: 256, num_threads: 0}
    eval: {episodes: 100}
  # The planners' `gpu` budget (scripts/gpu_table.sh, 15 minutes for the U-Maze table): the
  # cpu budget on the GPU and the machine's cores, training capped at 8 minutes.
  gpu:
    extends: cpu
    train: {device: "cuda:0", num_threads: 2, max_minutes: 8}
    mppi: {num_threads: 8}
