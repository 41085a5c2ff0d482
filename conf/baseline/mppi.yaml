# MPPI (Williams et al., 2017) on the true MuJoCo dynamics: privileged, no training.
# vdiff baseline mppi umaze [budget=smoke|cpu|paper] [mppi.cost=dense] [key=value ...]
budget: cpu
mppi:
  samples: 64
  horizon: 64
  noise_std: 1.0
  temperature: 0.1
  iterations: 1
  cost: sparse
budgets:
  smoke:
    mppi: {samples: 8, horizon: 8}
    eval: {episodes: 4}
  cpu:
    eval: {episodes: 100}
  paper:
    mppi: {samples: 256, horizon: 128}
    eval: {episodes: 100}
