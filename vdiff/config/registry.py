"""The baselines vdiff runs beside its planners, and what each needs and knows: one entry per
baseline, read by the baselines' config, the table and the command line."""

from __future__ import annotations

from dataclasses import dataclass

from vdiff.config.choices import BaselineName, Knowledge, names, privileged


@dataclass(frozen=True)
class BaselineKind:
    name: BaselineName
    trains: bool  # it trains a model (a checkpoint, a release); MPPI plans on the simulator
    knows: Knowledge  # what it uses beyond the dataset and the goal

    @property
    def privileged(self) -> bool:
        return privileged(self.knows)

    @property
    def needs_dataset(self) -> bool:
        return self.trains  # the offline learners train on it; MPPI never reads it


BASELINES: dict[str, BaselineKind] = {kind.name: kind for kind in (
    BaselineKind(BaselineName.mppi, trains=False, knows=Knowledge.simulator),
    BaselineKind(BaselineName.cql, trains=True, knows=Knowledge.none),
    BaselineKind(BaselineName.iql, trains=True, knows=Knowledge.none),
)}
assert tuple(BASELINES) == tuple(BaselineName)
BASELINE_NAMES = names(BaselineName)  # plain strings, for messages and argparse
OFFLINE_NAMES = tuple(str(n) for n, b in BASELINES.items() if b.trains)
