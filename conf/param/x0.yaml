# Network output: x0.
param: x0
diffusion:
  parameterization: x0
