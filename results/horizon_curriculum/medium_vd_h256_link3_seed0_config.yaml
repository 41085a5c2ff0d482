maze:
  name: medium
  horizon: 256
  task: single
variant:
  name: vd
  n_timesteps:
    umaze: 32
    medium: 128
    large: 128
param: v
budget:
  name: cpu
diffusion:
  parameterization: v
  n_timesteps: 128
  eta: 0.0
  clip_denoised: true
  loss_type: l2
  action_weight: 1.0
  discount: 1.0
  vlb_term: false
  timestep_weighting: none
model:
  dim: 32
  dim_mults:
  - 1
  - 2
  - 4
data:
  path: null
  generate_steps: null
  normalizer: limits
  segmentation: fixed_goal
  val_fraction: 0.02
  num_workers: 0
  seed: 0
train:
  batch_size: 32
  lr: 0.00025
  weight_decay: 0.0
  warmup_steps: 200
  lr_schedule: cosine
  min_lr_ratio: 0.05
  max_steps: 10000
  max_minutes: 65.0
  grad_clip: 1.0
  ema_decay: 0.998
  ema_every: 1
  ema_start: 500
  ckpt_every: 500
  log_every: 50
  val_every: 2000
  val_batches: 8
  accelerator: auto
  devices: auto
  strategy: auto
  precision: 32-true
  init_from: releases/cpu/medium/vd_h256_link2/seed0.safetensors
  init_sha256: 69a20ec6bb76de839cde8288454ddcce593c6b3f638812784c2a6a67d676e0f8
  num_threads: 1
  progress: true
eval:
  enabled: true
  episodes: 20
  final_episodes: 100
  sampling_steps: 32
  sampler: ddpm
  seed: 1
  figure: true
  planner:
    name: open_loop
    k: 1
    scorer: plan
    combine: select
    temperature: 1.0
    replan: none
    replan_every: null
    num_segments: 4
    warm_start: 0.0
    keep_previous: false
  also_episodes: 5
seed: 0
resume: false
run_dir: runs/study39
