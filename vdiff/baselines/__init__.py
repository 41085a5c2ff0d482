"""The baselines of the paper's Table I, evaluated exactly like the planners.

- ``mppi``: sampling MPC (Williams et al.) on the *true* MuJoCo dynamics (privileged).
- ``offline``: CQL and IQL from d3rlpy, trained on our Maze2D datasets with the reward
  relabelled for the maze's fixed goal, wrapped as a ``Policy``.
- ``rollout``: batched simulator rollouts that match ``Maze2DEnv.step`` bit for bit.
- ``config``: their typed schema (``conf/baseline/*.yaml``); ``run``: train, evaluate,
  write ``eval.json``; ``cli``: ``vdiff baseline mppi|cql|iql MAZE [key=value ...]``.

Import the submodules directly: this package imports nothing, so the CLI stays fast and
d3rlpy is loaded only by the offline baselines.
"""
