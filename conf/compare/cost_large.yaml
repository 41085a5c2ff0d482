# Planning at a fraction of the cost (large): the vdiff planner (`planner=vdiff`, its large
# entry) with fewer denoising steps or fewer replans, on held-out episodes (evaluation seed
# 1) of the released arrive model:
#   vdiff compare releases/cpu/large/arrive/seed0.safetensors grid=cost_large seed=1 \
#     episodes=50 out=results/planning_cost/large threads=1
# The table samples large plans with 32 of the model's T = 128 steps (the cpu budget), so
# every row says its steps; a warm replan denoises warm_start x sampling_steps of them, a
# cold one (cold_stall) all sampling_steps.
rows:
  - {label: "vdiff planner (32 cold / 8 warm steps, replan every 32, K 16)", preset: vdiff, eval: {sampling_steps: 32}}
  - {label: "8 cold / 2 warm steps", preset: vdiff, eval: {sampling_steps: 8}}
  - {label: "8 cold / 1 warm step (warm 0.125)", preset: vdiff, set: {replan.warm_start: 0.125}, eval: {sampling_steps: 8}}
  - {label: "8 cold / 2 warm steps, replan every 64", preset: vdiff, set: {replan.every: 64}, eval: {sampling_steps: 8}}
  - {label: "4 cold / 1 warm step", preset: vdiff, eval: {sampling_steps: 4}}
  - {label: "8 cold / 2 warm steps, K 12", preset: vdiff, set: {k: 12}, eval: {sampling_steps: 8}}
