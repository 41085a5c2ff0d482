# Table I of the seed paper: its columns in the paper's order, how vdiff makes each, and the
# paper's own scores (its Table I; `average` is its "Single-task Avg" row). `vdiff
# reproduce-table` fills the cells; a column is added here, not in code.
#   train:    overrides of the training run (diffusion columns)
#   evaluate: overrides of how the `depends` column's model is evaluated: a planner preset
#             of conf/planner/ (planner=NAME), which holds what it sets per maze
#   baseline: a vdiff.baselines algorithm (mppi, cql, iql) instead of a diffusion training
#   knows:    what the planner uses beyond the dataset and the goal (simulator, dynamics+map,
#             map, none); `simulator` columns are marked privileged. Checked, maze by maze,
#             against what the column's planner reads (vdiff.config.knowledge)
mazes: {umaze: U-Maze, medium: Medium, large: Large}
columns:
  - {key: mppi, label: MPPI, baseline: mppi, knows: simulator,
     paper: {umaze: 0.332, medium: 0.102, large: 0.051, average: 0.162}}
  - {key: cql, label: CQL, baseline: cql,
     paper: {umaze: 0.057, medium: 0.050, large: 0.125, average: 0.077}}
  - {key: iql, label: IQL, baseline: iql,
     paper: {umaze: 0.474, medium: 0.349, large: 0.586, average: 0.470}}
  - {key: diffuser, label: Diffuser, train: [variant=diffuser],
     paper: {umaze: 1.139, medium: 1.215, large: 1.230, average: 1.195}}
  - {key: vd, label: VD eta=0, train: [variant=vd],
     paper: {umaze: 1.341, medium: 1.232, large: 1.244, average: 1.272}}
  - {key: vd_eta05, label: VD eta=0.5, train: [variant=vd], evaluate: [diffusion.eta=0.5],
     depends: vd, paper: {umaze: 1.355, medium: 1.322, large: 1.094, average: 1.257}}
  # the paper's procedure: candidates scored in the simulator (conf/planner/paper.yaml); the
  # paper has no Large score for it
  - {key: vd_mppi, label: VD+MPPI+Replan, train: [variant=vd], evaluate: [planner=paper],
     depends: vd, knows: simulator, paper: {umaze: 1.379, medium: 1.391}}
  # ours, not in the paper: candidates scored on the point mass's equations and the map
  - {key: vd_mppi_model, label: VD+MPPI (dynamics+map), train: [variant=vd],
     evaluate: [planner=mppi], depends: vd, knows: dynamics+map}
  # ours: the same planner scored on dynamics and a map learned from the dataset alone
  # (conf/planner/learned.yaml: its settings per maze and why)
  - {key: vd_mppi_learned, label: VD+MPPI (learned scorer), train: [variant=vd],
     evaluate: [planner=learned], depends: vd}
  # ours, not in the paper: trained on the trips that reach their goal, padded with
  # the arrival at rest (variant=arrive), so a plan takes the time its trip needs; open loop
  - {key: arrive, label: VD arrive (open loop), train: [variant=arrive]}
  # the vdiff planner: that model under MPPI with the learned scorer (the dataset alone;
  # conf/planner/vdiff.yaml: its settings per maze and why)
  - {key: vdiff, label: vdiff planner, train: [variant=arrive], evaluate: [planner=vdiff],
     depends: arrive}
