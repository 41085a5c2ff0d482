# The vdiff planner, Table I's "vdiff planner" column (conf/table/paper.yaml, on the
# `arrive` models): the mppi preset with the scorer learned from the dataset alone (knows
# none), ties between candidates of equal return broken by their closest approach to the
# goal, and the learned wall as the level set of the blurred visited grid, along which a
# simulated move slides (contact=smooth).
# {dynamics}: the released dynamics model of the evaluated model's budget and maze
# (releases/<budget>/<maze>/dynamics/seed0.safetensors); eval.planner.scorer.dynamics=PATH names
# another.
# per_maze: what each maze sets differently, chosen on held-out episodes there
# (results/vdiff_selection/; the denoising steps and K for their cost:
# results/planning_cost/: U-Maze's inherited from the mppi preset, Medium's 8 / 12 its
# own); a maze without an entry is refused. Medium and Large replan
# from noise where the particle left its plan (cold_stall); Large also plans with the
# learned-scorer preset's Large settings (level 0.1, waypoints in sight, geodesic ties).
extends: mppi
eval:
  planner:
    name: vdiff
    scorer: {kind: learned, dynamics: "{dynamics}", tie_break: closest, contact: smooth}
per_maze:
  umaze: {}
  medium:
    eval: {planner: {sampling_steps: 8, k: 12, replan: {cold_stall: 0.5}}}
  large:
    eval:
      planner:
        scorer: {contact_level: 0.1, tie_break: geodesic}
        replan: {cold_stall: 0.5}
        goals: {waypoint: sight}
