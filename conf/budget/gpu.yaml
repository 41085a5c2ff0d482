# One GPU, all U-Maze columns of Table I in under 15 minutes (scripts/gpu_table.sh runs the
# three trainings side by side with the baselines). Diffuser's own U-Net (dim 32, mults
# 1, 4, 8: 3.7 M parameters) instead of the cpu budget's narrower one, batch 64, the cpu
# budget's schedule (warm-up, cosine decay, fast EMA) stretched to 20,000 steps, and a
# 7-minute cap on training time so that the table fits the window whatever the card; the
# results record the step each run reached. Not measured on a GPU yet (docs/budgets.md).
budget: {name: gpu}
model: {dim: 32, dim_mults: [1, 4, 8]}
train:
  accelerator: gpu  # refused before any work where torch sees no CUDA device
  batch_size: 64
  lr: 5.0e-4
  warmup_steps: 500
  lr_schedule: cosine
  min_lr_ratio: 0.05
  max_steps: 20000
  max_minutes: 7
  grad_clip: 1.0
  ema_decay: 0.998
  ema_every: 1
  ema_start: 1000
  ckpt_every: 1000
  val_every: 4000
  num_threads: 2
eval: {episodes: 20, final_episodes: 100}
