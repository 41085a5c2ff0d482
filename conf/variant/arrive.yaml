# VD trained to arrive and stay: the paper's v-prediction recipe (T = 32 / 128 / 128) on
# trips that reach their goal, padded with the arrival at rest (data.arrival=hold), so a
# plan ends when its trip does instead of lasting the whole horizon. Knows only the dataset.
variant:
  name: arrive
  n_timesteps: {umaze: 32, medium: 128, large: 128}
param: v
diffusion:
  parameterization: v
  eta: 0.0
data:
  segmentation: timeouts
  arrival: hold
