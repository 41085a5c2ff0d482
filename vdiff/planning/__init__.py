"""Planning: sample plans given start and goal, choose among them, track them.

`vdiff.planning.plotting` and `vdiff.planning.video` (matplotlib, MuJoCo rendering) are not
imported here, so planning stays light.
"""

from vdiff.planning.build import build_policy, plan_decision
from vdiff.planning.bundle import PlannerBundle, load_planner
from vdiff.planning.controller import track
from vdiff.planning.mppi import COMBINERS, MPPI, Decision, softmax_weights
from vdiff.planning.planner import Planner
from vdiff.planning.policy import OpenLoopPlannerPolicy, PlannerPolicy, PlanStats
from vdiff.planning.replanning import REPLANNING, Replanning, WarmStart, build_replanning
from vdiff.planning.scorers import (
    KNOWLEDGE,
    SCORERS,
    D4RLNormalized,
    Knowledge,
    ModelScorer,
    PlanScorer,
    ScoreContext,
    SimScorer,
    build_scorer,
    knowledge_of,
)

__all__ = [
    "PlannerBundle",
    "build_policy",
    "load_planner",
    "plan_decision",
    "COMBINERS",
    "KNOWLEDGE",
    "MPPI",
    "ModelScorer",
    "REPLANNING",
    "SCORERS",
    "D4RLNormalized",
    "Decision",
    "Knowledge",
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
    "knowledge_of",
    "softmax_weights",
    "track",
]
