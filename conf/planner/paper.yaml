# The paper's VD + MPPI + Replanning: K candidates scored by rolling them out in the true
# simulator (privileged information), combined by their softmax-weighted mean, replanned
# anchored in absolute time every H / num_segments steps while t < H.
eval:
  planner: {name: paper, k: 16, scorer: sim, combine: mean, temperature: 1.0,
            replan: anchored, replan_every: null, num_segments: 4, warm_start: 0.0}
