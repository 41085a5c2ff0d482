"""Planning: sample plans given start and goal, choose among them, track them.

`vdiff.planning.plotting` and `vdiff.planning.video` (matplotlib, MuJoCo rendering) are not
imported here, so planning stays light.
"""

from vdiff.planning.controller import track
from vdiff.planning.mppi import COMBINERS, MPPI, Decision, softmax_weights
from vdiff.planning.planner import Planner
from vdiff.planning.policy import OpenLoopPlannerPolicy, PlannerPolicy, PlanStats
from vdiff.planning.replanning import REPLANNING, Replanning, WarmStart, build_replanning
from vdiff.planning.scorers import (
    SCORERS,
    ModelScorer,
    PlanScorer,
    ScoreContext,
    SimScorer,
    build_scorer,
)

__all__ = [
    "COMBINERS",
    "MPPI",
    "ModelScorer",
    "REPLANNING",
    "SCORERS",
    "Decision",
    "OpenLoopPlannerPolicy",
    "PlanScorer",
    "PlanStats",
    "Planner",
    "PlannerPolicy",
    "Replanning",
    "ScoreContext",
    "SimScorer",
    "WarmStart",
    "build_replanning",
    "build_scorer",
    "softmax_weights",
    "track",
]
