# Network output: v.
param: v
diffusion:
  parameterization: v
