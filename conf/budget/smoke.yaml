# Minutes, not hours: a tiny model on a small generated dataset, for CI and tests.
# It checks the pipeline end to end; it does not learn to reach the goal.
budget: {name: smoke}
maze: {horizon: 32}
model: {dim: 8, dim_mults: [1, 2]}
data: {generate_steps: 20000}
train:
  batch_size: 16
  lr: 1.0e-3
  max_steps: 60
  ema_start: 10
  ema_every: 2
  ckpt_every: 20
  log_every: 10
  val_every: 30
  val_batches: 2
diffusion: {n_timesteps: 8}
eval: {episodes: 4, final_episodes: 4}
