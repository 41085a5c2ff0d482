"""The table's cells: one (column, maze, seed) resolved into its config, the hash of that
config (what the record is keyed by), its run folder, its record file and its release. The
columns are data: ``conf/table/paper.yaml`` (``vdiff.config.table``)."""

from __future__ import annotations

import dataclasses
import json
import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from vdiff.checkpoints import RELEASES, dynamics_release, release_path
from vdiff.config.table import Column, load_table
from vdiff.lineage import resolve_init
from vdiff.planning.build import RELEASED_DYNAMICS, released_dynamics
from vdiff.provenance import repo_relative

log = logging.getLogger("vdiff.reproduce")

#: The paper's Table I (conf/table/paper.yaml): columns in the paper's order.
TABLE = load_table("paper")
COLUMNS: tuple[Column, ...] = TABLE.columns
COLUMN_KEYS = tuple(c.key for c in COLUMNS)
BY_KEY = {c.key: c for c in COLUMNS}
MAZE_LABELS = dict(TABLE.mazes)

#: The committed result records: ``<RECORDS>/<budget>/<maze>/<column>/seed<k>.json``.
RECORDS = Path("results") / "records"
#: 1: the first records; 2: ``config`` and ``config_hash`` are ``comparable`` by the schema's
#: declared roles (key version 2; ``vdiff migrate`` rewrites version 1 records); 3: a learned
#: scorer's cell is keyed by its dynamics release's content (``dynamics_sha256``), not only
#: its path; 4: ``config_hash`` is ``identity.digest`` (canonical JSON: no spaces), the one
#: hash of every key; 5: the planner in parts (key version 3: ``eval.planner.scorer`` /
#: ``replan`` / ``goals``, the dynamics release's sha256 under ``scorer``).
RECORD_VERSION = 5


@dataclasses.dataclass
class Options:
    budget: str = "cpu"
    seeds: int = 3
    run_dir: str = "runs"
    records_dir: str = str(RECORDS)  # committed: the table is rebuilt from these alone
    releases_dir: str = str(RELEASES)  # committed: the models the records were made with
    overrides: tuple[str, ...] = ()  # for the diffusion columns' runs
    baseline_overrides: tuple[str, ...] = ()  # for MPPI / CQL / IQL
    progress: bool = True


@dataclasses.dataclass
class Cell:
    """One (column, maze, seed), resolved: its config, hash, run folder and cache file."""

    column: Column
    maze: str
    seed: int
    cfg: Any  # RunConfig (diffusion columns) or BaselineConfig
    config: dict[str, Any]  # what its result depends on (``comparable``)
    config_hash: str
    folder: Path  # the run folder (training or baseline)
    cache: Path  # the cell's result record
    release: Path | None = None  # the released model the cell plans with (None: MPPI)
    evaluated: Any = None  # RunConfig the dependency's checkpoint is evaluated with
    evaluate: tuple[str, ...] = ()  # the column's evaluation overrides, placeholders filled
    status: str = "pending"
    record: dict[str, Any] | None = None

    @property
    def name(self) -> str:
        return f"{self.column.key} {self.maze} seed{self.seed}"

    @property
    def lock(self) -> Path:
        """Held (``vdiff.locks.exclusive``) by the process making this cell's record."""
        return self.cache.with_suffix(".lock")

    @property
    def checkpoint(self) -> Path | None:
        """The training checkpoint this cell's model comes from, on the machine that trained."""
        if not self.column.has_model:
            return None
        return self.folder / "checkpoints" / ("last.pt" if self.column.is_baseline else "last.ckpt")




def comparable(config: Mapping[str, Any], kind: str) -> dict[str, Any]:
    """What a cell's result depends on (``identity.result_config``: the model and how it is
    evaluated, by the roles the ``kind``'s schema declares), with the learned scorer's
    dynamics model named relative to the repository that holds it (where
    ``--releases-dir`` points from does not change what the cell is) and by its content's
    sha256 (a retrained dynamics model is another cell; None while it is not trained yet)."""
    from vdiff.config.identity import result_config

    if kind == "baseline":
        from vdiff.baselines.config import comparable as baseline_comparable

        return baseline_comparable(json.loads(json.dumps(config)))
    out = result_config(json.loads(json.dumps(config)))
    scorer = out.get("eval", {}).get("planner", {}).get("scorer", {})
    if scorer.get("dynamics"):
        scorer["dynamics_sha256"] = _release_digest(scorer["dynamics"])
        scorer["dynamics"] = repo_relative(scorer["dynamics"])
    return out


def _release_digest(path: str) -> str | None:
    """sha256 of a released file named as given (absolute, or relative to the working
    directory), else relative to this checkout (a committed record names it so)."""
    from vdiff.release import sha256

    for candidate in (Path(path), Path(__file__).resolve().parents[2] / path):
        if candidate.is_file():
            return sha256(candidate)
    return None


def config_hash(config: Mapping[str, Any]) -> str:
    """A record's key: the full ``identity.digest`` of its comparable config."""
    from vdiff.config.identity import digest

    return digest(config, None)


def _differences(a: Any, b: Any) -> list[str]:
    """Dotted keys whose values differ between two nested dicts."""
    from vdiff.config import differences

    return [key for key, _, _ in differences(a, b)]


def resolve_cell(column: Column, maze: str, seed: int, opts: Options) -> Cell:
    """The cell's resolved config (ConfigError, one line, on a bad override)."""
    cache = Path(opts.records_dir) / opts.budget / maze / column.key / f"seed{seed}.json"
    release = None if not column.has_model else release_path(
        opts.budget, maze, column.depends or column.key, seed, opts.releases_dir)
    if column.is_baseline:
        from vdiff.baselines.config import baseline_config_to_dict, load_baseline_config
        from vdiff.baselines.run import run_dir

        quiet = () if opts.progress else ("train.progress=false", "eval.progress=false")
        cfg = load_baseline_config(column.baseline, maze, [
            f"budget={opts.budget}", f"seed={seed}", f"run_dir={opts.run_dir}", *quiet,
            *opts.baseline_overrides])
        config = comparable(baseline_config_to_dict(cfg), "baseline")
        return Cell(column, maze, seed, cfg, config, config_hash(config), run_dir(cfg), cache,
                    release)
    from vdiff.config import config_to_dict, load_config

    overrides = [f"maze={maze}", f"budget={opts.budget}", *column.train, f"seed={seed}",
                 f"run_dir={opts.run_dir}", "resume=true",
                 *(() if opts.progress else ("train.progress=false",)), *opts.overrides]
    cfg = resolve_init(load_config(overrides))  # a continued model: its start's sha256
    evaluate = list(column.evaluate)
    evaluated = resolve_init(load_config([*overrides, *evaluate])) if evaluate else None
    if evaluated is not None:
        from vdiff.training.sweep import training_hash

        if training_hash(evaluated) != training_hash(cfg):  # e.g. eta with vlb_term on
            column = dataclasses.replace(column, train=(*column.train, *column.evaluate),
                                         evaluate=(), depends=None)
            return resolve_cell(column, maze, seed, opts)
        planner = evaluated.eval.planner
        if planner.scorer.dynamics == RELEASED_DYNAMICS:  # a preset's: this table's release of it
            dynamics = dynamics_path(opts, maze)
            if not dynamics.is_file():
                from vdiff.dynamics.config import load_dynamics_config

                # a budget the dynamics model has no recipe for: one line now, not after
                # the trainings
                load_dynamics_config([f"maze={maze}", f"budget={opts.budget}"])
            evaluated.eval.planner = released_dynamics(planner, opts.budget, maze,
                                                       opts.releases_dir)
            evaluate.append(f"eval.planner.scorer.dynamics={dynamics}")
    check_knows(column, maze, (evaluated or cfg).eval.planner)
    config = comparable(config_to_dict(evaluated or cfg), "planner")
    return Cell(column, maze, seed, cfg, config, config_hash(config),
                Path(cfg.run_dir) / cfg.run_name, cache, release, evaluated=evaluated,
                evaluate=tuple(evaluate))


def check_knows(column: Column, maze: str, planner: Any) -> None:
    """A planner column's declared ``knows`` is the label of what its planner on ``maze``
    reads (``planning.build.declared_reads``; a baseline's is checked against its registry
    entry when the table loads); else a one-line ConfigError."""
    from vdiff.config.knowledge import knowledge
    from vdiff.config.schema import ConfigError
    from vdiff.planning.build import declared_reads

    reads = declared_reads(planner)
    if knowledge(reads) != column.knows:
        raise ConfigError(f"table column {column.key} knows {column.knows!r}, but its planner on "
                          f"{maze} reads {', '.join(sorted(reads))} ({knowledge(reads)!r})")


def dynamics_path(opts: Options, maze: str) -> Path:
    """The released dynamics model the learned scorer of ``maze`` uses (one per maze: it
    depends on the dataset only, not on a training seed)."""
    return dynamics_release(opts.budget, maze, opts.releases_dir)


def ensure_dynamics(opts: Options, maze: str) -> Path:
    """The maze's dynamics model: its release, else trained now (``vdiff dynamics train``
    at the table's budget, a few minutes) and released."""
    path = dynamics_path(opts, maze)
    if path.is_file():
        return path
    import shutil

    from vdiff.dynamics.config import load_dynamics_config
    from vdiff.dynamics.train import METRICS_FILE, train_dynamics

    cfg = load_dynamics_config([f"maze={maze}", f"budget={opts.budget}",
                                f"run_dir={opts.run_dir}", "train.progress=false"])
    log.info("%s: training the learned scorer's dynamics model (%s budget)", maze, opts.budget)
    metrics = train_dynamics(cfg)
    from vdiff.atomic import atomic_path

    # the metrics first: a release whose model is there always has its metrics beside it
    for src, dst in ((Path(metrics["model"]).with_name(METRICS_FILE), path.with_suffix(".metrics.json")),
                     (Path(metrics["model"]), path)):
        with atomic_path(dst) as tmp:
            shutil.copyfile(src, tmp)
    from vdiff.release import write_index

    write_index(opts.releases_dir)
    return path


def resolve_cells(mazes: Sequence[str], columns: Sequence[str], opts: Options) -> list[Cell]:
    return [resolve_cell(BY_KEY[c], maze, seed, opts)
            for maze in mazes for c in columns for seed in range(opts.seeds)]


