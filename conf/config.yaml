# Base of every run. Pick groups with `vdiff train maze=medium param=eps budget=smoke`,
# set values with `key=value` (e.g. train.lr=1e-3, diffusion.eta=0.5, seed=1).
defaults:
  variant: vd
  maze: umaze
  param: null  # the variant's parameterization unless param=eps|x0|v is given
  budget: cpu

diffusion:
  # T follows the variant's table entry for the chosen maze unless overridden.
  n_timesteps: ${variant.n_timesteps.${maze.name}}

seed: 0
resume: false
run_dir: runs
