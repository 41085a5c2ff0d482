"""Typed configuration of a learned dynamics model (``vdiff dynamics train``).

A run is the merge of this schema, ``conf/dynamics/ensemble.yaml`` (defaults and a
``budgets`` table), the chosen budget's entry and ``key=value`` overrides (``maze=medium``,
``train.max_steps=2000``). As everywhere in vdiff, a misspelt key or an out-of-range value
stops the command with one :class:`ConfigError` line naming the key.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from vdiff.config.choices import MazeName, Segmentation
from vdiff.config.loading import compose_layers, conf_dir, one_line, plain, to_validated
from vdiff.config.schema import ConfigError, _check, check_choices

CONFIG_FILE = "ensemble"


@dataclass
class DynamicsModelConfig:
    members: int = 5  # ensemble size E (>= 2 for a disagreement)
    hidden: list[int] = field(default_factory=lambda: [128, 128, 128])
    # the learned map: grid cells of this side holding >= support_min_count of the
    # dataset's positions are where the particle can be (0: no map, dynamics only)
    support_cell: float = 0.05
    support_min_count: int = 1


@dataclass
class DynamicsDataConfig:
    path: str | None = None  # None: the generated default for the maze (made if missing)
    generate_steps: int | None = None  # None: D4RL's 1M / 2M / 4M
    seed: int = 0  # seed of the generated dataset
    # Transitions (s_t, a_t, s_t+1) never straddle an episode end. "timeouts" also cuts at
    # every goal change: D4RL's own files repeat a stale observation there.
    segmentation: Segmentation = Segmentation.timeouts
    val_fraction: float = 0.02  # held-out episodes (validation loss and the rollout metrics)


@dataclass
class DynamicsTrainConfig:
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 0.0
    max_steps: int = 6000
    max_minutes: float | None = None  # wall-clock cap (Lightning's Timer)
    bootstrap: bool = True  # each member weighs each sample by Poisson(1) (online bootstrap)
    grad_clip: float | None = 1.0
    val_every: int = 2000
    val_batches: int = 16
    log_every: int = 100
    num_threads: int | None = 1
    progress: bool = True


@dataclass
class DynamicsEvalConfig:
    rollout_steps: int = 64  # open-loop multi-step error over windows of this many actions
    windows: int = 2000  # held-out windows for the rollout metrics (at most)
    probe_starts: int = 500  # held-out states driven at the walls (wall-probe metric)


@dataclass
class DynamicsConfig:
    maze: MazeName = MazeName.umaze
    budget: str = "cpu"
    seed: int = 0
    run_dir: str = "runs"
    data: DynamicsDataConfig = field(default_factory=DynamicsDataConfig)
    model: DynamicsModelConfig = field(default_factory=DynamicsModelConfig)
    train: DynamicsTrainConfig = field(default_factory=DynamicsTrainConfig)
    eval: DynamicsEvalConfig = field(default_factory=DynamicsEvalConfig)

    @property
    def run_name(self) -> str:
        return f"{self.maze}/dynamics-{self.budget}/seed{self.seed}"

    def validate(self) -> DynamicsConfig:
        check_choices(self)
        m, d, t, e = self.model, self.data, self.train, self.eval
        _check(m.members >= 1, "model.members", "must be >= 1", m.members)
        _check(len(m.hidden) >= 1 and all(h >= 1 for h in m.hidden), "model.hidden",
               "must be a non-empty list of positive sizes", m.hidden)
        _check(m.support_cell >= 0, "model.support_cell", "must be >= 0 (0: no map)",
               m.support_cell)
        _check(m.support_min_count >= 1, "model.support_min_count", "must be >= 1",
               m.support_min_count)
        _check(d.generate_steps is None or d.generate_steps >= 1000, "data.generate_steps",
               "must be >= 1000", d.generate_steps)
        _check(d.segmentation != "fixed_goal",
               "data.segmentation", "must be 'timeouts' or 'none'", d.segmentation)
        _check(0 < d.val_fraction < 1, "data.val_fraction", "must be in (0, 1)", d.val_fraction)
        for key in ("batch_size", "max_steps", "val_every", "val_batches", "log_every"):
            _check(getattr(t, key) >= 1, f"train.{key}", "must be >= 1", getattr(t, key))
        _check(t.lr > 0, "train.lr", "must be > 0", t.lr)
        _check(t.weight_decay >= 0, "train.weight_decay", "must be >= 0", t.weight_decay)
        _check(t.max_minutes is None or t.max_minutes > 0, "train.max_minutes",
               "must be > 0 or null", t.max_minutes)
        _check(t.grad_clip is None or t.grad_clip > 0, "train.grad_clip", "must be > 0 or null",
               t.grad_clip)
        _check(t.num_threads is None or t.num_threads >= 1, "train.num_threads", "must be >= 1",
               t.num_threads)
        for key in ("rollout_steps", "windows", "probe_starts"):
            _check(getattr(e, key) >= 1, f"eval.{key}", "must be >= 1", getattr(e, key))
        return self


def compose_dynamics(overrides: Iterable[str] = (), root: Path | None = None) -> DictConfig:
    """Merge schema, ``conf/dynamics/ensemble.yaml``, its budget entry and the overrides
    (``compose_layers``: the runs' composition, its ``budgets:`` table as the group)."""
    root = root or conf_dir()
    try:
        base = OmegaConf.load(root / "dynamics" / f"{CONFIG_FILE}.yaml")
        budgets = OmegaConf.to_container(base.pop("budgets", {}))
    except OmegaConfBaseException as err:
        raise ConfigError(one_line(err)) from None
    return compose_layers(DynamicsConfig, base, {"budget": budgets}, overrides,
                          record=("budget",), maze_key="maze")


def load_dynamics_config(overrides: Iterable[str] = (), root: Path | None = None) -> DynamicsConfig:
    """The validated config: ``load_dynamics_config(["maze=umaze", "budget=smoke"])``."""
    return to_validated(compose_dynamics(overrides, root), DynamicsConfig)


def dynamics_config_from_dict(data: dict[str, Any]) -> DynamicsConfig:
    """A config stored in a model file, back as a validated dataclass."""
    return to_validated(data, DynamicsConfig)


def dynamics_config_to_dict(cfg: DynamicsConfig) -> dict[str, Any]:
    return plain(cfg)
