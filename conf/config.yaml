# Base of every run. Pick groups with `vdiff train maze=medium param=eps budget=smoke`,
# set values with `key=value` (e.g. train.lr=1e-3, diffusion.eta=0.5, seed=1).
defaults:
  variant: vd
  maze: umaze
  param: null  # the variant's parameterization unless param=eps|x0|v is given
  budget: cpu
  # the planner of `vdiff train`'s evaluations, `vdiff eval` and `vdiff plan` unless
  # planner=NAME (conf/planner/) is given: Diffuser's open loop needs no file beside the
  # model and knows nothing beyond the dataset and the goal, so it runs on any model and
  # its score is never helped by the simulator or a map (docs/usage.md)
  planner: open_loop

diffusion:
  # T follows the variant's table entry for the chosen maze unless overridden.
  n_timesteps: ${variant.n_timesteps.${maze.name}}

seed: 0
resume: false
run_dir: runs
