# MPPI without the simulator: K candidates scored by tracking each on the point mass's
# equations and the maze map (the `model` scorer), the best one followed, receding-horizon
# replanning for the whole episode, each replan warm-started from the last plan (a quarter
# of the denoising steps) with the plan being followed kept as a candidate (without it,
# receding plans that end on row H-1 never arrive). Pilot on 20 U-Maze episodes (step-5500
# cpu model, K=8): 1.30 against 1.04 open loop; warm 0.25 vs from noise: 1.30 vs 1.28 at
# 3x the decisions per second.
eval:
  planner: {name: mppi, k: 16, scorer: model, combine: select, temperature: 1.0,
            replan: receding, replan_every: 32, num_segments: 4, warm_start: 0.25,
            keep_previous: true}
