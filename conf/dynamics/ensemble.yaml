# A learned dynamics model for the `learned` scorer: an ensemble of MLPs s' = f(s, a),
# residuals over a constant-velocity prior, trained on the dataset's transitions only.
# vdiff dynamics train maze=umaze [budget=smoke|cpu|gpu|paper] [key=value ...]
budget: cpu
model:
  members: 5
  hidden: [128, 128, 128]
train:
  batch_size: 256
  lr: 1.0e-3
budgets:
  # seconds: a wiring check, not a model, on the runs' small smoke dataset (not D4RL's 1M
  # steps, which take ~100 s to generate)
  smoke:
    data: {generate_steps: 20000}
    model: {members: 2, hidden: [32, 32]}
    train: {max_steps: 50, val_every: 25, val_batches: 2}
    eval: {windows: 50, probe_starts: 20}
  # a few minutes on one CPU thread (~25 ms a step quiet, ~40 ms beside two trainings)
  cpu: &cpu
    train: {max_steps: 6000, val_every: 1000}
  # the table's other budgets: the same few minutes (the dynamics are not what they scale)
  gpu: *cpu
  paper: *cpu
