# IQL (Kostrikov et al., 2021) through d3rlpy 2.8.0 on our Maze2D datasets, rewards
# relabelled for the maze's fixed goal (1 within 0.5 of it). Hyperparameters: IQL's D4RL
# settings as in d3rlpy's reproduction (expectile 0.7, beta 3.0, max weight 100, lr 3e-4,
# batch 256, MLP 256x256, cosine decay of the actor's lr). Not used: d3rlpy's
# ReturnBasedRewardScaler (x1000 / return range), which needs meaningful episodes; our
# stream is one trajectory and its 0/1 rewards are on a unit scale already.
# vdiff baseline iql umaze [budget=smoke|cpu|paper] [seed=1] [key=value ...]
budget: cpu
iql:
  actor_lr: 3.0e-4
  critic_lr: 3.0e-4
  expectile: 0.7
  weight_temp: 3.0
  max_weight: 100.0
  hidden: [256, 256]
  actor_cosine: true
train: {batch_size: 256, gamma: 0.99}
budgets:
  # Seconds: a small network on a 20k-step dataset; checks the pipeline, learns nothing.
  smoke:
    data: {generate_steps: 20000}
    iql: {hidden: [64, 64]}
    train: {steps: 200, batch_size: 64, ckpt_every: 100, log_every: 50}
    eval: {episodes: 4}
  # What a 2-core machine trains in about an hour (timings: docs/budgets.md). A step
  # count, not a wall-clock cap, so the budget does not depend on the load.
  cpu:
    train: {steps: 100000, ckpt_every: 5000, log_every: 500, num_threads: 2}
    eval: {episodes: 100}
  # IQL's paper: 1M gradient steps.
  paper:
    train: {steps: 1000000, ckpt_every: 50000, log_every: 1000}
    eval: {episodes: 100}
  # The planners' `gpu` budget (scripts/gpu_table.sh, 15 minutes for the U-Maze table): the
  # cpu budget on the GPU and the machine's cores, training capped at 8 minutes.
  gpu:
    extends: cpu
    train: {device: "cuda:0", num_threads: 2, max_minutes: 8}
