# The U-Maze model a 2-core CPU trains in about 45 minutes. A narrower U-Net than
# Diffuser's (dim_mults 1,2,4: 1.0 M parameters instead of 3.7 M, ~2.7x cheaper a step), a
# higher learning rate with warm-up, and a faster EMA, so that the short run converges.
# The budget is the step count (reproducible); train.max_minutes caps wall time instead,
# if you prefer. Timings and the measurements behind these choices: docs/budgets.md.
budget: {name: cpu}
model: {dim: 32, dim_mults: [1, 2, 4]}
train:
  batch_size: 32
  lr: 5.0e-4
  warmup_steps: 500
  lr_schedule: cosine  # decays to lr * min_lr_ratio at max_steps (docs/budgets.md: why)
  min_lr_ratio: 0.05
  max_steps: 13000
  grad_clip: 1.0
  ema_decay: 0.998
  ema_every: 1
  ema_start: 1000
  ckpt_every: 500
  val_every: 2000
  num_threads: 2
# training watches open loop (20 episodes) and the mppi preset (10) at every validation
eval: {episodes: 20, final_episodes: 100, also: [mppi], also_episodes: 10}
# Medium and Large: the horizon and step count chosen per maze by an equal-training-time
# measurement (docs/budgets.md); training watches the mppi preset on 5 episodes there (its
# 600-800 steps cost more per episode; the share of training time: docs/budgets.md). Every planner there samples with 32
# of the model's T denoising steps (128 for VD, 256 for Diffuser; strided DDPM), so that
# the K = 16 planners fit the 2-core machine; its cost in score is measured in docs/budgets.md.
per_maze:
  medium: {maze: {horizon: 128}, train: {max_steps: 10000}, eval: {also_episodes: 5, sampling_steps: 32}}
  large: {maze: {horizon: 192}, train: {max_steps: 8000}, eval: {also_episodes: 5, sampling_steps: 32}}
# Diffuser plans at its own horizon (H = 256 / 384: Diffuser's maze2d settings), trained for
# the same time as VD's halved horizon: a step costs ~1.7x (Medium, 256 vs 128) and ~1.8x
# (Large, 384 vs 192) here (vdiff/training/steptime.py), so the step counts are VD's divided
# by that ratio. The Diffuser and VD columns then differ in their recipes (parameterization,
# T, horizon) at equal training time, as the paper's claim (half the horizon suffices) is about.
per_variant:
  diffuser:
    medium: {maze: {horizon: 256}, train: {max_steps: 6000}}
    large: {maze: {horizon: 384}, train: {max_steps: 4400}}
