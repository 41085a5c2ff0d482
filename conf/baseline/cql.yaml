# CQL (Kumar et al., 2020) through d3rlpy 2.8.0 on our Maze2D datasets, rewards relabelled
# for the maze's fixed goal (1 within 0.5 of it). Hyperparameters: d3rlpy's CQL
# reproduction for D4RL (actor lr 1e-4, critic lr 3e-4, temperature lr 1e-4, fixed alpha
# with conservative weight 5.0, 10 sampled actions, MLP 256x256x256, batch 256).
# vdiff baseline cql umaze [budget=smoke|cpu|paper] [seed=1] [key=value ...]
budget: cpu
cql:
  actor_lr: 1.0e-4
  critic_lr: 3.0e-4
  temp_lr: 1.0e-4
  alpha_lr: 0.0
  conservative_weight: 5.0
  n_action_samples: 10
  hidden: [256, 256, 256]
train: {batch_size: 256, gamma: 0.99}
budgets:
  # Seconds: a small network on a 20k-step dataset; checks the pipeline, learns nothing.
  smoke:
    data: {generate_steps: 20000}
    cql: {hidden: [32, 32], n_action_samples: 4}
    train: {steps: 100, batch_size: 32, ckpt_every: 50, log_every: 25}
    eval: {episodes: 4}
  # What a 2-core machine trains in about an hour (docs/budgets.md): a CQL step (sampled actions x sources
  # x critics) costs ~10x an IQL step, so far fewer steps (timings: docs/budgets.md). A step
  # count, not a wall-clock cap, so the budget does not depend on the load.
  cpu:
    train: {steps: 6000, ckpt_every: 1000, log_every: 250, num_threads: 2}
    eval: {episodes: 100}
  # CQL's paper / d3rlpy's reproduction: 1M / 500k gradient steps.
  paper:
    train: {steps: 1000000, ckpt_every: 50000, log_every: 1000}
    eval: {episodes: 100}
  # The planners' `gpu` budget (scripts/gpu_table.sh, 15 minutes for the U-Maze table): the
  # cpu budget on the GPU and the machine's cores, training capped at 8 minutes.
  gpu:
    extends: cpu
    train: {device: "cuda:0", num_threads: 2, max_minutes: 8}
