"""The baselines vdiff runs beside its planners, and what each needs and knows: one entry per
baseline, read by the baselines' config, the table and the command line."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class BaselineKind:
    name: str
    trains: bool  # it trains a model (a checkpoint, a release); MPPI plans on the simulator
    knows: str  # what it uses beyond the dataset and the goal (planning.scorers.KNOWLEDGE)

    @property
    def privileged(self) -> bool:
        return self.knows == "simulator"

    @property
    def needs_dataset(self) -> bool:
        return self.trains  # the offline learners train on it; MPPI never reads it


BASELINES: dict[str, BaselineKind] = {
    "mppi": BaselineKind("mppi", trains=False, knows="simulator"),
    "cql": BaselineKind("cql", trains=True, knows="none"),
    "iql": BaselineKind("iql", trains=True, knows="none"),
}
BASELINE_NAMES = tuple(BASELINES)
OFFLINE_NAMES = tuple(n for n, b in BASELINES.items() if b.trains)
