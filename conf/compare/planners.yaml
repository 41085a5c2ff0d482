# Issue 4's comparison: the same checkpoints and episodes through every planner below.
#   python -m vdiff.evaluation.compare CHECKPOINT... --grid planners --episodes 50
# Each row is a preset of conf/planner/ and field overrides of eval.planner. `sim` scorers
# roll candidates out in a copy of the true simulator: privileged, marked in the table.
# K = 16 candidates everywhere MPPI is on; replan_every = H / num_segments = 32 on U-Maze.
# Receding rows keep the plan being followed as a candidate (keep_previous): every receding
# plan puts the goal on row H - 1, so without it each replan pushes the arrival ~100 steps
# further out and the agent never arrives.
rows:
  - {label: "open loop (Diffuser)", preset: open_loop}
  # the paper's MPPI: simulator scores, weighted mean of the trajectories
  - {label: "sim + mean, anchored (the paper)", preset: paper}
  - {label: "sim + mean, receding", preset: paper, set: {replan: receding, replan_every: 32, keep_previous: true}}
  - {label: "sim + select, anchored", preset: paper, set: {combine: select}}
  - {label: "sim + select, receding", preset: paper, set: {combine: select, replan: receding, replan_every: 32, keep_previous: true}}
  - {label: "sim + select, receding, warm 0.25", preset: paper, set: {combine: select, replan: receding, replan_every: 32, warm_start: 0.25, keep_previous: true}}
  # no simulator: scored from the plan itself, or from the plan tracked on the point-mass model
  - {label: "plan + select, anchored", preset: paper, set: {scorer: plan, combine: select}}
  - {label: "plan + select, receding", preset: paper, set: {scorer: plan, combine: select, replan: receding, replan_every: 32, keep_previous: true}}
  - {label: "plan + select, receding, warm 0.25", preset: paper, set: {scorer: plan, combine: select, replan: receding, replan_every: 32, warm_start: 0.25, keep_previous: true}}
  # the model scorer (no simulator); "arrival": candidate j puts the goal on row
  # (1, 3/4, 1/2, 1/4)[j % 4] x (H - 1) and holds it (the mppi preset's arrival_fractions)
  - {label: "model + select, anchored, arrival", preset: mppi, set: {replan: anchored, replan_every: null, warm_start: 0.0, keep_previous: false}}
  - {label: "model + select, receding, arrival", preset: mppi, set: {warm_start: 0.0}}
  - {label: "model + select, receding, warm 0.25", preset: mppi, set: {arrival_fractions: null}}
  - {label: "model + select, receding, warm 0.25, arrival (the mppi preset)", preset: mppi}
  - {label: "sim + select, receding, warm 0.25, arrival", preset: paper, set: {combine: select, replan: receding, replan_every: 32, warm_start: 0.25, keep_previous: true, arrival_fractions: [1.0, 0.75, 0.5, 0.25]}}
