"""The results table's specification as data (``conf/table/<name>.yaml``): its columns, how
each is produced and the paper's scores, validated into ``Column`` objects. Both the table
(``vdiff.reproduce``) and the baselines' own table read the paper's scores from here."""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from vdiff.config.choices import Knowledge, names, privileged
from vdiff.config.loading import conf_dir
from vdiff.config.registry import BASELINE_NAMES, BASELINES
from vdiff.config.schema import MAZE_NAMES, ConfigError

KNOWS = names(Knowledge)


@dataclasses.dataclass(frozen=True)
class Column:
    """One column of the table and how vdiff produces it."""

    key: str
    label: str
    paper: Mapping[str, float | None]  # the paper's score per maze (None: the paper has none)
    train: tuple[str, ...] = ()  # overrides of the training run (diffusion columns)
    # overrides of how ``depends``'s checkpoint is evaluated: a planner preset, which holds
    # what it sets per maze (conf/planner/*.yaml's per_maze), and settings
    evaluate: tuple[str, ...] = ()
    baseline: str | None = None  # vdiff.baselines name (mppi, cql, iql)
    depends: str | None = None  # the column whose training this one evaluates
    # what its planner knows beyond the dataset and the goal: a baseline's registry entry's
    # (checked here), a planner's the label of what its parts read (reproduce.cells.check_knows)
    knows: str = "none"
    paper_average: float | None = None  # the paper's "Single-task Avg" of this column

    @property
    def heading(self) -> str:
        """The label, with † where the planner uses the simulator."""
        return self.label + (" †" if privileged(self.knows) else "")

    @property
    def is_baseline(self) -> bool:
        return self.baseline is not None

    @property
    def has_model(self) -> bool:
        """Whether the column trains a model (a checkpoint, a release); MPPI has none."""
        return self.baseline is None or BASELINES[self.baseline].trains


@dataclasses.dataclass(frozen=True)
class TableSpec:
    mazes: Mapping[str, str]  # maze -> its label
    columns: tuple[Column, ...]

    def column(self, key: str) -> Column:
        for c in self.columns:
            if c.key == key:
                return c
        raise KeyError(key)


def _column(i: int, raw: Mapping[str, Any], where: str) -> Column:
    def fail(key: str, why: str) -> ConfigError:
        return ConfigError(f"{where}: columns[{i}].{key}: {why}")

    fields = {f.name for f in dataclasses.fields(Column)} - {"paper_average"}
    unknown = sorted(set(raw) - fields)
    if unknown:
        raise fail(unknown[0], "not a column field")
    for key in ("key", "label"):
        if not isinstance(raw.get(key), str) or not raw[key]:
            raise fail(key, "must be a non-empty string")
    paper = dict(raw.get("paper") or {})
    average = paper.pop("average", None)
    for maze, value in paper.items():
        if maze not in MAZE_NAMES:
            raise fail(f"paper.{maze}", f"not a maze ({', '.join(MAZE_NAMES)})")
        if not isinstance(value, (int, float)):
            raise fail(f"paper.{maze}", "must be a number")
    knows = raw.get("knows", "none")
    if knows not in KNOWS:
        raise fail("knows", f"must be one of {', '.join(KNOWS)}")
    baseline = raw.get("baseline")
    if baseline is not None and baseline not in BASELINE_NAMES:
        raise fail("baseline", f"must be one of {', '.join(BASELINE_NAMES)}")
    if baseline is not None and knows != BASELINES[baseline].knows:
        raise fail("knows", f"{baseline} knows '{BASELINES[baseline].knows}' "
                            "(vdiff.config.registry)")
    return Column(key=raw["key"], label=raw["label"],
                  paper={m: (float(paper[m]) if m in paper else None) for m in MAZE_NAMES},
                  train=tuple(raw.get("train") or ()), evaluate=tuple(raw.get("evaluate") or ()),
                  baseline=baseline, depends=raw.get("depends"), knows=knows,
                  paper_average=None if average is None else float(average))


def load_table(name: str = "paper", root: Path | None = None) -> TableSpec:
    """``conf/table/<name>.yaml`` validated (one-line ConfigError naming the field)."""
    return _load(Path(root or conf_dir()) / "table" / f"{name}.yaml")


@functools.cache
def _load(path: Path) -> TableSpec:
    name = path.stem
    if not path.is_file():
        raise ConfigError(f"table {name!r}: no {path}")
    raw = OmegaConf.to_container(OmegaConf.load(path))
    where = str(path)
    if not isinstance(raw, dict) or not isinstance(raw.get("columns"), list):
        raise ConfigError(f"{where}: needs a `columns:` list")
    columns = tuple(_column(i, c, where) for i, c in enumerate(raw["columns"]))
    keys = [c.key for c in columns]
    if len(set(keys)) != len(keys):
        raise ConfigError(f"{where}: a column key appears twice")
    for c in columns:
        if c.depends is not None and c.depends not in keys:
            raise ConfigError(f"{where}: column {c.key} depends on {c.depends!r}, not a column")
    mazes = dict(raw.get("mazes") or {m: m for m in MAZE_NAMES})
    if sorted(mazes) != sorted(MAZE_NAMES):
        raise ConfigError(f"{where}: mazes must label {', '.join(MAZE_NAMES)}")
    return TableSpec(mazes=mazes, columns=columns)
