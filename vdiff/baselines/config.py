"""Typed configuration of the Table I baselines (MPPI, CQL, IQL).

A baseline run is the merge of this schema, ``conf/baseline/<name>.yaml`` (its defaults
and a ``budgets`` table), the chosen budget's entry of that table and ``key=value``
overrides. Same rules as the planners' configs (``vdiff.config``): a misspelt key or an
out-of-range value stops the command with one :class:`ConfigError` line naming the key.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from vdiff.config.choices import BaselineName, MazeName, MPPICost, Segmentation, Task
from vdiff.config.identity import folder_config, result_config
from vdiff.config.loading import (
    compose_layers,
    conf_dir,
    group_options,
    one_line,
    plain,
    to_validated,
)
from vdiff.config.registry import BASELINE_NAMES, BASELINES
from vdiff.config.roles import EVALUATION, LABEL, MACHINE, setting
from vdiff.config.schema import MAZE_NAMES, ConfigError, check_choices


def _check(ok: bool, key: str, message: str, value: Any) -> None:
    if not ok:
        raise ConfigError(f"{key}: {message}, got {value!r}")


@dataclass
class MPPIParams:
    """Sampling MPC on the true simulator (Williams et al., 2017)."""

    samples: int = 32  # N action sequences per control step
    horizon: int = 256  # L steps each sequence is rolled out for
    noise_std: float = 1.0  # sigma of the Gaussian perturbation of the mean sequence
    temperature: float = 0.1  # lambda of the softmax weights exp(R / lambda)
    iterations: int = 1  # MPPI updates of the mean per control step
    # sparse: the task's reward, as the Diffuser paper's baseline; dense: a separate row
    cost: MPPICost = MPPICost.sparse
    # Weight of Williams et al.'s control term lambda * u^T Sigma^-1 eps (0: off).
    control_cost: float = 0.0
    # MuJoCo batch threads (0: all CPUs); results do not depend on it
    num_threads: int = setting(1, role=MACHINE)


@dataclass
class CQLParams:
    """d3rlpy's CQL reproduction settings for D4RL (Kumar et al., 2020)."""

    actor_lr: float = 1e-4
    critic_lr: float = 3e-4
    temp_lr: float = 1e-4
    alpha_lr: float = 0.0  # 0: fixed alpha (the non-Lagrangian CQL(H) of the D4RL runs)
    initial_alpha: float = 1.0
    initial_temperature: float = 1.0
    alpha_threshold: float = 10.0
    conservative_weight: float = 5.0
    n_action_samples: int = 10
    hidden: list[int] = field(default_factory=lambda: [256, 256, 256])
    n_critics: int = 2
    tau: float = 0.005


@dataclass
class IQLParams:
    """IQL's D4RL settings (Kostrikov et al., 2021; d3rlpy's reproduction)."""

    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    expectile: float = 0.7
    weight_temp: float = 3.0  # beta, the inverse temperature of advantage weighting
    max_weight: float = 100.0
    hidden: list[int] = field(default_factory=lambda: [256, 256])
    n_critics: int = 2
    tau: float = 0.005
    actor_cosine: bool = True  # cosine decay of the actor's learning rate over train.steps


@dataclass
class BaselineDataConfig:
    path: str | None = None  # None: the generated default for the maze (made if missing)
    generate_steps: int | None = None  # None: D4RL's 1M / 2M / 4M
    seed: int = 0
    # Where d3rlpy's episodes end. "none" (only physical discontinuities): our streams are
    # one continuous trajectory and the relabelled reward ignores the navigation goal, so
    # D4RL's goal-change timeouts are not episode ends; cutting there drops one transition
    # per goal (~1.3% on U-Maze) for nothing.
    segmentation: Segmentation = Segmentation.none
    reward_scale: float = 1.0  # r' = reward_scale * r + reward_shift (r: 1 within 0.5 of the goal)
    reward_shift: float = 0.0


@dataclass
class BaselineTrainConfig:
    steps: int = 100_000  # gradient steps
    batch_size: int = 256
    gamma: float = 0.99
    ckpt_every: int = 5_000
    log_every: int = setting(500, role=MACHINE)
    # wall-clock cap; the run stops at a checkpoint
    max_minutes: float | None = setting(None, resumable=True)
    # torch intra-op threads; None: torch's default
    num_threads: int | None = setting(None, role=MACHINE)
    device: str = setting("cpu", role=MACHINE)  # torch device for d3rlpy ("cuda:0" on a GPU)
    progress: bool = setting(True, role=MACHINE)


@dataclass
class BaselineEvalConfig:
    episodes: int = 100
    seed: int = 0  # seed of the episodes' starts and goals (the planners' evaluation seed)
    task: Task = Task.single
    num_envs: int | None = None  # episodes stepped together; None: all
    progress: bool = setting(True, role=MACHINE)


@dataclass
class BaselineConfig:
    """What every baseline's config holds; each baseline's schema (``SCHEMAS``) adds its own
    algorithm's section, so one baseline's defaults are no part of another's config or key.
    Roles as the planners' (vdiff.config.roles)."""

    name: BaselineName  # each schema's own
    maze: MazeName = MazeName.umaze
    budget: str = setting("cpu", role=LABEL)
    seed: int = 0  # training seed (CQL / IQL) or MPPI's sampling seed
    run_dir: str = setting("runs", role=MACHINE)
    data: BaselineDataConfig = field(default_factory=BaselineDataConfig)
    train: BaselineTrainConfig = field(default_factory=BaselineTrainConfig)
    eval: BaselineEvalConfig = setting(factory=BaselineEvalConfig, role=EVALUATION)

    @property
    def privileged(self) -> bool:
        """MPPI plans on the true simulator; CQL and IQL only see the dataset."""
        return BASELINES[self.name].privileged

    @property
    def tag(self) -> str:
        """The run's folder name: ``<name>-<budget>``."""
        return f"{self.name}-{self.budget}"

    @property
    def run_name(self) -> str:
        return f"{self.maze}/{self.tag}/seed{self.seed}"

    def validate(self) -> BaselineConfig:
        check_choices(self)
        _check(self.name in BASELINE_NAMES, "name", f"must be one of {BASELINE_NAMES}", self.name)
        _check(type(self) is SCHEMAS[self.name], "name",
               f"is not the name of a {type(self).__name__}", self.name)
        budgets = group_options("budget")  # a table runs every column at one budget of conf/budget/
        _check(self.budget in budgets, "budget", f"must be one of {budgets}", self.budget)
        _validate_eval(self)
        _validate_data(self.data)
        _validate_train(self.train)
        self._validate_params()
        return self

    def _validate_params(self) -> None:
        raise NotImplementedError


@dataclass
class MPPIConfig(BaselineConfig):
    name: BaselineName = BaselineName.mppi
    mppi: MPPIParams = field(default_factory=MPPIParams)

    @property
    def tag(self) -> str:
        """``mppi-dense-<budget>`` for the dense cost (a separate row)."""
        cost = f"-{self.mppi.cost}" if self.mppi.cost != MPPICost.sparse else ""
        return f"mppi{cost}-{self.budget}"

    def _validate_params(self) -> None:
        _validate_mppi(self.mppi)


@dataclass
class OfflineConfig(BaselineConfig):
    """An offline learner's (CQL, IQL): its section, named as it, holds ``hidden``,
    ``n_critics`` and ``tau``."""

    def _validate_params(self) -> None:
        params = getattr(self, self.name)
        _check(len(params.hidden) >= 1 and all(h >= 1 for h in params.hidden),
               f"{self.name}.hidden", "must be a non-empty list of positive sizes", params.hidden)
        _check(params.n_critics >= 1, f"{self.name}.n_critics", "must be >= 1", params.n_critics)
        _check(0 < params.tau <= 1, f"{self.name}.tau", "must be in (0, 1]", params.tau)
        # it learns the relabelled reward of the maze's fixed goal: not goal-conditioned, so
        # a random goal per episode would score a different task
        _check(self.eval.task == Task.single, "eval.task",
               f"{self.name} is trained for the maze's fixed goal: only 'single'", self.eval.task)


@dataclass
class CQLConfig(OfflineConfig):
    name: BaselineName = BaselineName.cql
    cql: CQLParams = field(default_factory=CQLParams)

    def _validate_params(self) -> None:
        super()._validate_params()
        _check(self.cql.n_action_samples >= 1, "cql.n_action_samples", "must be >= 1",
               self.cql.n_action_samples)


@dataclass
class IQLConfig(OfflineConfig):
    name: BaselineName = BaselineName.iql
    iql: IQLParams = field(default_factory=IQLParams)

    def _validate_params(self) -> None:
        super()._validate_params()
        _check(0 < self.iql.expectile < 1, "iql.expectile", "must be in (0, 1)", self.iql.expectile)


#: Each baseline's schema: the common settings and its own algorithm's section (named as the
#: baseline). One entry per name of the registry.
SCHEMAS: dict[str, type[BaselineConfig]] = {
    BaselineName.mppi: MPPIConfig, BaselineName.cql: CQLConfig, BaselineName.iql: IQLConfig}
assert tuple(SCHEMAS) == BASELINE_NAMES


def schema_of(name: str) -> type[BaselineConfig]:
    """The schema of the baseline ``name``; ConfigError (one line) for an unknown one."""
    _check(name in SCHEMAS, "name", f"must be one of {BASELINE_NAMES}", name)
    return SCHEMAS[name]


def own_sections(config: dict[str, Any]) -> dict[str, Any]:
    """A stored baseline config without the other baselines' sections (a shallow copy):
    checkpoints and results written while one schema held all three carry them."""
    others = set(SCHEMAS) - {config.get("name")}
    return {k: v for k, v in config.items() if k not in others}


def _validate_eval(cfg: BaselineConfig) -> None:
    e = cfg.eval
    _check(e.episodes >= 1, "eval.episodes", "must be >= 1", e.episodes)
    _check(e.num_envs is None or e.num_envs >= 1, "eval.num_envs", "must be >= 1 or null", e.num_envs)


def _validate_data(d: BaselineDataConfig) -> None:
    _check(d.generate_steps is None or d.generate_steps >= 1000, "data.generate_steps",
           "must be >= 1000", d.generate_steps)
    _check(d.segmentation != Segmentation.fixed_goal,
           "data.segmentation", "must be 'none' or 'timeouts'", d.segmentation)


def _validate_train(t: BaselineTrainConfig) -> None:
    for key in ("steps", "batch_size", "ckpt_every", "log_every"):
        _check(getattr(t, key) >= 1, f"train.{key}", "must be >= 1", getattr(t, key))
    _check(0 < t.gamma <= 1, "train.gamma", "must be in (0, 1]", t.gamma)
    _check(t.max_minutes is None or t.max_minutes > 0, "train.max_minutes", "must be > 0 or null",
           t.max_minutes)
    _check(t.num_threads is None or t.num_threads >= 1, "train.num_threads", "must be >= 1",
           t.num_threads)


def _validate_mppi(m: MPPIParams) -> None:
    for key in ("samples", "horizon", "iterations"):
        _check(getattr(m, key) >= 1, f"mppi.{key}", "must be >= 1", getattr(m, key))
    _check(m.num_threads >= 0, "mppi.num_threads", "must be >= 0 (0: all CPUs)", m.num_threads)
    _check(m.noise_std > 0, "mppi.noise_std", "must be > 0", m.noise_std)
    _check(m.temperature > 0, "mppi.temperature", "must be > 0", m.temperature)
    _check(m.control_cost >= 0, "mppi.control_cost", "must be >= 0", m.control_cost)


def compose_baseline(name: str, maze: str, overrides: Iterable[str] = (),
                     root: Path | None = None) -> DictConfig:
    """Merge schema, ``conf/baseline/<name>.yaml``, its budget entry and the overrides
    (``compose_layers``: the runs' composition, its ``budgets:`` table as the group)."""
    root = root or conf_dir()
    schema = schema_of(name)
    path = root / "baseline" / f"{name}.yaml"
    if not path.is_file():
        raise ConfigError(f"name: no config {path}")
    try:
        base = OmegaConf.load(path)
        budgets = OmegaConf.to_container(base.pop("budgets", {}))
    except OmegaConfBaseException as err:
        raise ConfigError(one_line(err)) from None
    given = "given on the command line (vdiff baseline NAME MAZE)"
    return compose_layers(schema, base, {"budget": budgets}, overrides,
                          record=("budget",), fixed={"name": name, "maze": maze},
                          refuse={"name": given, "maze": given}, maze_key="maze",
                          what=f" for {name}")


def load_baseline_config(name: str, maze: str, overrides: Iterable[str] = (),
                         root: Path | None = None) -> BaselineConfig:
    """The validated config of a baseline run, e.g. ``load_baseline_config("iql", "umaze",
    ["budget=smoke", "seed=1"])``. ``maze`` also accepts an env id (``maze2d-umaze-v1``)."""
    from vdiff.envs.maps import get_maze

    try:
        maze = get_maze(maze).name
    except (KeyError, ValueError):
        raise ConfigError(f"maze: must be one of {MAZE_NAMES}, got {maze!r}") from None
    return _to_baseline(compose_baseline(name, maze, overrides, root))


def _to_baseline(cfg: DictConfig) -> BaselineConfig:
    """The dataclass of a merged config, range-checked; ConfigError (one line) otherwise."""
    return to_validated(cfg, schema_of(cfg.name))


def config_from_dict(data: dict[str, Any]) -> BaselineConfig:
    """The config stored in a checkpoint or a result, back as its baseline's validated
    dataclass."""
    return to_validated(own_sections(data), schema_of(data.get("name", "")))


def comparable(config: dict[str, Any]) -> dict[str, Any]:
    """What a baseline's result depends on (``identity.result_config`` by its schema's
    roles), from its stored config."""
    return result_config(own_sections(config), schema_of(config.get("name", "")))


def baseline_config_to_dict(cfg: BaselineConfig) -> dict[str, Any]:
    """Plain containers (for JSON results, YAML and ``torch.load(weights_only=True)``)."""
    return plain(cfg)


def baseline_config_to_yaml(cfg: BaselineConfig) -> str:
    return OmegaConf.to_yaml(OmegaConf.structured(cfg))


def training_identity(cfg: BaselineConfig) -> dict[str, Any]:
    """What a trained checkpoint depends on (its ``folder_config``): a rerun may change the
    evaluation, the machine and the time cap, not this."""
    return folder_config(baseline_config_to_dict(cfg), type(cfg))
