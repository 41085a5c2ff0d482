"""What a planner reads, item by item (``Read``), and the label the table gives it
(``Knowledge``): every part of a planner (its diffusion model, scorer, subgoals, controller)
declares the items it reads where it reads them (a ``reads`` set), a planner's knowledge is
the label of the union of its parts' items, and results record both.

The task's constants a dataset-only planner reads carry the label ``none`` (they are the
task's interface, which every agent of the benchmark is given), but are named as read from
the task, each against what the dataset shows:

- the goal radius (0.5): the dataset's rewards are 1 exactly within it of the dataset's goal
  (the farthest rewarded row and the nearest unrewarded one lie 0.49998 / 0.5000007 from
  it on U-Maze, 0.499995 / 0.500001 on Medium, 0.49997 / 0.50003 on Large);
- the action bound (1): the dataset's actions fill [-1, 1] (a third of them at the bound);
- the episode length (300 / 600 / 800 steps): not in the dataset, whose expert reaches every
  goal well within it (its longest trips: 243 / 405 / 611 rows), so it is read from the
  task, never estimated from the data, which would change what the scorers roll out to.

(Measured on the datasets the released dynamics models name, by content hash.)
"""

from __future__ import annotations

from collections.abc import Iterable
from enum import StrEnum
from typing import Any

from vdiff.config.choices import Knowledge, privileged


class Read(StrEnum):
    """One thing a planner's part reads while choosing actions."""

    dataset = "dataset"  # the offline dataset, and what is learned from it alone
    goal = "goal"  # the episode's goal
    episode_length = "task: episode length"  # the episode's time limit (the maze spec's)
    goal_radius = "task: goal radius"  # the sparse reward's radius (0.5)
    action_bound = "task: action bound"  # the action space's box (the controller's clip)
    reference_returns = "task: reference returns"  # D4RL's normalization of a return
    maze_layout = "maze layout"  # the wall grid (vdiff.envs.maps)
    point_mass = "point-mass equations"  # point.xml's constants (vdiff.envs.pointmass)
    simulator = "simulator"  # the episode's own MuJoCo state and scratch simulations


#: The table's label of each item. The point mass's equations have no label of their own:
#: they take the one above (no planner reads them without the map).
LABEL: dict[Read, Knowledge] = {
    Read.dataset: Knowledge.none, Read.goal: Knowledge.none,
    Read.episode_length: Knowledge.none, Read.goal_radius: Knowledge.none,
    Read.action_bound: Knowledge.none, Read.reference_returns: Knowledge.none,
    Read.maze_layout: Knowledge.map, Read.point_mass: Knowledge.dynamics_map,
    Read.simulator: Knowledge.simulator,
}
assert set(LABEL) == set(Read)


def reads_of(part: Any) -> frozenset[Read]:
    """The items ``part`` declares it reads (its ``reads``); a part that declares none, or
    an item not in ``Read``, is refused, so that no result leaves out what it read."""
    reads = getattr(part, "reads", None)
    known = set(map(str, Read))
    if not isinstance(reads, (set, frozenset)) or not {str(r) for r in reads} <= known:
        raise ValueError(f"{part!r} declares reads {reads!r}; expected a set of "
                         f"{', '.join(sorted(known))}")
    return frozenset(Read(r) for r in reads)


def union(*parts: Any) -> frozenset[Read]:
    """What the parts read together (``None`` parts read nothing)."""
    return frozenset().union(*(reads_of(p) for p in parts if p is not None))


def knowledge(reads: Iterable[str]) -> Knowledge:
    """The label of ``reads``: its most knowing item's (``none`` for nothing)."""
    labels = {LABEL[Read(r)] for r in reads}
    return next((k for k in Knowledge if k in labels), Knowledge.none)  # most knowing first


class Declares:
    """A part's label and privilege, from the ``reads`` it declares."""

    reads: frozenset[Read]

    @property
    def knowledge(self) -> Knowledge:
        return knowledge(reads_of(self))

    @property
    def privileged(self) -> bool:
        return privileged(self.knowledge)
