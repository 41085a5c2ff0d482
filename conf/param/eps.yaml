# Network output: eps.
param: eps
diffusion:
  parameterization: eps
