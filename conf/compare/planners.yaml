# The same checkpoints and episodes through every planner below (`make compare-planners`):
#   vdiff compare CHECKPOINT... grid=planners episodes=50
# Each row is a preset of conf/planner/ and field overrides of eval.planner, composed as
# `vdiff eval CKPT planner=PRESET eval.planner.KEY=VALUE ...` would on the checkpoints'
# maze (a preset's per-maze entry applies); `{dynamics}` is the released dynamics model of
# the checkpoints' maze and budget. A row without a preset is the default planner (open
# loop). Labels say
# what each scorer knows beyond the dataset and the goal: `sim` rolls candidates out in a
# copy of the true simulator (simulator: privileged, marked in the table); `model` tracks
# them on the point mass's equations and the wall map, and `plan` penalises walls and
# steps the point mass cannot make (both dynamics+map).
# K = 16 candidates everywhere MPPI is on; replan.every = H / replan.num_segments = 32 on U-Maze.
# Receding rows keep the plan being followed as a candidate (keep_previous): every receding
# plan puts the goal on row H - 1, so without it each replan pushes the arrival ~100 steps
# further out and the agent never arrives.
# The rows built on `paper` with *steps_t1 keep the settings they were measured with:
# returns in reward steps, softmax at temperature 1 (nearly an argmax), rollouts to the
# episode's end; the paper's own weights are the `paper` preset (the last two rows).
steps_t1: &steps_t1 {temperature: 1.0, scorer.score: steps, scorer.rollout: episode}
rows:
  - {label: "open loop (Diffuser; knows none)", preset: open_loop}
  - {label: "sim + mean, anchored, steps at T 1 (simulator)", preset: paper, set: {<<: *steps_t1}}
  - {label: "sim + mean, receding, steps at T 1 (simulator)", preset: paper, set: {<<: *steps_t1, replan.kind: receding, replan.every: 32, replan.keep_previous: true}}
  - {label: "sim + select, anchored (simulator)", preset: paper, set: {<<: *steps_t1, combine: select}}
  - {label: "sim + select, receding (simulator)", preset: paper, set: {<<: *steps_t1, combine: select, replan.kind: receding, replan.every: 32, replan.keep_previous: true}}
  - {label: "sim + select, receding, warm 0.25 (simulator)", preset: paper, set: {<<: *steps_t1, combine: select, replan.kind: receding, replan.every: 32, replan.warm_start: 0.25, replan.keep_previous: true}}
  # scored from the plan itself: walls from the map, steps checked on the point mass's equations
  - {label: "plan + select, anchored (dynamics+map)", preset: paper, set: {<<: *steps_t1, scorer.kind: plan, combine: select}}
  - {label: "plan + select, receding (dynamics+map)", preset: paper, set: {<<: *steps_t1, scorer.kind: plan, combine: select, replan.kind: receding, replan.every: 32, replan.keep_previous: true}}
  - {label: "plan + select, receding, warm 0.25 (dynamics+map)", preset: paper, set: {<<: *steps_t1, scorer.kind: plan, combine: select, replan.kind: receding, replan.every: 32, replan.warm_start: 0.25, replan.keep_previous: true}}
  # the model scorer (a hand-written copy of the simulator); "arrival": candidate j puts
  # the goal on row (1, 3/4, 1/2, 1/4)[j % 4] x (H - 1) and holds it (the mppi preset's
  # arrival_fractions)
  - {label: "model + select, anchored, arrival (dynamics+map)", preset: mppi, set: {replan.kind: anchored, replan.every: null, replan.warm_start: 0.0, replan.keep_previous: false}}
  - {label: "model + select, receding, arrival (dynamics+map)", preset: mppi, set: {replan.warm_start: 0.0}}
  - {label: "model + select, receding, warm 0.25 (dynamics+map)", preset: mppi, set: {goals.arrival_fractions: null}}
  - {label: "model + select, receding, warm 0.25, arrival (the mppi preset; dynamics+map)", preset: mppi}
  - {label: "sim + select, receding, warm 0.25, arrival (simulator)", preset: paper, set: {<<: *steps_t1, combine: select, replan.kind: receding, replan.every: 32, replan.warm_start: 0.25, replan.keep_previous: true, goals.arrival_fractions: [1.0, 0.75, 0.5, 0.25]}}
  # the seed paper's MPPI: normalized scores of H - 1 simulator steps, exp(score / 4), mean
  - {label: "sim + mean, anchored, normalized at T 4 (the paper preset; simulator)", preset: paper}
  - {label: "the paper preset, rollouts from row 0 as the seed's code (simulator)", preset: paper, set: {scorer.rollout_from: start}}
  # the mppi preset scored on dynamics and a map learned from the dataset alone (knows none)
  - {label: "learned + select, receding, warm 0.25, arrival, axis contact (knows none)", preset: mppi, set: {scorer.kind: learned, scorer.dynamics: "{dynamics}"}}
  # the same with the learned wall as the level-0.1 set of the blurred visited grid, which a
  # move slides along: Table I's "VD+MPPI (learned scorer)" column on Medium and Large
  - {label: "learned + select, receding, warm 0.25, arrival, smooth contact at 0.1 (the table's learned scorer on Medium and Large; knows none)", preset: mppi, set: {scorer.kind: learned, scorer.dynamics: "{dynamics}", scorer.contact: smooth, scorer.contact_level: 0.1}}
  # and with the grid blurred wider (2 cells): the learned preset on U-Maze, that column's
  # planner there (conf/planner/learned.yaml)
  - {label: "learned + select, receding, warm 0.25, arrival, smooth contact at 0.1, blur 2 (the table's learned scorer on U-Maze; knows none)", preset: learned}
