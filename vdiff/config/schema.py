"""Typed configuration of a vdiff run.

The YAML files in ``conf/`` are data; these dataclasses are their schema. OmegaConf merges
the files and the command-line overrides into the schema (so a misspelt key or a value of
the wrong type fails at merge time), and :func:`RunConfig.validate` checks ranges. Both
failures surface as one :class:`ConfigError` line naming the key, before any work starts.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

from vdiff.config import roles

# ConfigError as every config module has imported it: from here
from vdiff.config.checks import ConfigError as ConfigError
from vdiff.config.checks import check as _check
from vdiff.config.checks import check_choices
from vdiff.config.choices import (
    Arrival,
    Combiner,
    Contact,
    LossType,
    LRSchedule,
    MazeName,
    Normalizer,
    Parameterization,
    Replanning,
    Sampler,
    Scorer,
    Segmentation,
    Task,
    TimestepWeighting,
    names,
)
from vdiff.config.planner import PlannerConfig
from vdiff.config.roles import EVALUATION, LABEL, MACHINE, setting

PARAMETERIZATIONS = names(Parameterization)
MAZE_NAMES = names(MazeName)
TIMESTEP_WEIGHTINGS = names(TimestepWeighting)
SEGMENTATIONS = names(Segmentation)
ARRIVALS = names(Arrival)
SCORERS = names(Scorer)
COMBINERS = names(Combiner)
REPLANNING = names(Replanning)
CONTACTS = names(Contact)
SAMPLERS = names(Sampler)
TASKS = names(Task)


def omit_neutral(plain: dict[str, Any], root: str = "") -> dict[str, Any]:
    """``plain`` (a config as plain dicts, rooted at the dotted path ``root`` of
    ``RunConfig``) without the settings that hold their declared ``neutral`` value."""
    cls: type = RunConfig
    for key in filter(None, root.split(".")):
        cls = roles.section_type({f.name: f for f in fields(cls)}[key])  # type: ignore[assignment]
    return roles.omit_neutral(plain, cls)


@dataclass
class MazeConfig:
    name: MazeName = MazeName.umaze
    horizon: int = 128
    task: Task = setting(Task.single, role=EVALUATION)


@dataclass
class VariantConfig:
    """A named recipe of the paper's table (diffuser: x0 with T 64/256/256; vd: v with T halved)."""

    name: str = "vd"
    # Diffusion steps T per maze; ``diffusion.n_timesteps`` interpolates the current maze's entry.
    n_timesteps: dict[str, int] = field(
        default_factory=lambda: {"umaze": 32, "medium": 128, "large": 128}
    )


@dataclass
class DiffusionConfig:
    parameterization: Parameterization = Parameterization.v
    n_timesteps: int = 32
    # posterior variance interpolation (the paper's / Diffuser's v_posterior); only sampling
    # reads it, unless the VLB weights do
    eta: float = setting(0.0, role=EVALUATION, model_if="diffusion.vlb_term")
    clip_denoised: bool = True
    loss_type: LossType = LossType.l2
    action_weight: float = 1.0
    discount: float = 1.0
    vlb_term: bool = False
    timestep_weighting: TimestepWeighting = TimestepWeighting.none


@dataclass
class ModelConfig:
    dim: int = 32
    dim_mults: list[int] = field(default_factory=lambda: [1, 4, 8])


@dataclass
class DataConfig:
    path: str | None = None  # None: the generated default for the maze (made if missing)
    generate_steps: int | None = None  # steps of the generated default; None: D4RL's 1M/2M/4M
    normalizer: Normalizer = Normalizer.limits
    # Where windows may not cross: "fixed_goal" is Diffuser's maze2d_set_terminals (cut when
    # the agent leaves the maze's evaluation goal); "timeouts": at every goal reached.
    segmentation: Segmentation = Segmentation.fixed_goal
    # "hold": trips that reach their goal also give windows padded with the arrival at rest,
    # so plans learn to arrive when the distance says and stay (needs segmentation=timeouts).
    arrival: Arrival = setting(Arrival.none, neutral="none")
    val_fraction: float = 0.02
    num_workers: int = setting(0, role=MACHINE)
    seed: int = 0  # seed of the generated dataset


@dataclass
class TrainConfig:
    batch_size: int = 32
    # Batches whose gradients add up to one optimizer step (Diffuser's maze2d config: 2).
    # Every *_steps / *_every count below counts optimizer steps.
    accumulate_grad_batches: int = setting(1, neutral=1)
    lr: float = 2e-4
    weight_decay: float = 0.0
    warmup_steps: int = 0
    # After warm-up: "constant" (Diffuser) or "cosine" decay to lr * min_lr_ratio at max_steps.
    lr_schedule: LRSchedule = LRSchedule.constant
    min_lr_ratio: float = 0.0
    max_steps: int = setting(10_000, resumable=True)
    # Wall-clock cap (Lightning's Timer; survives resume): a budget of "minutes on this
    # machine" stops here even if max_steps is not reached. None: no cap.
    max_minutes: float | None = setting(None, resumable=True)
    grad_clip: float | None = 1.0
    ema_decay: float = 0.995
    ema_every: int = 10
    ema_start: int = 2000
    ckpt_every: int = setting(1000, role=MACHINE)
    log_every: int = setting(50, role=MACHINE)
    val_every: int = setting(1000, resumable=True)
    val_batches: int = setting(8, role=MACHINE)
    accelerator: str = setting("auto", resumable=True)
    devices: Any = setting("auto", resumable=True)
    strategy: str = "auto"
    precision: str = "32-true"
    # Start from another model's planning weights (a release or a checkpoint; vdiff.lineage):
    # a model grown over several runs. The path is a label; the start's identity is its
    # sha256, filled in before training (a release replaced at the same path is another start).
    init_from: str | None = setting(None, role=LABEL, neutral=None)
    init_sha256: str | None = setting(None, neutral=None)
    # torch intra-op threads on CPU; None: torch's default
    num_threads: int | None = setting(None, role=MACHINE)
    progress: bool = setting(True, role=MACHINE)


@dataclass
class EvalConfig:
    enabled: bool = True  # evaluate during training (at every validation)
    episodes: int = 20  # episodes per evaluation during training
    final_episodes: int = 100  # episodes of the evaluation written at the end of training
    sampling_steps: int | None = None  # None: sample with all n_timesteps
    sampler: Sampler = Sampler.ddpm
    seed: int = 0
    figure: bool = setting(True, role=MACHINE)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    # presets of conf/planner/ also evaluated at every validation, each on `also_episodes`
    # episodes, with its own TensorBoard curves (eval/<preset>/...) and eval_history lines
    also: list[str] = setting(factory=list, role=MACHINE, neutral=[])
    also_episodes: int = setting(10, role=MACHINE, neutral=10)

    def cold_steps(self, n_timesteps: int) -> int | None:
        """The denoising steps of a cold plan: the planner's own where its preset set them
        (at most the model's T: a preset's count is a cost cap, also for a model of fewer
        steps), else ``sampling_steps``."""
        own = self.planner.sampling_steps
        return self.sampling_steps if own is None else min(own, n_timesteps)

    def validate(self, n_timesteps: int) -> EvalConfig:
        """Range checks; n_timesteps is the model's T (bounds sampling_steps)."""
        check_choices(self, "eval.")
        _check(self.episodes >= 1, "eval.episodes", "must be >= 1", self.episodes)
        _check(self.final_episodes >= 0, "eval.final_episodes", "must be >= 0",
               self.final_episodes)
        _check(self.sampling_steps is None or 1 <= self.sampling_steps <= n_timesteps,
               "eval.sampling_steps", f"must be in [1, diffusion.n_timesteps={n_timesteps}]",
               self.sampling_steps)
        _check(self.also_episodes >= 1, "eval.also_episodes", "must be >= 1", self.also_episodes)
        self.planner.validate()
        return self


@dataclass
class BudgetConfig:
    name: str = "cpu"


@dataclass
class RunConfig:
    # Each setting's role (what it changes, vdiff.config.roles) decides which cache keys it
    # enters: the model by default, the evaluation for eval, none for the machine's.
    maze: MazeConfig = field(default_factory=MazeConfig)
    variant: VariantConfig = setting(factory=VariantConfig, role=LABEL)
    # the name of the chosen param group (mirrors diffusion.parameterization)
    param: str = setting("v", role=LABEL)
    budget: BudgetConfig = setting(factory=BudgetConfig, role=LABEL)
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    data: DataConfig = field(default_factory=DataConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    eval: EvalConfig = setting(factory=EvalConfig, role=EVALUATION)
    seed: int = 0
    resume: bool = setting(False, role=MACHINE)
    run_dir: str = setting("runs", role=MACHINE)

    def validate(self) -> RunConfig:
        """Range checks that types alone cannot express; raises ConfigError naming the key."""
        check_choices(self)
        m, d, t, e = self.maze, self.diffusion, self.train, self.eval
        _check(m.horizon >= 2, "maze.horizon", "must be >= 2", m.horizon)
        down = 2 ** (len(self.model.dim_mults) - 1)
        _check(
            m.horizon % down == 0,
            "maze.horizon",
            f"must be divisible by {down} (the U-Net downsamples {len(self.model.dim_mults) - 1} times)",
            m.horizon,
        )
        _check(d.n_timesteps >= 2, "diffusion.n_timesteps", "must be >= 2", d.n_timesteps)
        _check(0.0 <= d.eta <= 1.0, "diffusion.eta", "must be in [0, 1]", d.eta)
        _check(d.action_weight >= 0, "diffusion.action_weight", "must be >= 0", d.action_weight)
        _check(0 < d.discount <= 1, "diffusion.discount", "must be in (0, 1]", d.discount)
        _check(self.model.dim >= 8 and self.model.dim % 8 == 0, "model.dim",
               "must be a positive multiple of 8 (GroupNorm uses 8 groups)", self.model.dim)
        _check(len(self.model.dim_mults) >= 1 and all(x >= 1 for x in self.model.dim_mults),
               "model.dim_mults", "must be a non-empty list of positive integers", self.model.dim_mults)
        _check(self.data.arrival == Arrival.none or self.data.segmentation == Segmentation.timeouts, "data.arrival",
               "'hold' pads trips, so it needs data.segmentation=timeouts", self.data.arrival)
        _check(0 < self.data.val_fraction < 1, "data.val_fraction", "must be in (0, 1)",
               self.data.val_fraction)
        _check(self.data.num_workers >= 0, "data.num_workers", "must be >= 0", self.data.num_workers)
        _check(self.data.generate_steps is None or self.data.generate_steps >= 1000,
               "data.generate_steps", "must be >= 1000", self.data.generate_steps)
        _check(t.batch_size >= 1, "train.batch_size", "must be >= 1", t.batch_size)
        _check(t.lr > 0, "train.lr", "must be > 0", t.lr)
        _check(t.weight_decay >= 0, "train.weight_decay", "must be >= 0", t.weight_decay)
        _check(t.warmup_steps >= 0, "train.warmup_steps", "must be >= 0", t.warmup_steps)
        _check(0.0 <= t.min_lr_ratio <= 1.0, "train.min_lr_ratio", "must be in [0, 1]",
               t.min_lr_ratio)
        _check(t.max_steps >= 1, "train.max_steps", "must be >= 1", t.max_steps)
        _check(t.max_minutes is None or t.max_minutes > 0, "train.max_minutes", "must be > 0 or null",
               t.max_minutes)
        _check(t.grad_clip is None or t.grad_clip > 0, "train.grad_clip", "must be > 0 or null",
               t.grad_clip)
        _check(0 <= t.ema_decay < 1, "train.ema_decay", "must be in [0, 1)", t.ema_decay)
        for key in ("accumulate_grad_batches", "ema_every", "ckpt_every", "log_every", "val_every",
                    "val_batches"):
            _check(getattr(t, key) >= 1, f"train.{key}", "must be >= 1", getattr(t, key))
        _check(t.ema_start >= 0, "train.ema_start", "must be >= 0", t.ema_start)
        _check(t.init_sha256 is None or t.init_from is not None, "train.init_sha256",
               "names a start model's content: give train.init_from too", t.init_sha256)
        _check(t.init_sha256 is None or (len(t.init_sha256) == 64 and all(
            c in "0123456789abcdef" for c in t.init_sha256)), "train.init_sha256",
            "must be a sha256 (64 lowercase hex digits)", t.init_sha256)
        _check(t.num_threads is None or t.num_threads >= 1, "train.num_threads", "must be >= 1",
               t.num_threads)
        e.validate(d.n_timesteps)
        return self

    @property
    def run_name(self) -> str:
        """The run's folder under ``run_dir``:
        ``<maze>/<variant>-<param>-T<T>-H<H>-<budget>-<identity>/seed<k>`` (``-eta<eta>`` after
        ``H<H>`` when the VLB term makes eta part of training), where
        ``identity`` is the first 8 hex digits of ``folder_hash``: two runs share a folder only
        when they train the same model, up to how long (``maze.horizon=128`` on Medium is not
        the H = 256 run, and ``resume=true`` cannot continue the other one)."""
        from vdiff.config.identity import folder_hash  # identity reads this module's types

        d = self.diffusion
        eta = f"-eta{d.eta:g}" if d.vlb_term else ""  # otherwise eta only changes sampling
        tag = (f"{self.variant.name}-{d.parameterization}-T{d.n_timesteps}-H{self.maze.horizon}"
               f"{eta}-{self.budget.name}-{folder_hash(self)[:8]}")
        return f"{self.maze.name}/{tag}/seed{self.seed}"
