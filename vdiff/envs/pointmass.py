"""The point mass of PointMaze (gymnasium-robotics' point.xml) as equations: what one MuJoCo
step can do. Knowing these is knowing the simulator's dynamics (a planner that uses them
declares ``dynamics+map``)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class PointMassLimits:
    """PointMaze's point mass (point.xml): what one MuJoCo step can do.

    MuJoCo's Euler integrator treats joint damping implicitly and updates the position
    with the new velocity, so, per axis, with v_c = clip(v, +-max_velocity):
        v' = v_c (1 - c) + u g,   x' = x + dt v',   |u| <= 1,
    where c = dt d / (m + dt d) and g = dt gear / (m + dt d). The defaults are point.xml's
    values (a sphere of radius 0.1 and density 1000); `from_model` reads a MuJoCo model.
    """

    dt: float = 0.01
    mass: float = 4.0 / 3.0 * math.pi * 0.1**3 * 1000.0
    damping: float = 1.0
    gear: float = 100.0
    max_velocity: float = 5.0  # vdiff.envs.maze2d.MAX_VELOCITY, applied before each step

    @classmethod
    def from_model(cls, model: Any, max_velocity: float = 5.0) -> PointMassLimits:
        """From a MuJoCo `MjModel` of PointMaze (the particle's first slide joint)."""
        body = int(model.jnt_bodyid[0])
        return cls(dt=float(model.opt.timestep), mass=float(model.body_mass[body]),
                   damping=float(model.dof_damping[0]), gear=float(model.actuator_gear[0, 0]),
                   max_velocity=max_velocity)

    @property
    def decay(self) -> float:
        return self.dt * self.damping / (self.mass + self.dt * self.damping)

    @property
    def gain(self) -> float:
        return self.dt * self.gear / (self.mass + self.dt * self.damping)

    def residuals(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per step of states [..., H, >= 4]: (position residual |x' - x - dt v'| [..., H-1],
        the action |u| that the velocity change needs [..., H-1]); max over the two axes."""
        x, v = states[..., :-1, :2], states[..., :-1, 2:4]
        x1, v1 = states[..., 1:, :2], states[..., 1:, 2:4]
        pos = np.abs(x1 - x - self.dt * v1).max(axis=-1)
        v_c = np.clip(v, -self.max_velocity, self.max_velocity)
        action = (np.abs(v1 - v_c * (1 - self.decay)) / self.gain).max(axis=-1)
        return pos, action
