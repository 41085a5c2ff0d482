"""How well a dynamics model predicts held-out data, beside the point mass's equations.

- one step: the error of s'_hat on every held-out transition (RMSE of positions and of
  velocities), over all transitions and over the contact ones (where the free point mass
  misses the velocity by > 0.05: a wall stopped the particle);
- open loop: from the first state of a held-out window, the window's own actions for
  ``rollout_steps`` steps, the position error at every step (mean, and at the last step
  its mean, median and 95th percentile);
- wall probe: held-out states driven with a constant full action along each axis for
  ``rollout_steps`` steps; the fraction of rollouts whose position ever enters a wall
  square of the maze map (the map is used to measure, never by the model). The
  simulator's rate is 0. The ensemble's disagreement inside and outside walls says
  whether it could flag such states.

The reference is `PointMassLimits`' free-space step: the true dynamics without walls,
exact off the walls (and so wrong on every contact, and through every wall).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from vdiff.envs.maps import get_maze, is_free
from vdiff.envs.pointmass import PointMassLimits

Step = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
CONTACT_VELOCITY_ERROR = 0.05


def point_mass_step(limits: PointMassLimits | None = None) -> Step:
    """PointMassLimits' free-space step (MuJoCo's implicit damping, no walls), batched."""
    lim = limits or PointMassLimits()

    def step(state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        v = state[..., 2:4].clamp(-lim.max_velocity, lim.max_velocity) * (1 - lim.decay)
        v = v + lim.gain * action
        return torch.cat([state[..., :2] + lim.dt * v, v], dim=-1)

    return step


def _window_starts(bounds: np.ndarray, length: int, count: int, seed: int) -> np.ndarray:
    """Up to ``count`` start rows (stream rows) of ``length``-row windows inside episodes."""
    starts = [np.arange(a, b - length + 1) for a, b in bounds if b - a >= length]
    if not starts:
        return np.zeros(0, dtype=np.int64)
    every = np.concatenate(starts)
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(every, size=min(count, len(every)), replace=False))


def _rmse(err: torch.Tensor) -> float:
    return float(err.pow(2).sum(-1).mean().sqrt()) if len(err) else float("nan")


def one_step_errors(step: Step, states, actions, next_states) -> dict[str, float]:
    """RMSE of positions and velocities (raw units), over all and contact transitions."""
    s, a, s1 = (torch.as_tensor(x, dtype=torch.float64) for x in (states, actions, next_states))
    free = point_mass_step()(s, a)
    contact = (free[:, 2:4] - s1[:, 2:4]).abs().amax(-1) > CONTACT_VELOCITY_ERROR
    with torch.no_grad():
        pred = step(s, a).double()
    err = pred - s1
    return {"transitions": len(s), "contact_transitions": int(contact.sum()),
            "pos_rmse": _rmse(err[:, :2]), "vel_rmse": _rmse(err[:, 2:4]),
            "contact_pos_rmse": _rmse(err[contact, :2]), "contact_vel_rmse": _rmse(err[contact, 2:4])}


def rollout_errors(step: Step, observations: np.ndarray, actions: np.ndarray,
                   starts: np.ndarray, steps: int) -> dict[str, float]:
    """Open-loop position error of ``step`` from each window's first state."""
    obs = torch.as_tensor(observations, dtype=torch.float64)
    act = torch.as_tensor(actions, dtype=torch.float64)
    idx = torch.as_tensor(starts)
    s = obs[idx]
    errors = []
    with torch.no_grad():
        for t in range(steps):
            s = step(s, act[idx + t]).double()
            errors.append((s[:, :2] - obs[idx + t + 1, :2]).norm(dim=-1))
    err = torch.stack(errors, 1)  # [W, steps]
    last = err[:, -1].numpy()
    return {"windows": len(idx), "steps": steps, "pos_error_mean": float(err.mean()),
            "final_pos_error_mean": float(last.mean()),
            "final_pos_error_median": float(np.median(last)),
            "final_pos_error_p95": float(np.quantile(last, 0.95))}


_DIRECTIONS = torch.tensor([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]], dtype=torch.float64)


def wall_probe(step: Step, maze: str, states: np.ndarray, steps: int,
               spread: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None
               ) -> dict[str, float]:
    """Drive ``states`` [P, 4] at full action along +-x and +-y for ``steps`` steps."""
    spec = get_maze(maze)
    s0 = torch.as_tensor(states, dtype=torch.float64)
    s = s0.repeat_interleave(len(_DIRECTIONS), 0)  # [4P, 4]
    u = _DIRECTIONS.repeat(len(s0), 1)
    entered = np.zeros(len(s), dtype=bool)
    inside, outside = [], []
    with torch.no_grad():
        for _ in range(steps):
            if spread is not None:
                free = torch.as_tensor(is_free(spec, s[:, :2].numpy()))
                d = spread(s, u).double()
                inside.append(d[~free])
                outside.append(d[free])
            s = step(s, u).double()
            entered |= ~is_free(spec, s[:, :2].numpy())
    out = {"rollouts": len(s), "steps": steps, "entered_wall_fraction": float(entered.mean())}
    if spread is not None:
        ins, outs = torch.cat(inside), torch.cat(outside)
        out["spread_in_wall_mean"] = float(ins.mean()) if len(ins) else float("nan")
        out["spread_free_mean"] = float(outs.mean()) if len(outs) else float("nan")
    return out


def evaluate_dynamics(model, maze: str, observations: np.ndarray, actions: np.ndarray,
                      val_bounds: np.ndarray, rollout_steps: int = 64, windows: int = 2000,
                      probe_starts: int = 500, seed: int = 0) -> dict:
    """The three measurements above for ``model`` (a `DynamicsEnsemble`) and the point
    mass, on the held-out episodes ``val_bounds`` of the stream."""
    from vdiff.dynamics.data import episode_transitions

    model = model.double()

    def learned(s, a):
        return model.step(s, a)[0]

    def dynamics_only(s, a):
        return model.step(s, a, use_support=False)[0]

    def disagreement(s, a):
        return model.step(s, a)[1]

    val = episode_transitions(observations, actions, val_bounds)
    starts = _window_starts(val_bounds, rollout_steps + 1, windows, seed)
    rng = np.random.default_rng(seed + 1)
    probe = val.states[rng.choice(len(val.states), size=min(probe_starts, len(val.states)),
                                  replace=False)]
    pm = point_mass_step()
    result = {"maze": maze}
    named = [("learned", learned), ("learned_without_map", dynamics_only), ("point_mass", pm)]
    for name, fn in named[:1] + named[1 if model.has_support else 2:]:
        result[name] = {
            "one_step": one_step_errors(fn, val.states, val.actions, val.next_states),
            "open_loop": rollout_errors(fn, observations, actions, starts, rollout_steps),
            "wall_probe": wall_probe(fn, maze, probe, rollout_steps,
                                     spread=disagreement if name != "point_mass" else None),
        }
    model.float()
    return result
