"""The named choices of the configs: one ``StrEnum`` per setting that takes one of a few
names, the one place those names are written.

A member is its string (``Parameterization.v == "v"``, ``f"{member}"`` is ``"v"``, JSON and
YAML write ``"v"``), so stored configs, cache keys and folder names read as they did when
these were plain strings. OmegaConf refuses any other value when a config is composed, in one
line naming the key and the allowed names; the command line's choices are read from here.
"""

from __future__ import annotations

from enum import StrEnum


def names(choice: type[StrEnum]) -> tuple[str, ...]:
    """The plain names of a choice, in declaration order (for messages and argparse)."""
    return tuple(member.value for member in choice)


class MazeName(StrEnum):
    umaze = "umaze"
    medium = "medium"
    large = "large"


class Task(StrEnum):
    single = "single"  # D4RL's fixed goal
    multi = "multi"  # a random goal cell per episode


class Knowledge(StrEnum):
    """What a planner or baseline uses beyond the dataset and the goal, most first: the
    true simulator; the point mass's equations and the wall map; the wall map; nothing (but
    the task's interface: its episode length, goal radius, action bound). A planner's is
    the label of what its parts read (``vdiff.config.knowledge``)."""

    simulator = "simulator"
    dynamics_map = "dynamics+map"
    map = "map"
    none = "none"


def privileged(knows: str) -> bool:
    """Whether a result that ``knows`` this is privileged (marked †): it used the simulator."""
    return knows == Knowledge.simulator


class BaselineName(StrEnum):
    """Names of ``vdiff.config.registry.BASELINES`` (one entry each)."""

    mppi = "mppi"  # plans on the true simulator
    cql = "cql"
    iql = "iql"


class Parameterization(StrEnum):
    eps = "eps"
    x0 = "x0"
    v = "v"


class LossType(StrEnum):
    l1 = "l1"
    l2 = "l2"


class TimestepWeighting(StrEnum):
    """Names of ``vdiff.diffusion.TIMESTEP_WEIGHTINGS`` (a test checks that the two agree)."""

    none = "none"
    uniform = "uniform"
    snr = "snr"
    snr_plus_one = "snr_plus_one"
    truncated_snr = "truncated_snr"
    min_snr_5 = "min_snr_5"


class Normalizer(StrEnum):
    limits = "limits"
    gaussian = "gaussian"


class Segmentation(StrEnum):
    fixed_goal = "fixed_goal"
    timeouts = "timeouts"
    none = "none"


class Arrival(StrEnum):
    none = "none"
    hold = "hold"


class LRSchedule(StrEnum):
    constant = "constant"
    cosine = "cosine"


class Sampler(StrEnum):
    ddpm = "ddpm"
    ddim = "ddim"


# eval.planner: names of vdiff.planning's SCORERS, COMBINERS and REPLANNING registries (a
# test checks them), the score scale, rollout length and start, and the learned scorer's
# tie-break and contact (vdiff.models.dynamics.CONTACTS)
class Scorer(StrEnum):
    plan = "plan"
    model = "model"
    sim = "sim"
    learned = "learned"


class Combiner(StrEnum):
    mean = "mean"
    select = "select"
    sample = "sample"


class Replanning(StrEnum):
    none = "none"
    anchored = "anchored"
    receding = "receding"


class ScoreScale(StrEnum):
    steps = "steps"
    normalized = "normalized"


class Rollout(StrEnum):
    episode = "episode"
    horizon = "horizon"


class RolloutFrom(StrEnum):
    current = "current"
    start = "start"


class TieBreak(StrEnum):
    none = "none"
    closest = "closest"
    geodesic = "geodesic"


class Terminal(StrEnum):
    none = "none"
    geodesic = "geodesic"


class Subgoal(StrEnum):
    none = "none"
    geodesic = "geodesic"


class Waypoint(StrEnum):
    none = "none"
    sight = "sight"


class Contact(StrEnum):
    axis = "axis"
    smooth = "smooth"


class MPPICost(StrEnum):
    sparse = "sparse"  # the task's reward (steps within 0.5 of the goal)
    dense = "dense"  # minus the distance to the goal, summed


# the horizon sweep's Optuna sampler and pruner (vdiff.sweeps.horizon)
class SweepSampler(StrEnum):
    tpe = "tpe"
    random = "random"
    grid = "grid"
    cross = "cross"  # every T at the largest H and every H at the largest T


class SweepPruner(StrEnum):
    median = "median"
    none = "none"


# how `vdiff eval --video` draws frames
class VideoBackend(StrEnum):
    auto = "auto"  # MuJoCo's offscreen renderer when MUJOCO_GL allows it, else matplotlib
    mujoco = "mujoco"
    matplotlib = "matplotlib"
