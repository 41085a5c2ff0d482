"""Diffuser's Maze2D tracking controller, batched over N episodes.

jannerm/diffuser `scripts/plan_maze2d.py` plans once at t = 0 with row 0 = the current
observation, then at episode step t steers toward the NEXT planned state, row t + 1:

    action = (wp_xy - xy) + (wp_vel - vel)

and once t + 1 runs past the plan (t >= H - 1) toward the last row with its velocity set
to zero, so the agent settles on the goal instead of drifting on. Diffuser passes the
action unclipped and lets the env clip it; vdiff clips to [-1, 1] (the action space) so
the returned actions are valid as they are.
"""

import torch

from vdiff.config.knowledge import Read

#: What `track` reads beyond the plan and the observation: its clip, the task's action box
#: (every caller clips to the action space's bound, 1; the dataset's actions fill [-1, 1]).
TRACK_READS = frozenset({Read.action_bound})


def track(plan_states, t_in_plan, obs, clip: float | None = 1.0):
    """Actions that follow each episode's plan at its own step index.

    plan_states: [N, H, S] planned states (S >= 4: x, y, vx, vy first), row 0 = the state
        the plan started from.
    t_in_plan: [N] int, steps taken since the plan started (0 on the first act).
    obs: [N, >= 4] current observations [x, y, vx, vy].
    clip: bound of the action box ([-clip, clip]); None leaves the actions unclipped.
    Returns [N, 2] actions: a numpy float array if `obs` is numpy, else a torch tensor.
    numpy and torch inputs may be mixed; everything is computed in one vectorised pass.
    """
    as_numpy = not isinstance(obs, torch.Tensor)
    plan = torch.as_tensor(plan_states)
    obs_t = torch.as_tensor(obs, device=plan.device)
    t = torch.as_tensor(t_in_plan, device=plan.device).long()
    if plan.ndim != 3 or plan.shape[-1] < 4:
        raise ValueError(f"plan_states must be [N, H, >=4], got {tuple(plan.shape)}")
    n, horizon = plan.shape[:2]
    if obs_t.shape[0] != n or obs_t.ndim != 2 or obs_t.shape[-1] < 4:
        raise ValueError(f"obs must be [N={n}, >=4], got {tuple(obs_t.shape)}")
    if t.shape != (n,):
        raise ValueError(f"t_in_plan must be [N={n}], got {tuple(t.shape)}")
    if n and int(t.min()) < 0:
        raise ValueError("t_in_plan must be >= 0")

    nxt = t + 1  # Diffuser's waypoint: the planned state one step ahead
    past_end = nxt >= horizon  # [N]
    wp = plan[torch.arange(n, device=plan.device), nxt.clamp(max=horizon - 1)]  # [N, S]
    wp_vel = torch.where(past_end[:, None], torch.zeros_like(wp[:, 2:4]), wp[:, 2:4])
    dtype = torch.promote_types(plan.dtype, obs_t.dtype)
    action = (wp[:, :2].to(dtype) - obs_t[:, :2].to(dtype)) + (
        wp_vel.to(dtype) - obs_t[:, 2:4].to(dtype)
    )  # [N, 2]
    if clip is not None:
        action = action.clamp(-clip, clip)
    return action.cpu().numpy() if as_numpy else action
