# The best U-Maze model a 2-core CPU trains in at most 45 minutes (chosen by measurement:
# see docs/budgets.md).
budget: {name: cpu}
model: {dim: 32, dim_mults: [1, 4, 8]}
train:
  batch_size: 32
  lr: 2.0e-4
  warmup_steps: 0
  max_steps: 13000
  ema_decay: 0.995
  ema_every: 10
  ema_start: 1000
  ckpt_every: 500
  val_every: 2000
eval: {episodes: 20, final_episodes: 100}
