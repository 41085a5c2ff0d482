"""Sample plans from a trained diffusion model, conditioned by inpainting states.

A plan is H rows `[action, state]` (Diffuser's layout, D = action_dim + obs_dim).
Diffuser's Maze2D planning condition is the current state on row 0 and the goal state
`[gx, gy, 0, 0]` (at rest on the goal) on row H - 1; `plan_conditioned` takes any rows,
so replanning anchored in absolute time (current state at row t) reuses it, and
`goal_rows` lets each candidate arrive on its own row (earlier than H - 1) and stay.

All N episodes and their k candidates are sampled in ONE batched reverse-diffusion call
(N * k trajectories), which is what makes evaluating 100 episodes affordable on a CPU.
"""

from collections.abc import Mapping, Sequence

import numpy as np
import torch

from vdiff.diffusion.conditioning import Conditioning


def _module_device(module, default: str = "cpu") -> torch.device:
    """Device of a module's first buffer or parameter (its sampling device)."""
    if isinstance(module, torch.nn.Module):
        for tensor in (*module.buffers(), *module.parameters()):
            return tensor.device
    return torch.device(default)


class Planner:
    """Plans for N episodes at once with `diffusion.sample(model, cond, shape, ...)`.

    diffusion: a `vdiff.diffusion.GaussianDiffusion` (or anything with its `sample`).
    model: the denoiser `model(x [B, H, D], t [B]) -> [B, H, D]` (the EMA weights).
    normalizer: per-dimension normalizer over full rows ([..., D], `dim == D`) or over
        states only (`dim == obs_dim`); its `normalize` / `unnormalize` act on tensors.
    horizon: H; checked against `model.check_horizon` when the model has one.
    sampling_steps: reverse steps (None = the diffusion's T); sampler: "ddpm" | "ddim".
    device: where model and diffusion live (None = the diffusion's device). The Planner
        never moves them: it is handed the training module's EMA copy during training.
    """

    def __init__(
        self,
        diffusion,
        model,
        normalizer,
        horizon: int,
        action_dim: int = 2,
        obs_dim: int = 4,
        sampling_steps: int | None = None,
        sampler: str = "ddpm",
        device: str | torch.device | None = None,
    ):
        if obs_dim < 4:
            raise ValueError(f"obs_dim must be >= 4 (x, y, vx, vy), got {obs_dim}")
        if hasattr(model, "check_horizon"):
            model.check_horizon(horizon)
        norm_dim = getattr(normalizer, "dim", action_dim + obs_dim)
        if norm_dim not in (action_dim + obs_dim, obs_dim):
            raise ValueError(
                f"normalizer dim {norm_dim} is neither D = action_dim + obs_dim = "
                f"{action_dim + obs_dim} nor obs_dim = {obs_dim}"
            )
        self.diffusion = diffusion
        self.model = model
        self.normalizer = normalizer
        self.horizon = int(horizon)
        self.action_dim = int(action_dim)
        self.obs_dim = int(obs_dim)
        self.transition_dim = self.action_dim + self.obs_dim
        self.sampling_steps = sampling_steps
        self.sampler = sampler
        self.device = torch.device(device) if device is not None else _module_device(diffusion)
        self._rows_normalizer = norm_dim == self.transition_dim

    # -- normalization: only the state dims of a row normalizer apply to states ---------
    def normalize_states(self, states) -> torch.Tensor:
        """[..., obs_dim] raw states -> normalized, float64 on the CPU."""
        s = torch.as_tensor(np.asarray(states, dtype=np.float64))
        if s.shape[-1] != self.obs_dim:
            raise ValueError(f"states must be [..., obs_dim={self.obs_dim}], got {tuple(s.shape)}")
        if not self._rows_normalizer:
            return self.normalizer.normalize(s)
        # Pad with a dummy action, normalize the full row, keep the state part: exact for
        # per-dimension normalizers, and it reads the state statistics, not the actions'.
        rows = torch.zeros(*s.shape[:-1], self.transition_dim, dtype=s.dtype)
        rows[..., self.action_dim :] = s
        return self.normalizer.normalize(rows)[..., self.action_dim :]

    def unnormalize_plans(self, x: torch.Tensor) -> torch.Tensor:
        """[..., H, D] normalized rows -> raw rows (float64 on the CPU)."""
        x = x.detach().to("cpu", torch.float64)
        if self._rows_normalizer:
            return self.normalizer.unnormalize(x)
        actions, states = x[..., : self.action_dim], x[..., self.action_dim :]
        return torch.cat((actions, self.normalizer.unnormalize(states)), dim=-1)

    def normalize_plans(self, plans) -> torch.Tensor:
        """[..., H, D] raw rows -> normalized (float64 on the CPU); for warm starts."""
        x = torch.as_tensor(np.asarray(plans, dtype=np.float64))
        if self._rows_normalizer:
            return self.normalizer.normalize(x)
        actions, states = x[..., : self.action_dim], x[..., self.action_dim :]
        return torch.cat((actions, self.normalizer.normalize(states)), dim=-1)

    # -- planning ------------------------------------------------------------------------
    def goal_state(self, goal_xy) -> np.ndarray:
        """[N, 2] goal positions -> [N, obs_dim] goal states at rest `[gx, gy, 0, 0]`."""
        goal_xy = np.asarray(goal_xy, dtype=np.float64)
        if goal_xy.ndim != 2 or goal_xy.shape[-1] != 2:
            raise ValueError(f"goal_xy must be [N, 2], got {goal_xy.shape}")
        state = np.zeros((len(goal_xy), self.obs_dim))
        state[:, :2] = goal_xy
        return state

    def plan(
        self, start, goal_xy, k: int = 1, generator: torch.Generator | None = None
    ) -> np.ndarray:
        """Diffuser's plan: start [N, obs_dim] on row 0, goal [N, 2] at rest on row H - 1.

        Returns plans [N, k, H, D] unnormalized, numpy float64: rows `[action, state]`,
        `plans[n, j, 0, action_dim:]` equal to start[n] and `plans[n, j, -1, action_dim:]`
        to `[gx, gy, 0, 0]` (to float32 round-off).
        """
        start = np.asarray(start, dtype=np.float64)
        if start.ndim != 2:
            raise ValueError(f"start must be [N, obs_dim], got {start.shape}")
        start = start[:, : self.obs_dim]
        states = {0: start, self.horizon - 1: self.goal_state(goal_xy)}
        return self.plan_conditioned(states, k=k, generator=generator)

    def plan_conditioned(
        self,
        states: Mapping[int, np.ndarray],
        k: int = 1,
        generator: torch.Generator | None = None,
        x_init=None,
        t_start: int | None = None,
        goal_rows: Sequence[int] | None = None,
    ) -> np.ndarray:
        """Plans with the state part of any rows fixed: {row: states [N, obs_dim]}.

        Negative rows count from the end. x_init (optional, raw [N, k, H, D] plans) with
        t_start warm-starts the sampler from previous plans re-noised to step t_start.
        goal_rows (optional, k rows): candidate j's goal, the states given for row H - 1,
        is conditioned on row goal_rows[j] instead, and every row after it is that state
        with zero action: the plan arrives there and stays.
        Returns [N, k, H, D] unnormalized numpy float64. One batched `sample` call of
        N * k trajectories, candidate j of episode n at flat index n * k + j.
        """
        if not states:
            raise ValueError("plan_conditioned needs at least one {row: states} entry")
        if k < 1:
            raise ValueError(f"k must be >= 1, got {k}")
        normed = {int(row): self.normalize_states(s) for row, s in states.items()}
        sizes = {tuple(s.shape) for s in normed.values()}
        if len(sizes) != 1 or len(next(iter(sizes))) != 2:
            raise ValueError(f"every row's states must be the same [N, obs_dim], got {sizes}")
        n = next(iter(normed.values())).shape[0]
        # the sampler draws x in its schedule's dtype; condition values follow it
        betas = getattr(self.diffusion, "betas", None)
        dtype = betas.dtype if isinstance(betas, torch.Tensor) else torch.float32
        values = {row: s.to(self.device, dtype) for row, s in normed.items()}
        cond = Conditioning.from_states(values, self.horizon, self.action_dim, self.obs_dim)
        if k > 1:
            cond = cond.repeat_interleave(k)
        rows = self._goal_rows(goal_rows, k, normed)
        if rows is not None:
            cond = self._move_goal(cond, n, k, rows)
        shape = (n * k, self.horizon, self.transition_dim)

        init = None
        if x_init is not None:
            init = self.normalize_plans(x_init).reshape(shape).to(self.device, dtype)
        with torch.inference_mode():
            x = self.diffusion.sample(
                self.model,
                cond,
                shape,
                steps=self.sampling_steps,
                sampler=self.sampler,
                generator=generator,
                x_init=init,
                t_start=t_start,
            )  # [N * k, H, D] normalized
        plans = self.unnormalize_plans(x).reshape(n, k, self.horizon, self.transition_dim).numpy()
        if rows is not None:  # arrived: the goal at rest, no action
            for j in np.flatnonzero(rows < self.horizon - 1):
                g = rows[j]
                plans[:, j, g + 1:, self.action_dim:] = plans[:, j, g:g + 1, self.action_dim:]
                plans[:, j, g + 1:, :self.action_dim] = 0.0
        return plans

    def _goal_rows(self, goal_rows, k: int, normed: Mapping[int, torch.Tensor]):
        """goal_rows as a [k] int array, or None when every candidate keeps row H - 1."""
        if goal_rows is None:
            return None
        rows = np.asarray(goal_rows, dtype=np.int64).reshape(-1)
        last = self.horizon - 1
        if rows.shape != (k,):
            raise ValueError(f"goal_rows must give one row per candidate (k={k}), got {rows.shape}")
        if last not in normed and -1 not in normed:
            raise ValueError("goal_rows moves the goal of row H - 1, and no states were given for it")
        # rows that fix a whole state; a waypoint (a position alone, NaN elsewhere) past a
        # candidate's goal row is dropped for that candidate (_move_goal)
        others = [r % self.horizon for r, s in normed.items()
                  if r % self.horizon != last and not bool(torch.isnan(s).any())]
        low = max(others, default=-1) + 1
        if ((rows < low) | (rows > last)).any():
            raise ValueError(f"goal_rows must lie in [{low}, {last}] (after every other "
                             f"conditioned row), got {rows.tolist()}")
        return None if (rows == last).all() else rows

    def _move_goal(self, cond: Conditioning, n: int, k: int, rows: np.ndarray) -> Conditioning:
        """cond [N * k, H, D] with candidate j's row H - 1 condition moved to rows[j]."""
        a, last = self.action_dim, self.horizon - 1
        mask = cond.mask.clone().view(n, k, self.horizon, -1)
        values = cond.values.clone().view(n, k, self.horizon, -1)
        for j in np.flatnonzero(rows != last):
            g = int(rows[j])
            mask[:, j, g:] = False  # waypoints it arrives before
            values[:, j, g, a:] = values[:, j, last, a:]
            mask[:, j, g, a:] = True
        return Conditioning(mask.view_as(cond.mask), values.view_as(cond.values))
