# Velocity Diffuser (the paper): v-prediction with half of Diffuser's steps, T = 32 / 128 / 128.
# The paper's two columns are eta = 0 and eta = 0.5 (`diffusion.eta=0.5`).
variant:
  name: vd
  n_timesteps: {umaze: 32, medium: 128, large: 128}
param: v
diffusion:
  parameterization: v
  eta: 0.0
