"""How evaluation plans (``eval.planner``), in parts that each check themselves: the
candidates (``k``, ``combine``, ``temperature``), how they are scored (``scorer``: its
``kind`` and that kind's own settings), when plans are made again (``replan``) and where
a plan is told to go (``goals``). ``conf/planner/*.yaml`` are named presets.

A setting that applies to some kinds only declares them (``setting(applies=...)``): given
under another kind it is refused in one line naming it (OmegaConf's structured configs
have no union of sections, so a part holds every kind's settings and the declaration
says which are whose). The defaults are Diffuser's open loop: one plan (k = 1) per
episode, never replanned.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from vdiff.config.checks import ConfigError, check, check_applies, check_choices
from vdiff.config.choices import (
    Combiner,
    Contact,
    Replanning,
    Rollout,
    RolloutFrom,
    Scorer,
    ScoreScale,
    Subgoal,
    Terminal,
    TieBreak,
    Waypoint,
)
from vdiff.config.roles import LABEL, setting

ROLLOUT_SCORERS = (Scorer.model.value, Scorer.sim.value)  # roll candidates out, return a return
_LEARNED = {"kind": (Scorer.learned.value,)}
_SMOOTH = {"kind": (Scorer.learned.value,), "contact": (Contact.smooth.value,)}
_REPLANS = {"kind": (Replanning.anchored.value, Replanning.receding.value)}


@dataclass
class ScorerConfig:
    """``eval.planner.scorer``: what candidates are scored on, and that scorer's settings."""

    # Each field's help and choices describe its eval.planner.scorer.* word.
    kind: Scorer = setting(
        Scorer.plan,
        help="plan: from the plan itself (knows dynamics+map); model: tracked on the point "
             "mass's equations and the wall map (dynamics+map); sim: tracked in the true "
             "simulator (simulator, privileged); learned: tracked on dynamics learned from the "
             "dataset alone (none; needs dynamics)")
    score: ScoreScale = setting(
        ScoreScale.steps, neutral="steps", applies={"kind": ROLLOUT_SCORERS},
        help="model / sim: the return in reward steps, or D4RL's normalized score of it, "
             "(R - ref_min) / (ref_max - ref_min), the seed paper's scale")
    rollout: Rollout = setting(
        Rollout.episode, neutral="episode",
        applies={"kind": (*ROLLOUT_SCORERS, Scorer.learned.value)},
        help="model / sim / learned: rollouts to the episode's end, or H - 1 steps (the seed's)")
    rollout_from: RolloutFrom = setting(
        RolloutFrom.current, neutral="current", applies={"kind": ROLLOUT_SCORERS},
        help="model / sim: rollouts track from the row holding the current state, or from row "
             "0 of every plan, also when re-sampled at t > 0 (the seed's code; a defect)")
    dynamics: str | None = setting(
        None, neutral=None, applies=_LEARNED,
        help="learned: the model file (vdiff dynamics train); its map is also the one goals' "
             "subgoals and waypoints walk")
    uncertainty_weight: float = setting(
        0.0, neutral=0.0, applies=_LEARNED,
        help="learned: reward steps taken off per unit of the ensemble's disagreement, summed "
             "over the rollout")
    tie_break: TieBreak = setting(
        TieBreak.none, neutral="none", applies=_LEARNED,
        help="learned: closest ranks candidates that earn the same return by how near their "
             "rollout comes to the goal (+ 0.5 exp(-d_min), under one reward step); geodesic "
             "measures d along the shortest path on the learned map")
    terminal: Terminal = setting(
        Terminal.none, neutral="none",
        applies={"kind": (Scorer.learned.value,), "rollout": (Rollout.horizon.value,)},
        help="learned with rollout=horizon (a rollout that ends before the episode): geodesic "
             "adds the return the learned map promises after the rollout (the steps left less "
             "the shortest path on the map to the goal at the dataset's speed)")
    contact: Contact = setting(
        Contact.axis, neutral="axis", applies=_LEARNED,
        help="learned: a step leaving the learned map is cancelled axis by axis (axis) or "
             "slides along the map's blurred edge (smooth), as along a wall")
    contact_sigma: float = setting(
        1.5, neutral=1.5, applies=_LEARNED,
        help="learned: the blur of the map's grid, in grid cells")
    contact_level: float = setting(
        0.5, neutral=0.5, applies=_SMOOTH,
        help="learned, smooth contact: the blurred grid's level that is the learned wall (0.5: "
             "a straight edge of the visited grid; lower: wider, toward the free space the "
             "dataset rarely visits)")
    contact_levels: list[float] | None = setting(
        None, neutral=None, applies=_SMOOTH,
        help="learned, smooth contact: every candidate rolled out against the learned wall at "
             "each of these levels and its scores averaged (the wall's place is uncertain: "
             "the expert keeps off the true walls); default: contact_level alone")
    fill_holes: float = setting(
        0.0, neutral=0.0, applies=_SMOOTH,
        help="learned, smooth contact: unvisited regions of the map enclosed by visited ones "
             "and smaller than this area (square maze units) count as free (an open room's "
             "centre the expert steers round); 0: none")

    def validate(self, prefix: str = "eval.planner.scorer.") -> ScorerConfig:
        check_choices(self, prefix)
        check_applies(self, prefix)
        check(self.kind != Scorer.learned or bool(self.dynamics), f"{prefix}dynamics",
              "the learned scorer needs a model file (vdiff dynamics train writes one)",
              self.dynamics)
        check(self.uncertainty_weight >= 0, f"{prefix}uncertainty_weight", "must be >= 0",
              self.uncertainty_weight)
        check(self.contact_sigma > 0, f"{prefix}contact_sigma", "must be > 0", self.contact_sigma)
        check(0 < self.contact_level < 1, f"{prefix}contact_level", "must be in (0, 1)",
              self.contact_level)
        levels = self.contact_levels
        check(levels is None or (len(levels) >= 1 and all(0 < v < 1 for v in levels)),
              f"{prefix}contact_levels", "must be a non-empty list of levels in (0, 1)", levels)
        # the rollouts take contact_levels, paths along the map contact_level: one of the two
        check(levels is None or self.contact_level == 0.5, f"{prefix}contact_levels",
              "replaces contact_level for the rollouts; leave contact_level at 0.5", levels)
        check(self.fill_holes >= 0, f"{prefix}fill_holes", "must be >= 0", self.fill_holes)
        return self


@dataclass
class ReplanConfig:
    """``eval.planner.replan``: when a plan is made again, and from what."""

    kind: Replanning = setting(Replanning.none,
                               help="none | anchored (the paper's code) | receding")
    every: int | None = setting(
        None, applies=_REPLANS, help="steps between plans (default: horizon // num_segments)")
    num_segments: int = setting(4, applies=_REPLANS, help="the paper's segments of the horizon")
    warm_start: float = setting(
        0.0, applies=_REPLANS,
        help="replans re-noise the previous plan to this fraction of T (0: from noise)")
    keep_previous: bool = setting(
        False, applies=_REPLANS, help="a replan scores the plan being followed beside the new ones")
    cold_stall: float = setting(
        0.0, neutral=0.0, applies=_REPLANS,
        help="with warm_start: a replan samples from noise instead where the particle covered "
             "less than this fraction of the distance its plan covered since the last plan "
             "(pinned on a wall, the plan it follows and its re-noised copies have failed); 0: "
             "never")

    def validate(self, prefix: str = "eval.planner.replan.") -> ReplanConfig:
        check_choices(self, prefix)
        check_applies(self, prefix)
        check(self.every is None or self.every >= 1, f"{prefix}every", "must be >= 1 or null",
              self.every)
        check(self.num_segments >= 1, f"{prefix}num_segments", "must be >= 1", self.num_segments)
        check(0 <= self.warm_start <= 1, f"{prefix}warm_start", "must be in [0, 1]",
              self.warm_start)
        check(0 <= self.cold_stall < 1, f"{prefix}cold_stall", "must be in [0, 1)",
              self.cold_stall)
        check(self.cold_stall == 0 or self.warm_start > 0, f"{prefix}cold_stall",
              f"needs {prefix}warm_start > 0 (replans are cold already)", self.cold_stall)
        return self


@dataclass
class GoalsConfig:
    """``eval.planner.goals``: where and on which row a plan is conditioned to arrive."""

    subgoal: Subgoal = setting(
        Subgoal.none, neutral="none",
        help="geodesic: when the goal is farther along the learned map's shortest path than "
             "reach plans' travel, plans are conditioned on the point that far along that path "
             "instead (needs scorer.kind=learned, whose map it walks); the scorer still "
             "scores the goal")
    reach: float = setting(
        1.0, neutral=1.0, help="subgoal=geodesic, waypoint=sight: how far along the path, as a "
                               "fraction of the distance the dataset's RMS speed covers in "
                               "the plan's rows")
    waypoint: Waypoint = setting(
        Waypoint.none, neutral="none",
        help="sight: where the plan's goal (or subgoal) is out of straight sight on the "
             "learned map, the farthest point of the shortest path to it that is in sight is "
             "conditioned, its position alone, on the row the dataset's RMS speed reaches it "
             "(needs scorer.kind=learned): the model, conditioned on a goal across a wall, "
             "plans through it")
    arrival_fractions: list[float] | None = setting(
        None, neutral=None,
        help="candidates that arrive early: with the current state on row r, candidate j "
             "puts the goal on row r + round(f (H - 1 - r)), f = arrival_fractions[j % len], "
             "and stays there (default: all on row H - 1, Diffuser)")

    @property
    def on_map(self) -> bool:
        """Whether plans are conditioned on points of the learned map (subgoals, waypoints)."""
        return self.subgoal != Subgoal.none or self.waypoint != Waypoint.none

    def validate(self, prefix: str = "eval.planner.goals.") -> GoalsConfig:
        check_choices(self, prefix)
        check(self.reach > 0, f"{prefix}reach", "must be > 0", self.reach)
        check(self.reach == 1.0 or self.on_map, f"{prefix}reach",
              "applies to subgoal=geodesic or waypoint=sight only", self.reach)
        fractions = self.arrival_fractions
        check(fractions is None or (
            isinstance(fractions, list | tuple) and len(fractions) > 0
            and all(isinstance(f, int | float) and not isinstance(f, bool) and 0 < f <= 1
                    for f in fractions)),
            f"{prefix}arrival_fractions", "must be a non-empty list of fractions in (0, 1], "
            "or null", fractions)
        return self


@dataclass
class PlannerConfig:
    """``eval.planner``: K candidates combined into the plan followed, and its parts."""

    # Each field's help and choices describe its eval.planner.* word (vdiff eval / plan / train).
    name: str = setting("open_loop", role=LABEL, help="the preset's label, recorded with the results")
    k: int = setting(1, help="candidate plans per decision (MPPI); 1 = plain Diffuser")
    combine: Combiner = setting(Combiner.select,
                                help="mean: the paper's weighted mean; select: best; sample: by weight")
    temperature: float = setting(1.0, help="softmax(score / temperature), in the units of score")
    sampling_steps: int | None = setting(
        None, neutral=None,
        help="the planner's own denoising steps of a cold plan, at most T (a warm replan takes "
             "replan.warm_start x them), where a preset chose them for its cost; None: "
             "eval.sampling_steps")
    scorer: ScorerConfig = field(default_factory=ScorerConfig)
    replan: ReplanConfig = field(default_factory=ReplanConfig)
    goals: GoalsConfig = field(default_factory=GoalsConfig)

    def validate(self) -> PlannerConfig:
        check_choices(self, "eval.planner.")
        check(self.k >= 1, "eval.planner.k", "must be >= 1", self.k)
        check(self.sampling_steps is None or self.sampling_steps >= 1,
              "eval.planner.sampling_steps", "must be >= 1", self.sampling_steps)
        check(self.temperature >= 0, "eval.planner.temperature", "must be >= 0 (0: argmax)",
              self.temperature)
        self.scorer.validate()
        self.replan.validate()
        self.goals.validate()
        # the parts' settings that read another part
        which = "subgoal" if self.goals.subgoal != Subgoal.none else "waypoint"
        check(not self.goals.on_map or self.scorer.kind == Scorer.learned,
              f"eval.planner.goals.{which}", "walks the learned scorer's map: needs "
              "eval.planner.scorer.kind=learned", getattr(self.goals, which))
        # a weighted mean of plans that arrive on different rows neither arrives nor holds
        check(self.goals.arrival_fractions is None or self.combine != Combiner.mean,
              "eval.planner.combine", "mean averages plans that arrive on different rows: use "
              "select or sample with eval.planner.goals.arrival_fractions", self.combine)
        return self


#: Where each setting of the flat planner (key version 2) is now: ``parts`` moves stored
#: ones, and an old key on the command line is refused with its new one.
MOVED: dict[str, str] = {
    "scorer": "scorer.kind", "score": "scorer.score", "rollout": "scorer.rollout",
    "rollout_from": "scorer.rollout_from", "dynamics": "scorer.dynamics",
    "dynamics_sha256": "scorer.dynamics_sha256",  # a record's key of the dynamics file
    "uncertainty_weight": "scorer.uncertainty_weight", "tie_break": "scorer.tie_break",
    "terminal": "scorer.terminal", "contact": "scorer.contact",
    "contact_sigma": "scorer.contact_sigma", "contact_level": "scorer.contact_level",
    "contact_levels": "scorer.contact_levels", "fill_holes": "scorer.fill_holes",
    "replan": "replan.kind", "replan_every": "replan.every",
    "num_segments": "replan.num_segments", "warm_start": "replan.warm_start",
    "keep_previous": "replan.keep_previous", "cold_stall": "replan.cold_stall",
    "subgoal": "goals.subgoal", "subgoal_reach": "goals.reach", "waypoint": "goals.waypoint",
    "arrival_fractions": "goals.arrival_fractions"}
_STAYED = ("name", "k", "combine", "temperature", "sampling_steps")
PARTS = ("scorer", "replan", "goals")


def is_flat(planner: dict[str, Any]) -> bool:
    """Whether a stored planner's settings are the flat ones of key version 2."""
    return any(isinstance(planner.get(part), str) for part in PARTS) \
        or any(key in MOVED and key not in PARTS for key in planner)


def parts(planner: dict[str, Any]) -> dict[str, Any]:
    """A stored planner's settings (a plain dict, neutral values left out or not) in parts:
    the flat ones of key version 2 moved to their part, every part present (as a config's
    plain form has it, empty or not); settings already in parts as they are. A key that
    is neither is a ConfigError."""
    if not is_flat(planner):
        return planner
    out: dict[str, Any] = {}
    moved: dict[str, dict[str, Any]] = {part: {} for part in PARTS}
    for key, value in planner.items():
        if key in _STAYED:
            out[key] = value
        elif key in PARTS and isinstance(value, dict):
            moved[key].update(value)
        elif key in MOVED:
            part, name = MOVED[key].split(".")
            moved[part][name] = value
        else:
            raise ConfigError(f"eval.planner.{key}: not a planner setting of key version 2")
    return {**out, **moved}


def moved_keys(prefix: str = "eval.planner.") -> dict[str, str]:
    """Each old key on the command line, with the one-line reason it is refused."""
    return {f"{prefix}{old}": f"now {prefix}{new}=..." for old, new in MOVED.items()
            if old != "dynamics_sha256"}
