# MPPI without the simulator: K candidates scored from the plans themselves (reward along
# the plan, penalties for walls and infeasible steps), the best one followed, receding-
# horizon replanning for the whole episode, each replan warm-started from the last plan.
eval:
  planner: {name: mppi, k: 16, scorer: plan, combine: select, temperature: 1.0,
            replan: receding, replan_every: 32, num_segments: 4, warm_start: 0.5}
