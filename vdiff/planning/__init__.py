"""Planning: sample plans given start and goal, and track them (Diffuser's Maze2D protocol).

`vdiff.planning.plotting` (matplotlib) is not imported here, so planning stays light.
"""

from vdiff.planning.controller import track
from vdiff.planning.planner import Planner
from vdiff.planning.policy import OpenLoopPlannerPolicy

__all__ = ["OpenLoopPlannerPolicy", "Planner", "track"]
