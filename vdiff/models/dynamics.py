"""An ensemble of MLPs predicting the next state of a point in a maze: s' = f(s, a).

Each member predicts a residual over a constant-velocity prior,

    s' = prior(s) + r,   prior([x, v]) = [x + tau v, v],

where ``tau`` (the position's step per unit of velocity) is fitted to the data by least
squares, so the network only learns what the prior misses: the action's effect, damping,
and the contacts the data shows. Inputs ``[s, a]`` and residuals are normalized with
statistics kept as buffers, so a saved state dict is the whole model. The members' layers
are batched (weights ``[E, in, out]``), so E members cost one ``baddbmm`` per layer.

Walls: on a noisy expert's data the particle touches a wall in < 0.1% of transitions, so
a regression on (s, a) learns free-space motion and next to nothing of contacts; inside a
wall, where no data is, the members extrapolate straight through it. What the data does
show is where the particle can be: ``fit_support`` keeps a grid of the positions the
dataset visits, and ``step`` cancels a move, per axis, that would leave it (the velocity
on that axis zeroed): a map of the maze learned from the dataset alone.

That axis-by-axis contact is the `model` scorer's with a straight wall; on the grid's ragged
edge it catches: a particle pushed diagonally into a step of the edge can move on neither
axis and stays there, where against a real wall it would slide. ``contact="smooth"`` makes
the edge the 0.5 level set of the grid blurred by a Gaussian (``contact_sigma`` cells):
a move that ends outside is pulled back along the blurred field's gradient and loses only
its outward velocity, so the particle slides along the learned walls as along real ones.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

#: How a step that would leave the learned map is resolved (``DynamicsEnsemble.step``), and
#: the smooth contact's blur in grid cells (chosen on the first decisions of U-Maze, Medium
#: and Large: docs/usage.md).
CONTACTS = ("axis", "smooth")
CONTACT_SIGMA = 1.5
CONTACT_LEVEL = 0.5  # the blurred grid's level that is the learned wall (a straight edge's)
# cells just outside the learned wall that still take a distance along the map: a rollout
# pressed on the wall ends a hair outside the level set (slide_in_support's tolerance)
EDGE_CELLS = 3


class EnsembleLinear(nn.Module):
    """E independent affine maps applied to ``[E, B, in]`` at once."""

    def __init__(self, members: int, d_in: int, d_out: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.empty(members, d_in, d_out))
        self.bias = nn.Parameter(torch.zeros(members, 1, d_out))
        # nn.Linear's default init, per member
        bound = 1.0 / math.sqrt(d_in)
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: Tensor) -> Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


class DynamicsEnsemble(nn.Module):
    """E MLPs ``[s, a] -> r`` (normalized residuals over the constant-velocity prior).

    state_dim: S (x, y, vx, vy first: positions are ``[:S // 2]``, velocities the rest).
    ``fit_normalization(states, actions, next_states)`` sets the buffers from training data
    before training; ``step`` and ``members`` then work in raw units.
    """

    def __init__(self, state_dim: int = 4, action_dim: int = 2, members: int = 5,
                 hidden: tuple[int, ...] = (128, 128, 128),
                 support_shape: tuple[int, int] = (0, 0)) -> None:
        super().__init__()
        if state_dim % 2:
            raise ValueError(f"state_dim must be even (positions then velocities), got {state_dim}")
        self.state_dim, self.action_dim, self.members = state_dim, action_dim, members
        self.hidden = tuple(int(h) for h in hidden)
        sizes = [state_dim + action_dim, *hidden, state_dim]
        layers: list[nn.Module] = []
        for i, (d_in, d_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
            layers.append(EnsembleLinear(members, d_in, d_out))
            if i < len(sizes) - 2:
                layers.append(nn.SiLU())
        self.net = nn.Sequential(*layers)
        d_in = state_dim + action_dim
        self.register_buffer("in_mean", torch.zeros(d_in))
        self.register_buffer("in_std", torch.ones(d_in))
        self.register_buffer("out_mean", torch.zeros(state_dim))
        self.register_buffer("out_std", torch.ones(state_dim))
        self.register_buffer("tau", torch.zeros(()))
        # visited-position grid: support[i, j] covers support_lo + cell * [i, i+1) x [j, j+1)
        self.register_buffer("support", torch.zeros(support_shape, dtype=torch.bool))
        self.register_buffer("support_lo", torch.zeros(2))
        self.register_buffer("support_cell", torch.ones(()))

    # ---------------------------------------------------------------- statistics
    def prior(self, state: Tensor) -> Tensor:
        half = self.state_dim // 2
        pos, vel = state[..., :half], state[..., half:]
        return torch.cat([pos + self.tau.to(state.dtype) * vel, vel], dim=-1)

    @torch.no_grad()
    def fit_normalization(self, states: Tensor, actions: Tensor, next_states: Tensor) -> None:
        """tau by least squares of the position step on the velocity, then the mean and
        standard deviation of the inputs and of the residuals over the prior."""
        half = self.state_dim // 2
        s, s1 = states.double(), next_states.double()
        vel, step = s[:, half:], s1[:, :half] - s[:, :half]
        self.tau.copy_((vel * step).sum() / (vel * vel).sum().clamp_min(1e-12))
        inputs = torch.cat([s, actions.double()], dim=-1)
        resid = s1 - self.prior(s)
        self.in_mean.copy_(inputs.mean(0))
        self.in_std.copy_(inputs.std(0).clamp_min(1e-6))
        self.out_mean.copy_(resid.mean(0))
        self.out_std.copy_(resid.std(0).clamp_min(1e-8))

    @torch.no_grad()
    def fit_support(self, xy: Tensor, cell: float, min_count: int = 1) -> None:
        """The grid cells (side ``cell``) holding at least ``min_count`` of positions
        ``xy [M, 2]``, over their bounding box plus one cell."""
        for cache in ("_fields", "_geodesic"):  # the blurred fields and paths of the old grid
            self.__dict__.pop(cache, None)
        xy = xy.double()
        lo = xy.min(0).values - cell
        shape = ((xy.max(0).values + cell - lo) / cell).ceil().long()
        idx = ((xy - lo) / cell).floor().long()
        counts = torch.zeros(int(shape[0]) * int(shape[1]), dtype=torch.long)
        counts.index_add_(0, idx[:, 0] * int(shape[1]) + idx[:, 1], torch.ones(len(idx), dtype=torch.long))
        self.support = (counts >= min_count).reshape(int(shape[0]), int(shape[1]))
        self.support_lo.copy_(lo)
        self.support_cell.fill_(cell)

    @property
    def has_support(self) -> bool:
        return self.support.numel() > 0

    def in_support(self, xy: Tensor) -> Tensor:
        """``[..., 2]`` positions -> ``[...]`` bool: in a visited cell (all True unfitted)."""
        if not self.has_support:
            return torch.ones(xy.shape[:-1], dtype=torch.bool, device=xy.device)
        idx = ((xy - self.support_lo.to(xy.dtype)) / self.support_cell.to(xy.dtype)).floor().long()
        gx, gy = self.support.shape
        inside = (idx[..., 0] >= 0) & (idx[..., 0] < gx) & (idx[..., 1] >= 0) & (idx[..., 1] < gy)
        ix, iy = idx[..., 0].clamp(0, gx - 1), idx[..., 1].clamp(0, gy - 1)
        return inside & self.support[ix, iy]

    def stay_in_support(self, state: Tensor, nxt: Tensor) -> Tensor:
        """``nxt`` with each axis' move cancelled (its velocity zeroed) where it would
        leave the support: an inelastic contact with the learned map's edge."""
        if not self.has_support or self.state_dim != 4:
            return nxt
        pos, vel = state[..., :2].clone(), nxt[..., 2:4].clone()
        for axis in (0, 1):
            moved = pos.clone()
            moved[..., axis] = nxt[..., axis]
            hit = ~self.in_support(moved)
            pos = torch.where(hit[..., None], pos, moved)
            vel[..., axis] = torch.where(hit, torch.zeros_like(vel[..., axis]), vel[..., axis])
        return torch.cat([pos, vel], dim=-1)

    def enclosed_regions(self) -> tuple[Tensor, Tensor]:
        """(``[gx, gy]`` a label per cell: 0 for visited cells and for the unvisited region the
        grid's border reaches, else the id of the unvisited region it lies in, 8-connected as
        walls touching at a corner block the way; ``[L]`` each label's area in square position
        units, 0 for label 0)."""
        free = ~self.support
        gx, gy = free.shape
        ids = torch.arange(1, gx * gy + 1, dtype=torch.float64, device=free.device).reshape(gx, gy)
        label = torch.where(free, ids, 0.0)
        for _ in range(gx * gy):  # each pass spreads a region's largest id by one cell
            spread = F.max_pool2d(label[None, None], 3, stride=1, padding=1)[0, 0]
            spread = torch.where(free, spread, 0.0)
            if torch.equal(spread, label):
                break
            label = spread
        label = label.long()
        border = torch.cat([label[0], label[-1], label[:, 0], label[:, -1]]).unique()
        label = torch.where(torch.isin(label, border), 0, label)
        area = torch.bincount(label.flatten(), minlength=gx * gy + 1).double() * float(self.support_cell) ** 2
        area[0] = 0.0
        return label, area

    def filled_support(self, holes: float = 0.0) -> Tensor:
        """The visited grid with its holes filled: every enclosed unvisited region
        (``enclosed_regions``) whose area is under ``holes`` (square position units).
        An expert that steers by waypoints circles round the centre of an open room and
        never visits it, though nothing blocks it; a real wall standing free in the maze is
        an enclosed region too, but a larger one (the threshold tells them apart)."""
        if holes <= 0 or not self.has_support:
            return self.support
        label, area = self.enclosed_regions()
        small = area < holes
        small[0] = False  # visited cells and the border's region
        return self.support | small[label]

    def support_field(self, sigma: float, dtype: torch.dtype = torch.float64, holes: float = 0.0
                      ) -> tuple[Tensor, Tensor]:
        """(``[gx, gy]`` the visited grid (its holes under ``holes`` filled,
        ``filled_support``) blurred by a Gaussian of ``sigma`` cells, values in [0, 1] and 0.5
        on a straight edge; the grid padded by the blur's reach, ``lo [2]`` its corner);
        computed once per (sigma, dtype, device, holes)."""
        key = (float(sigma), dtype, self.support.device, float(holes))
        cache = self.__dict__.setdefault("_fields", {})
        if key not in cache:
            half = int(math.ceil(3 * sigma))
            x = torch.arange(-half, half + 1, dtype=torch.float64, device=self.support.device)
            g = torch.exp(-0.5 * (x / sigma) ** 2)
            g = g / g.sum()
            grid = F.pad(self.filled_support(holes).double()[None, None], (half, half, half, half))
            blurred = F.conv2d(F.conv2d(grid, g.view(1, 1, -1, 1), padding=(half, 0)),
                               g.view(1, 1, 1, -1), padding=(0, half))
            lo = self.support_lo.double() - half * self.support_cell.double()
            cache[key] = (blurred[0, 0].to(dtype), lo.to(dtype))
        return cache[key]

    def field_at(self, field: tuple[Tensor, Tensor], xy: Tensor) -> tuple[Tensor, Tensor]:
        """Bilinear value ``[B]`` and gradient ``[B, 2]`` (per unit of position) of a
        ``support_field`` at positions ``xy [B, 2]``; cell centres are the grid points."""
        field, lo = field
        cell = self.support_cell.to(xy.dtype)
        u = (xy - lo.to(xy.dtype)) / cell - 0.5
        gx, gy = field.shape
        i = u.floor().long()
        ix, iy = i[:, 0].clamp(0, gx - 2), i[:, 1].clamp(0, gy - 2)
        fx = (u[:, 0] - ix).clamp(0, 1)
        fy = (u[:, 1] - iy).clamp(0, 1)
        f00, f10 = field[ix, iy], field[ix + 1, iy]
        f01, f11 = field[ix, iy + 1], field[ix + 1, iy + 1]
        value = f00 * (1 - fx) * (1 - fy) + f10 * fx * (1 - fy) + f01 * (1 - fx) * fy + f11 * fx * fy
        grad = torch.stack([(f10 - f00) * (1 - fy) + (f11 - f01) * fy,
                            (f01 - f00) * (1 - fx) + (f11 - f10) * fx], dim=-1) / cell
        inside = ((u >= 0) & (u <= torch.tensor([gx - 1, gy - 1], device=u.device))).all(-1)
        # beyond the padded grid no data was seen: value 0, no gradient
        return torch.where(inside, value, 0.0), torch.where(inside[:, None], grad, 0.0)

    def geodesic_field(self, goal: Tensor, sigma: float, level: float = CONTACT_LEVEL,
                       holes: float = 0.0) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """(``[gx, gy]`` the shortest path length, in position units, from each cell of the
        ``support_field`` grid to the cell holding ``goal [2]``, moving through the cells at or
        above ``level`` by the 8 neighbours, and into the ``EDGE_CELLS`` cells just outside
        them (inf where none leads); ``lo [2]``; the farthest
        reached distance and the goal cell's centre, for ``geodesic_at``), computed
        once per (goal cell, sigma, level, holes): distances on the learned map alone."""
        field, lo = self.support_field(sigma, holes=holes)
        cell = float(self.support_cell)
        target = ((goal.double().cpu() - lo.cpu()) / cell).floor().long()
        gx, gy = field.shape
        target = (int(target[0].clamp(0, gx - 1)), int(target[1].clamp(0, gy - 1)))
        key = (target, float(sigma), float(level), float(holes))
        cache = self.__dict__.setdefault("_geodesic", {})
        if key not in cache:
            free = field.cpu() >= level
            dist = torch.full(field.shape, math.inf, dtype=torch.float64)
            dist[target] = 0.0
            moves = [(dx, dy, cell * math.hypot(dx, dy)) for dx in (-1, 0, 1) for dy in (-1, 0, 1)
                     if dx or dy]
            for _ in range(gx * gy):  # a path visits each cell at most once
                padded = F.pad(dist[None, None], (1, 1, 1, 1), value=math.inf)[0, 0]
                best = dist
                for dx, dy, cost in moves:
                    best = torch.minimum(best, padded[1 + dx:1 + dx + gx, 1 + dy:1 + dy + gy] + cost)
                best = torch.where(free, best, dist)
                if torch.equal(best, dist):
                    break
                dist = best
            # the band just outside the wall: through the nearest cell of the map (the map's
            # own distances stay as they are: nothing passes through the band)
            for _ in range(EDGE_CELLS):
                padded = F.pad(dist[None, None], (1, 1, 1, 1), value=math.inf)[0, 0]
                best = dist
                for dx, dy, cost in moves:
                    best = torch.minimum(best, padded[1 + dx:1 + dx + gx, 1 + dy:1 + dy + gy] + cost)
                dist = torch.where(free, dist, best)
            reached = torch.isfinite(dist)
            worst = dist[reached].max() if bool(reached.any()) else torch.zeros((), dtype=dist.dtype)
            centre = lo.cpu() + (torch.tensor(target, dtype=torch.float64) + 0.5) * cell
            # what geodesic_at needs for an unreached cell, found once here, not per lookup
            cache[key] = (dist, lo.cpu(), worst, centre)
        return cache[key]

    def geodesic_at(self, geodesic: tuple[Tensor, Tensor], xy: Tensor) -> Tensor:
        """``[B]`` a ``geodesic_field``'s distance at positions ``xy [B, 2]`` (their cells';
        a cell no path reaches: the farthest reached distance plus the straight distance)."""
        dist, lo, worst, goal = geodesic
        cell = float(self.support_cell)
        idx = ((xy.double().cpu() - lo) / cell).floor().long()
        gx, gy = dist.shape
        value = dist[idx[:, 0].clamp(0, gx - 1), idx[:, 1].clamp(0, gy - 1)]
        straight = (xy.double().cpu() - goal).norm(dim=-1)
        return torch.where(torch.isfinite(value), value, worst + straight).to(xy.dtype)

    def geodesic_waypoint(self, geodesic: tuple[Tensor, Tensor, Tensor, Tensor], xy: Tensor,
                          reach: Tensor | float) -> Tensor:
        """``[B, 2]`` the point ``reach`` (position units, ``[B]`` or one value) along the
        shortest path of a ``geodesic_field`` from each of ``xy [B, 2]`` toward its goal: the
        centre of the first cell, walking down the field by the 8 neighbours, whose distance
        left is at most the start's less ``reach``; the goal cell's centre when the goal is
        within ``reach``, and ``xy`` itself where no path leads from its cell."""
        dist, lo, _, goal = geodesic
        cell = float(self.support_cell)
        gx, gy = dist.shape
        pos = ((xy.double().cpu() - lo) / cell).floor().long()
        ix, iy = pos[:, 0].clamp(0, gx - 1), pos[:, 1].clamp(0, gy - 1)
        start = dist[ix, iy]
        left = (start - torch.as_tensor(reach, dtype=torch.float64)).clamp_min(0)
        padded = F.pad(dist[None, None], (1, 1, 1, 1), value=math.inf)[0, 0]
        steps = torch.tensor([(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if dx or dy])
        walking = torch.isfinite(start) & (start > left)
        for _ in range(gx * gy):  # each step lowers the distance: a walk visits a cell once
            if not bool(walking.any()):
                break
            nx, ny = ix[:, None] + steps[:, 0], iy[:, None] + steps[:, 1]  # [B, 8]
            near = padded[nx + 1, ny + 1]
            best = near.argmin(-1)
            ix = torch.where(walking, nx.gather(1, best[:, None])[:, 0], ix)
            iy = torch.where(walking, ny.gather(1, best[:, None])[:, 0], iy)
            walking &= dist[ix, iy] > left
        centre = lo + (torch.stack([ix, iy], dim=-1).double() + 0.5) * cell
        centre = torch.where((left <= 0)[:, None], goal, centre)
        return torch.where(torch.isfinite(start)[:, None], centre, xy.double().cpu()).to(xy.dtype)

    @property
    def speed(self) -> float:
        """The dataset's root-mean-square distance moved per step, ``tau`` times the RMS of
        its velocities (from the input statistics: known once the model is fitted)."""
        half = self.state_dim // 2
        mean, std = self.in_mean[half:self.state_dim], self.in_std[half:self.state_dim]
        return float(self.tau.abs() * (mean * mean + std * std).sum().sqrt())

    def slide_in_support(self, state: Tensor, nxt: Tensor, sigma: float,
                         level: float | Tensor = CONTACT_LEVEL, iterations: int = 4,
                         holes: float = 0.0) -> Tensor:
        """``nxt`` kept inside the blurred map's ``level`` set: a position that ends outside
        is moved back along the field's gradient (Newton steps of at most one cell), and the
        velocity loses its outward normal part (an inelastic, frictionless contact). A move
        still outside after that is cancelled with the velocity zeroed. A particle already
        outside the map (where the data never went) moves freely until it enters it.
        ``level`` may be one per row (``[B]``: each rollout against its own wall); ``holes``
        fills the map's small enclosed holes (``filled_support``)."""
        if not self.has_support or self.state_dim != 4:
            return nxt
        field = self.support_field(sigma, nxt.dtype, holes)
        pos, vel = nxt[..., :2], nxt[..., 2:4]
        cell = float(self.support_cell)
        # a particle where the data never went (field ~0: no edge to hold it) moves freely
        was_in = self.field_at(field, state[..., :2])[0] > 1e-3
        touched = torch.zeros(pos.shape[0], dtype=torch.bool, device=pos.device)
        for _ in range(iterations):
            value, grad = self.field_at(field, pos)
            out = (value < level) & was_in
            if not bool(out.any()):
                break
            touched |= out
            step = ((level - value) / (grad * grad).sum(-1).clamp_min(1e-12))[:, None] * grad
            pos = torch.where(out[:, None], pos + step.clamp(-cell, cell), pos)
        value, grad = self.field_at(field, pos)
        normal = grad / grad.norm(dim=-1, keepdim=True).clamp_min(1e-12)
        v_n = (vel * normal).sum(-1, keepdim=True)
        vel = torch.where(touched[:, None] & (v_n < 0), vel - v_n * normal, vel)
        stuck = (value < level - 1e-3) & was_in
        pos = torch.where(stuck[:, None], state[..., :2], pos)
        vel = torch.where(stuck[:, None], torch.zeros_like(vel), vel)
        return torch.cat([pos, vel], dim=-1)

    # ------------------------------------------------------------------ forward
    def forward(self, state: Tensor, action: Tensor) -> Tensor:
        """Normalized residuals ``[E, B, S]`` of every member for ``state [B, S]``,
        ``action [B, A]`` (or ``[E, B, .]``: one batch per member, for bootstrapping)."""
        x = torch.cat([state, action], dim=-1)
        x = (x - self.in_mean.to(x.dtype)) / self.in_std.to(x.dtype)
        if x.ndim == 2:
            x = x.expand(self.members, *x.shape)
        return self.net(x)

    def residual_target(self, state: Tensor, next_state: Tensor) -> Tensor:
        """The normalized residual a member should predict for the observed next state."""
        resid = next_state - self.prior(state)
        return (resid - self.out_mean.to(resid.dtype)) / self.out_std.to(resid.dtype)

    def members_next(self, state: Tensor, action: Tensor) -> Tensor:
        """``[E, B, S]`` every member's next state in raw units."""
        z = self(state, action)
        return self.prior(state) + z * self.out_std.to(z.dtype) + self.out_mean.to(z.dtype)

    def step(self, state: Tensor, action: Tensor, use_support: bool = True,
             contact: str = "axis", contact_sigma: float = CONTACT_SIGMA,
             contact_level: float | Tensor = CONTACT_LEVEL, holes: float = 0.0
             ) -> tuple[Tensor, Tensor]:
        """(the members' mean next state ``[B, S]``, kept in the support when fitted and
        ``use_support`` by the ``contact`` model, ``axis`` (``stay_in_support``) or ``smooth``
        (``slide_in_support``); their disagreement ``[B]``: the standard deviation over
        members of the normalized residual, averaged over S)."""
        if contact not in CONTACTS:
            raise ValueError(f"contact must be one of {CONTACTS}, got {contact!r}")
        z = self(state, action)  # [E, B, S]
        mean_z = z.mean(0)
        nxt = self.prior(state) + mean_z * self.out_std.to(z.dtype) + self.out_mean.to(z.dtype)
        if use_support and contact == "axis":
            nxt = self.stay_in_support(state, nxt)
        elif use_support:
            nxt = self.slide_in_support(state, nxt, contact_sigma, contact_level, holes=holes)
        spread = z.std(0, correction=0).mean(-1) if self.members > 1 else z.new_zeros(z.shape[1])
        return nxt, spread
