# The original Diffuser settings (for a GPU): batch 32 with gradients accumulated over 2
# batches a step (Diffuser's config/maze2d.py: gradient_accumulate_every 2), lr 2e-4, EMA
# 0.995 every 10 steps from step 2000, 2M steps.
budget: {name: paper}
model: {dim: 32, dim_mults: [1, 4, 8]}
train:
  batch_size: 32
  accumulate_grad_batches: 2
  lr: 2.0e-4
  warmup_steps: 0
  max_steps: 2000000
  grad_clip: null
  ema_decay: 0.995
  ema_every: 10
  ema_start: 2000
  ckpt_every: 10000
  val_every: 20000
eval: {episodes: 50, final_episodes: 100}
