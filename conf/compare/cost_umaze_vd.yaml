# Planning at a fraction of the cost (U-Maze), the other two MPPI columns of Table I on the
# VD models: the mppi preset (dynamics+map) and the learned-scorer preset (none), each as
# today (T = 32 steps cold, 8 warm), at 8 cold / 2 warm steps and at 8 / 2 with K 12, on
# held-out episodes:
#   vdiff compare releases/cpu/umaze/vd/seed0.safetensors grid=cost_umaze_vd seed=1 \
#     episodes=100 out=results/planning_cost/umaze_vd threads=1
# The rows keep the presets as they were measured (sampling_steps: null, K 16; their
# U-Maze defaults since are 8 / 12), so their results keep their keys.
rows:
  - {label: "mppi preset (32 cold / 8 warm steps; dynamics+map)", preset: mppi, set: {sampling_steps: null, k: 16}}
  - {label: "mppi preset, 8 cold / 2 warm steps (dynamics+map)", preset: mppi, set: {sampling_steps: null, k: 16}, eval: {sampling_steps: 8}}
  - {label: "learned preset (32 cold / 8 warm steps; none)", preset: learned, set: {sampling_steps: null, k: 16}}
  - {label: "learned preset, 8 cold / 2 warm steps (none)", preset: learned, set: {sampling_steps: null, k: 16}, eval: {sampling_steps: 8}}
  - {label: "mppi preset, 8 cold / 2 warm steps, K 12 (dynamics+map)", preset: mppi, set: {k: 12, sampling_steps: null}, eval: {sampling_steps: 8}}
  - {label: "learned preset, 8 cold / 2 warm steps, K 12 (none)", preset: learned, set: {k: 12, sampling_steps: null}, eval: {sampling_steps: 8}}
