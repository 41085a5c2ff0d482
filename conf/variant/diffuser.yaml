# Diffuser (Janner et al. 2022): x0-prediction, T = 64 / 256 / 256.
variant:
  name: diffuser
  n_timesteps: {umaze: 64, medium: 256, large: 256}
param: x0
diffusion:
  parameterization: x0
  eta: 0.0
