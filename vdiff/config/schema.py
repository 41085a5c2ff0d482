"""Typed configuration of a vdiff run.

The YAML files in ``conf/`` are data; these dataclasses are their schema. OmegaConf merges
the files and the command-line overrides into the schema (so a misspelt key or a value of
the wrong type fails at merge time), and :func:`RunConfig.validate` checks ranges. Both
failures surface as one :class:`ConfigError` line naming the key, before any work starts.
"""

from __future__ import annotations

import enum
import functools
import typing
from dataclasses import dataclass, field, fields, is_dataclass
from typing import Any

from vdiff.config import roles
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
    Rollout,
    RolloutFrom,
    Sampler,
    Scorer,
    ScoreScale,
    Segmentation,
    Subgoal,
    Task,
    Terminal,
    TieBreak,
    TimestepWeighting,
    Waypoint,
    names,
)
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
ROLLOUT_SCORERS = ("model", "sim")  # the scorers that roll candidates out and return a return
SAMPLERS = names(Sampler)
TASKS = names(Task)


class ConfigError(ValueError):
    """A configuration problem, reported as one line that names the offending key."""


def _check(ok: bool, key: str, message: str, value: Any) -> None:
    if not ok:
        raise ConfigError(f"{key}: {message}, got {value!r}")


@functools.cache
def choice_fields(cls: type) -> dict[str, type[enum.StrEnum]]:
    """The fields of a schema dataclass that take a choice, with its enum
    (vdiff.config.choices)."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in fields(cls)
            if isinstance(hints[f.name], type) and issubclass(hints[f.name], enum.StrEnum)}


def check_choices(obj: Any, prefix: str = "") -> None:
    """Every choice of ``obj`` and of its sections is one of its enum's names: OmegaConf
    checks the composed configs, this a dataclass built in Python (``PlannerConfig(combine=
    ...)``). A section with a ``validate`` of its own checks its choices there."""
    kinds = choice_fields(type(obj))
    for f in fields(obj):
        value = getattr(obj, f.name)
        if f.name in kinds:
            allowed = names(kinds[f.name])
            _check(value in allowed, f"{prefix}{f.name}", f"must be one of {allowed}", value)
        elif is_dataclass(value) and not hasattr(value, "validate"):
            check_choices(value, f"{prefix}{f.name}.")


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
class PlannerConfig:
    """How evaluation plans (``eval.planner``); ``conf/planner/*.yaml`` are named presets.

    The defaults are Diffuser's open loop: one plan (k = 1) per episode, never replanned.
    """

    # Each field's help and choices describe its eval.planner.* word (vdiff eval / plan / train).
    name: str = setting("open_loop", role=LABEL, help="the preset's label, recorded with the results")
    k: int = setting(1, help="candidate plans per decision (MPPI); 1 = plain Diffuser")
    scorer: Scorer = setting(
        Scorer.plan,
        help="plan: from the plan itself (knows dynamics+map); model: tracked on the point "
             "mass's equations and the wall map (dynamics+map); sim: tracked in the true "
             "simulator (simulator, privileged); learned: tracked on dynamics learned from the "
             "dataset alone (none; needs dynamics)")
    combine: Combiner = setting(Combiner.select,
                           help="mean: the paper's weighted mean; select: best; sample: by weight")
    temperature: float = setting(1.0, help="softmax(score / temperature), in the units of score")
    score: ScoreScale = setting(ScoreScale.steps, neutral="steps",
                         help="model / sim scorers: the return in reward steps, or D4RL's "
                              "normalized score of it, (R - ref_min) / (ref_max - ref_min), "
                              "the seed paper's scale")
    rollout: Rollout = setting(Rollout.episode, neutral="episode",
                           help="model / sim / learned rollouts: to the episode's end, or H - 1 "
                                "steps (the seed's)")
    rollout_from: RolloutFrom = setting(RolloutFrom.current, neutral="current",
                                help="model / sim rollouts track from the row holding the "
                                     "current state, or from row 0 of every plan, also when "
                                     "re-sampled at t > 0 (the seed's code; a defect)")
    replan: Replanning = setting(Replanning.none,
                          help="none | anchored (the paper's code) | receding")
    replan_every: int | None = setting(
        None, help="steps between plans (default: horizon // num_segments)")
    num_segments: int = setting(4, help="the paper's segments of the horizon")
    sampling_steps: int | None = setting(
        None, neutral=None,
        help="the planner's own denoising steps of a cold plan, at most T (a warm replan takes "
             "warm_start x them), where a preset chose them for its cost; None: "
             "eval.sampling_steps")
    warm_start: float = setting(
        0.0, help="replans re-noise the previous plan to this fraction of T (0: from noise)")
    keep_previous: bool = setting(
        False, help="a replan scores the plan being followed beside the new ones")
    cold_stall: float = setting(
        0.0, neutral=0.0,
        help="with warm_start: a replan samples from noise instead where the particle covered "
             "less than this fraction of the distance its plan covered since the last plan "
             "(pinned on a wall, the plan it follows and its re-noised copies have failed); 0: "
             "never")
    arrival_fractions: list[float] | None = setting(
        None, neutral=None,
        help="candidates that arrive early: with the current state on row r, candidate j "
             "puts the goal on row r + round(f (H - 1 - r)), f = arrival_fractions[j % len], "
             "and stays there (default: all on row H - 1, Diffuser)")
    dynamics: str | None = setting(
        None, neutral=None, help="the learned scorer's model file (vdiff dynamics train)")
    uncertainty_weight: float = setting(
        0.0, neutral=0.0, help="learned scorer: reward steps taken off per unit of the "
                               "ensemble's disagreement, summed over the rollout")
    tie_break: TieBreak = setting(
        TieBreak.none, neutral="none",
        help="learned scorer: closest ranks candidates that earn the same return by how near "
             "their rollout comes to the goal (+ 0.5 exp(-d_min), under one reward step); "
             "geodesic measures d along the shortest path on the learned map")
    terminal: Terminal = setting(
        Terminal.none, neutral="none",
        help="learned scorer with rollout=horizon: geodesic adds the return the learned map "
             "promises after the rollout (the steps left less the shortest path on the map "
             "to the goal at the dataset's speed)")
    subgoal: Subgoal = setting(
        Subgoal.none, neutral="none",
        help="geodesic: when the goal is farther along the learned map's shortest path than "
             "subgoal_reach plans' travel, plans are conditioned on the point that far along "
             "that path instead (needs dynamics); the scorer still scores the goal")
    subgoal_reach: float = setting(
        1.0, neutral=1.0, help="subgoal=geodesic, waypoint=sight: how far along the path, as a "
                               "fraction of the distance the dataset's RMS speed covers in "
                               "the plan's rows")
    waypoint: Waypoint = setting(
        Waypoint.none, neutral="none",
        help="sight: where the plan's goal (or subgoal) is out of straight sight on the "
             "learned map, the farthest point of the shortest path to it that is in sight is "
             "conditioned, its position alone, on the row the dataset's RMS speed reaches it "
             "(needs dynamics): the model, conditioned on a goal across a wall, plans through it")
    contact: Contact = setting(
        Contact.axis, neutral="axis",
        help="learned scorer: a step leaving the learned map is cancelled axis by axis (axis) "
             "or slides along the map's blurred edge (smooth), as along a wall")
    contact_sigma: float = setting(
        1.5, neutral=1.5, help="learned scorer, smooth contact: the blur of the map's grid, "
                               "in grid cells")
    contact_level: float = setting(
        0.5, neutral=0.5, help="learned scorer, smooth contact: the blurred grid's level that "
                               "is the learned wall (0.5: a straight edge of the visited grid; "
                               "lower: wider, toward the free space the dataset rarely visits)")
    contact_levels: list[float] | None = setting(
        None, neutral=None,
        help="learned scorer, smooth contact: every candidate rolled out against the learned "
             "wall at each of these levels and its scores averaged (the wall's place is "
             "uncertain: the expert keeps off the true walls); default: contact_level alone")
    fill_holes: float = setting(
        0.0, neutral=0.0,
        help="learned scorer, smooth contact: unvisited regions of the map enclosed by visited "
             "ones and smaller than this area (square maze units) count as free (an open "
             "room's centre the expert steers round); 0: none")

    def validate(self) -> PlannerConfig:
        check_choices(self, "eval.planner.")
        _check(self.k >= 1, "eval.planner.k", "must be >= 1", self.k)
        _check(self.scorer != Scorer.learned or bool(self.dynamics), "eval.planner.dynamics",
               "the learned scorer needs a model file (vdiff dynamics train writes one)",
               self.dynamics)
        _check(self.uncertainty_weight >= 0, "eval.planner.uncertainty_weight", "must be >= 0",
               self.uncertainty_weight)
        _check(self.tie_break == TieBreak.none or self.scorer == Scorer.learned, "eval.planner.tie_break",
               "applies to the learned scorer only", self.tie_break)
        _check(self.terminal == Terminal.none or (self.scorer == Scorer.learned and self.rollout == Rollout.horizon),
               "eval.planner.terminal", "needs scorer=learned and rollout=horizon (a rollout "
               "that ends before the episode)", self.terminal)
        _check(self.subgoal == Subgoal.none or bool(self.dynamics), "eval.planner.subgoal",
               "needs a learned map: eval.planner.dynamics=PATH", self.subgoal)
        _check(self.subgoal_reach > 0, "eval.planner.subgoal_reach", "must be > 0",
               self.subgoal_reach)
        _check(self.subgoal_reach == 1.0 or self.subgoal != Subgoal.none or self.waypoint != Waypoint.none,
               "eval.planner.subgoal_reach", "applies to subgoal=geodesic or waypoint=sight only",
               self.subgoal_reach)
        _check(self.waypoint == Waypoint.none or bool(self.dynamics), "eval.planner.waypoint",
               "needs a learned map: eval.planner.dynamics=PATH", self.waypoint)
        _check(self.contact == Contact.axis or self.scorer == Scorer.learned, "eval.planner.contact",
               "applies to the learned scorer only", self.contact)
        _check(self.contact_sigma > 0, "eval.planner.contact_sigma", "must be > 0",
               self.contact_sigma)
        _check(0 < self.contact_level < 1, "eval.planner.contact_level", "must be in (0, 1)",
               self.contact_level)
        _check(self.contact_level == 0.5 or self.contact == Contact.smooth, "eval.planner.contact_level",
               "applies to contact=smooth only", self.contact_level)
        levels = self.contact_levels
        _check(levels is None or (len(levels) >= 1 and all(0 < v < 1 for v in levels)),
               "eval.planner.contact_levels", "must be a non-empty list of levels in (0, 1)",
               levels)
        _check(levels is None or self.contact == Contact.smooth, "eval.planner.contact_levels",
               "applies to contact=smooth only", levels)
        # the rollouts take contact_levels, paths along the map contact_level: one of the two
        _check(levels is None or self.contact_level == 0.5, "eval.planner.contact_levels",
               "replaces contact_level for the rollouts; leave contact_level at 0.5", levels)
        _check(self.fill_holes >= 0, "eval.planner.fill_holes", "must be >= 0", self.fill_holes)
        _check(self.fill_holes == 0 or self.contact == Contact.smooth, "eval.planner.fill_holes",
               "applies to contact=smooth only", self.fill_holes)
        _check(self.temperature >= 0, "eval.planner.temperature", "must be >= 0 (0: argmax)",
               self.temperature)
        for key, value, neutral, scorers in (
                ("score", self.score, "steps", ROLLOUT_SCORERS),
                ("rollout", self.rollout, "episode", (*ROLLOUT_SCORERS, "learned")),
                ("rollout_from", self.rollout_from, "current", ROLLOUT_SCORERS)):
            # the plan scorer neither rolls out nor returns a return
            _check(value == neutral or self.scorer in scorers, f"eval.planner.{key}",
                   f"applies to the scorers {scorers}, not {self.scorer!r}", value)
        _check(self.replan_every is None or self.replan_every >= 1, "eval.planner.replan_every",
               "must be >= 1 or null", self.replan_every)
        _check(self.num_segments >= 1, "eval.planner.num_segments", "must be >= 1",
               self.num_segments)
        _check(0 <= self.warm_start <= 1, "eval.planner.warm_start", "must be in [0, 1]",
               self.warm_start)
        _check(0 <= self.cold_stall < 1, "eval.planner.cold_stall", "must be in [0, 1)",
               self.cold_stall)
        _check(self.cold_stall == 0 or self.warm_start > 0, "eval.planner.cold_stall",
               "needs eval.planner.warm_start > 0 (replans are cold already)", self.cold_stall)
        if self.arrival_fractions is not None:
            fractions = self.arrival_fractions
            _check(isinstance(fractions, list | tuple) and len(fractions) > 0
                   and all(isinstance(f, int | float) and not isinstance(f, bool) and 0 < f <= 1
                           for f in fractions),
                   "eval.planner.arrival_fractions", "must be a non-empty list of fractions in "
                   "(0, 1], or null", fractions)
            # a weighted mean of plans that arrive on different rows neither arrives nor holds
            _check(self.combine != Combiner.mean, "eval.planner.combine",
                   "mean averages plans that arrive on different rows: use select or sample "
                   "with eval.planner.arrival_fractions", self.combine)
        return self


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
        _check(self.planner.sampling_steps is None or self.planner.sampling_steps >= 1,
               "eval.planner.sampling_steps", "must be >= 1", self.planner.sampling_steps)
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
