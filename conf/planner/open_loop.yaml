# Diffuser's open loop: one plan per episode from start to goal, tracked to the end.
eval:
  planner: {name: open_loop, k: 1, replan: {kind: none, warm_start: 0.0}}
