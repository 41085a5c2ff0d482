# Planning at a fraction of the cost (U-Maze): the vdiff planner (`planner=vdiff`: on U-Maze
# the mppi preset on the learned scorer, closest-approach ties, smooth contact) with fewer denoising steps, fewer candidates or fewer replans. Measured on held-out
# episodes (evaluation seed 1) of the released arrive models:
#   vdiff compare releases/cpu/umaze/arrive/seed0.safetensors grid=cost_umaze seed=1 \
#     episodes=100 out=results/planning_cost/umaze threads=1
# `eval:` sets how plans are sampled (T = 32 on U-Maze; a warm replan denoises
# replan.warm_start x sampling_steps of them). The rows keep the preset as it was measured
# (sampling_steps: null, K 16), so their results keep their keys; the last row is the
# default the study chose.
rows:
  - {label: "vdiff planner (32 cold / 8 warm steps, replan every 32, K 16)", preset: vdiff, set: {sampling_steps: null, k: 16}}
  - {label: "16 cold / 4 warm steps", preset: vdiff, set: {sampling_steps: null, k: 16}, eval: {sampling_steps: 16}}
  - {label: "8 cold / 2 warm steps", preset: vdiff, set: {sampling_steps: null, k: 16}, eval: {sampling_steps: 8}}
  - {label: "4 cold / 1 warm steps", preset: vdiff, set: {sampling_steps: null, k: 16}, eval: {sampling_steps: 4}}
  - {label: "8 cold / 2 warm steps, DDIM", preset: vdiff, set: {sampling_steps: null, k: 16}, eval: {sampling_steps: 8, sampler: ddim}}
  - {label: "8 cold / 1 warm step (warm 0.125)", preset: vdiff, set: {replan.warm_start: 0.125, sampling_steps: null, k: 16}, eval: {sampling_steps: 8}}
  - {label: "8 cold / 2 warm steps, replan every 64", preset: vdiff, set: {replan.every: 64, sampling_steps: null, k: 16}, eval: {sampling_steps: 8}}
  - {label: "8 cold / 2 warm steps, K 8", preset: vdiff, set: {k: 8, sampling_steps: null}, eval: {sampling_steps: 8}}
  - {label: "8 cold / 2 warm steps, replan every 48", preset: vdiff, set: {replan.every: 48, sampling_steps: null, k: 16}, eval: {sampling_steps: 8}}
  - {label: "8 cold / 2 warm steps, replan every 40", preset: vdiff, set: {replan.every: 40, sampling_steps: null, k: 16}, eval: {sampling_steps: 8}}
  - {label: "8 cold / 2 warm steps, K 12", preset: vdiff, set: {k: 12, sampling_steps: null}, eval: {sampling_steps: 8}}
  - {label: "the vdiff preset's U-Maze default (8 cold / 2 warm steps, K 12, its own eval.planner.sampling_steps)", preset: vdiff}
