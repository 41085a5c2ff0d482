# The seed paper's VD + MPPI + Replanning, as its code does it (scripts/mpc_eval_maze2d.py
# of KevinMathewT/DiffuserV2): K = 16 candidates, each scored by D4RL's normalized score
# (0..1) of its return when tracked in the true simulator for H - 1 steps (knowledge:
# simulator, privileged); weights exp(score / 4), normalized; the plan followed is the
# weighted mean of the candidates' states (close to their plain mean: on U-Maze the
# largest weight ratio is exp(127 / 552) = 1.26). Anchored replanning every
# H / num_segments steps while t < H, on {0: first state, t: current state, H - 1: goal}.
# One correction: a replan at t > 0 rolls each candidate out from row t, which holds the
# current state; the seed's code tracks rows 1.. of every plan from the current state
# (its behaviour: scorer.rollout_from: start). The cpu budget samples Medium and Large plans with 32
# of T = 128 denoising steps (eval.sampling_steps), where the seed samples all T. See
# docs/usage.md.
eval:
  planner:
    name: paper
    k: 16
    combine: mean
    temperature: 4.0
    scorer: {kind: sim, score: normalized, rollout: horizon, rollout_from: current}
    replan: {kind: anchored, every: null, num_segments: 4, warm_start: 0.0}
