# MPPI on a hand-written copy of the simulator: K candidates scored by tracking each on the
# point mass's equations (point.xml's constants, MuJoCo's implicit-damping step) and the
# maze's wall map (the `model` scorer; knowledge: dynamics+map, which Diffuser, CQL and
# IQL never get), the best one followed, receding-horizon replanning for the whole
# episode, each replan warm-started from the last plan (a quarter of the denoising steps)
# with the plan being followed kept as a candidate (without it, receding plans that end on
# row H-1 never arrive). The candidates arrive at different
# rows: candidate j conditions the goal on row (1, 3/4, 1/2, 1/4)[j % 4] x (H - 1) and
# holds it, so a start near the goal need not take the whole horizon to get there.
# Its scores: results/planners/. per_maze: the denoising steps (eval.planner.sampling_steps,
# a cold plan's; a warm replan takes replan.warm_start x them) and K chosen for their cost on
# held-out episodes (results/planning_cost/); the presets built on this one inherit them.
eval:
  planner:
    name: mppi
    k: 16
    combine: select
    temperature: 1.0
    scorer: {kind: model}
    replan: {kind: receding, every: 32, num_segments: 4, warm_start: 0.25, keep_previous: true}
    goals: {arrival_fractions: [1.0, 0.75, 0.5, 0.25]}
per_maze:
  umaze:
    eval: {planner: {sampling_steps: 8, k: 12}}
  medium: {}
  large: {}
