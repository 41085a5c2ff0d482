"""Table I of the paper, reproduced: every column trained and evaluated by vdiff.

    vdiff reproduce-table [--mazes umaze ...] [--budget cpu] [--seeds 3] [--force] [key=value ...]
    make reproduce-table MAZES=umaze BUDGET=cpu SEEDS=3 FORCE=1

A *cell* is one (column, maze, seed). Diffuser and VD eta=0 are trainings
(``vdiff.training.train.train``; their ``eval.json`` is the final open-loop evaluation over
the budget's ``eval.final_episodes``). VD eta=0.5 and VD+MPPI+Replan evaluate the VD eta=0
checkpoint of the same seed: eta=0.5 samples it with the other posterior variance (eta
is read by the sampler only, so a training with eta=0.5 would give the same weights; with
``diffusion.vlb_term`` on it weighs the loss, and the column then trains its own model),
VD+MPPI+Replan plans with the ``mppi`` preset (conf/planner/mppi.yaml: model scorer, no
simulator). MPPI, CQL and IQL are ``vdiff.baselines.run.run_baseline`` (MPPI's seed is its
sampling seed).

Each finished cell writes its *record*, ``results/records/<budget>/<maze>/<column>/seed<k>.json``
(committed): the sha256 of its resolved config (``config_hash``), the config itself, the
commit, the seeds, every episode's return, wall times, threads and the model it evaluated.
The table is a function of the records alone, so ``--table-only`` rebuilds it on any
machine. Every trained cell's model is *released* to
``releases/<budget>/<maze>/<column>/seed<k>.safetensors`` (``vdiff.release``: EMA weights,
normalizer, config; no optimizer state), committed beside the records: a cell with no record
but a matching release evaluates it instead of training, and ``--from-released`` evaluates
every recorded cell's model again and compares the returns with the record.

A cell whose record has the same hash is served from it; failing that, an ``eval.json``
that a finished run already left in its folder (``vdiff train``, ``vdiff baseline``) is
adopted when its config resolves the same. The hash leaves out what only says where or how
fast a run goes (``MACHINE_KEYS``): folders, progress bars, thread counts, device, logging
and checkpoint intervals. Results from another commit are reused and their commit is shown;
``--force`` evaluates again (training resumes from the run's checkpoint: a finished
training is not repeated; delete its folder to retrain).

Runs are never written while another process is at work in their folder (its TensorBoard
event file names a live process on this host): such a cell is reported as running
elsewhere and left for a later invocation. Cells this process works on are locked
(``fcntl.flock``), so several invocations (e.g. one per column, scripts/gpu_table.sh) can
share a run dir.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import fcntl
import hashlib
import io
import json
import logging
import math
import os
import socket
import sys
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from vdiff.atomic import write_text_atomic
from vdiff.baselines.run import PAPER_SCORES
from vdiff.config.schema import MAZE_NAMES, ConfigError
from vdiff.release import RELEASES, release_path

log = logging.getLogger("vdiff.reproduce")

MAZE_LABELS = {"umaze": "U-Maze", "medium": "Medium", "large": "Large"}


@dataclasses.dataclass(frozen=True)
class Column:
    """One column of Table I and how vdiff produces it."""

    key: str
    label: str
    paper: Mapping[str, float | None]  # the paper's score per maze (None: the paper has none)
    train: tuple[str, ...] = ()  # overrides of the training run (diffusion columns)
    evaluate: tuple[str, ...] = ()  # overrides of how ``depends``'s checkpoint is evaluated
    baseline: str | None = None  # vdiff.baselines name (mppi, cql, iql)
    depends: str | None = None  # the column whose training this one evaluates
    # what its planner knows beyond the dataset and the goal (vdiff.planning.scorers.KNOWLEDGE)
    knows: str = "none"

    @property
    def heading(self) -> str:
        """The label, with † where the planner uses the simulator."""
        return self.label + (" †" if self.knows == "simulator" else "")

    @property
    def is_baseline(self) -> bool:
        return self.baseline is not None


#: The columns in the paper's order (the paper's Table I). Paper scores of the diffusion
#: columns are from the paper's Table I; the baselines' live in vdiff.baselines.run.
COLUMNS: tuple[Column, ...] = (
    Column("mppi", "MPPI", PAPER_SCORES["mppi"], baseline="mppi", knows="simulator"),
    Column("cql", "CQL", PAPER_SCORES["cql"], baseline="cql"),
    Column("iql", "IQL", PAPER_SCORES["iql"], baseline="iql"),
    Column("diffuser", "Diffuser", {"umaze": 1.139, "medium": 1.215, "large": 1.230},
           train=("variant=diffuser",)),
    Column("vd", "VD eta=0", {"umaze": 1.341, "medium": 1.232, "large": 1.244},
           train=("variant=vd",)),
    Column("vd_eta05", "VD eta=0.5", {"umaze": 1.355, "medium": 1.322, "large": 1.094},
           train=("variant=vd",), evaluate=("diffusion.eta=0.5",), depends="vd"),
    # the paper's procedure: candidates scored in the simulator (conf/planner/paper.yaml)
    Column("vd_mppi", "VD+MPPI+Replan", {"umaze": 1.379, "medium": 1.391, "large": None},
           train=("variant=vd",), evaluate=("planner=paper",), depends="vd", knows="simulator"),
    # ours, not in the paper: candidates scored on the point mass's equations and the map
    Column("vd_mppi_model", "VD+MPPI (dynamics+map)", {}, train=("variant=vd",),
           evaluate=("planner=mppi",), depends="vd", knows="dynamics+map"),
    # ours: the same planner scored on dynamics and a map learned from the dataset alone
    # (vdiff.dynamics; the maze's model is released like the diffusion models)
    Column("vd_mppi_learned", "VD+MPPI (learned scorer)", {}, train=("variant=vd",),
           evaluate=("planner=mppi", "eval.planner.scorer=learned",
                     "eval.planner.dynamics={dynamics}"), depends="vd"),
)
COLUMN_KEYS = tuple(c.key for c in COLUMNS)
_BY_KEY = {c.key: c for c in COLUMNS}

#: Keys that say where or how fast a run goes, not what it computes: left out of the hash.
MACHINE_KEYS = {
    "planner": ("run_dir", "resume", "train.progress", "train.num_threads", "train.log_every",
                "train.ckpt_every", "data.num_workers", "eval.figure",
                # what training watches: neither the weights nor the final evaluation
                "eval.also", "eval.also_episodes"),
    "baseline": ("run_dir", "train.progress", "eval.progress", "train.num_threads",
                 "train.device", "train.log_every", "mppi.num_threads"),
}

#: The baselines' configs know the budgets smoke / cpu / paper (conf/baseline/*.yaml). On
#: the planners' `gpu` budget they run their `cpu` settings on the GPU and the machine's
#: cores, each training capped at 8 minutes (scripts/gpu_table.sh fits in 15).
BASELINE_BUDGETS: dict[str, tuple[str, tuple[str, ...]]] = {
    "gpu": ("cpu", ("train.device=cuda:0", "train.num_threads=2", "mppi.num_threads=8",
                    "train.max_minutes=8")),
}

#: Files written by the table, in the output folder.
TABLE_FILES = ("table.md", "table.csv", "table.json")


class CellBusy(RuntimeError):
    """Another process is working in the cell's run folder."""


#: The committed result records: ``<RECORDS>/<budget>/<maze>/<column>/seed<k>.json``.
RECORDS = Path("results") / "records"
RECORD_VERSION = 1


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
    config: dict[str, Any]  # the resolved config without MACHINE_KEYS
    config_hash: str
    folder: Path  # the run folder (training or baseline)
    cache: Path  # the cell's result record
    release: Path | None = None  # the released model the cell plans with (None: MPPI)
    evaluated: Any = None  # RunConfig the dependency's checkpoint is evaluated with
    status: str = "pending"
    record: dict[str, Any] | None = None

    @property
    def name(self) -> str:
        return f"{self.column.key} {self.maze} seed{self.seed}"

    @property
    def checkpoint(self) -> Path | None:
        """The training checkpoint this cell's model comes from, on the machine that trained."""
        if self.column.baseline == "mppi":
            return None
        return self.folder / "checkpoints" / ("last.pt" if self.column.is_baseline else "last.ckpt")


# ----------------------------------------------------------------------------- configs


def comparable(config: Mapping[str, Any], kind: str) -> dict[str, Any]:
    """A plain copy of ``config`` without the ``MACHINE_KEYS`` of ``kind``."""
    out = json.loads(json.dumps(config))
    for dotted in MACHINE_KEYS[kind]:
        *path, last = dotted.split(".")
        node = out
        for key in path:
            node = node.get(key, {}) if isinstance(node, dict) else {}
        if isinstance(node, dict):
            node.pop(last, None)
    return out


def config_hash(config: Mapping[str, Any]) -> str:
    return hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()


def _differences(a: Any, b: Any) -> list[str]:
    """Dotted keys whose values differ between two nested dicts."""
    from vdiff.config import differences

    return [key for key, _, _ in differences(a, b)]


def baseline_budget(budget: str) -> tuple[str, tuple[str, ...]]:
    """(the baselines' budget, extra overrides) for a planners' budget name."""
    return BASELINE_BUDGETS.get(budget, (budget, ()))


def resolve_cell(column: Column, maze: str, seed: int, opts: Options) -> Cell:
    """The cell's resolved config (ConfigError, one line, on a bad override)."""
    cache = Path(opts.records_dir) / opts.budget / maze / column.key / f"seed{seed}.json"
    release = None if column.baseline == "mppi" else release_path(
        opts.budget, maze, column.depends or column.key, seed, opts.releases_dir)
    if column.is_baseline:
        from vdiff.baselines.config import baseline_config_to_dict, load_baseline_config
        from vdiff.baselines.run import run_dir

        budget, extra = baseline_budget(opts.budget)
        quiet = () if opts.progress else ("train.progress=false", "eval.progress=false")
        cfg = load_baseline_config(column.baseline, maze, [
            f"budget={budget}", f"seed={seed}", f"run_dir={opts.run_dir}", *extra, *quiet,
            *opts.baseline_overrides])
        config = comparable(baseline_config_to_dict(cfg), "baseline")
        return Cell(column, maze, seed, cfg, config, config_hash(config), run_dir(cfg), cache,
                    release)
    from vdiff.config import config_to_dict, load_config

    overrides = [f"maze={maze}", f"budget={opts.budget}", *column.train, f"seed={seed}",
                 f"run_dir={opts.run_dir}", "resume=true",
                 *(() if opts.progress else ("train.progress=false",)), *opts.overrides]
    cfg = load_config(overrides)
    dynamics = dynamics_path(opts, maze)
    evaluate = [o.format(dynamics=dynamics) for o in column.evaluate]
    evaluated = load_config([*overrides, *evaluate]) if evaluate else None
    if evaluated is not None:
        from vdiff.training.sweep import training_hash

        if training_hash(evaluated) != training_hash(cfg):  # e.g. eta with vlb_term on
            column = dataclasses.replace(column, train=(*column.train, *column.evaluate),
                                         evaluate=(), depends=None)
            return resolve_cell(column, maze, seed, opts)
    config = comparable(config_to_dict(evaluated or cfg), "planner")
    return Cell(column, maze, seed, cfg, config, config_hash(config),
                Path(cfg.run_dir) / cfg.run_name, cache, release, evaluated=evaluated)


def dynamics_path(opts: Options, maze: str) -> Path:
    """The released dynamics model the learned scorer of ``maze`` uses (one per maze: it
    depends on the dataset only, not on a training seed)."""
    return release_path(opts.budget, maze, "dynamics", 0, opts.releases_dir)


def ensure_dynamics(opts: Options, maze: str) -> Path:
    """The maze's dynamics model: its release, else trained now (``vdiff dynamics train``
    at the table's budget, a few minutes) and released."""
    path = dynamics_path(opts, maze)
    if path.is_file():
        return path
    import shutil

    from vdiff.dynamics.config import load_dynamics_config
    from vdiff.dynamics.train import METRICS_FILE, train_dynamics

    budget = opts.budget if opts.budget in ("smoke", "cpu") else "cpu"
    cfg = load_dynamics_config([f"maze={maze}", f"budget={budget}",
                                f"run_dir={opts.run_dir}", "train.progress=false"])
    log.info("%s: training the learned scorer's dynamics model (%s budget)", maze, budget)
    metrics = train_dynamics(cfg)
    path.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(metrics["model"], path)
    shutil.copyfile(Path(metrics["model"]).with_name(METRICS_FILE),
                    path.with_suffix(".metrics.json"))
    return path


def resolve_cells(mazes: Sequence[str], columns: Sequence[str], opts: Options) -> list[Cell]:
    return [resolve_cell(_BY_KEY[c], maze, seed, opts)
            for maze in mazes for c in columns for seed in range(opts.seeds)]


# ----------------------------------------------------------------------------- records


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None



def cached_record(cell: Cell) -> dict[str, Any] | None:
    """The cell's cached result when it was made with the same resolved config."""
    record = _read_json(cell.cache) if cell.cache.is_file() else None
    if record is not None and record.get("config_hash") == cell.config_hash:
        return record
    return None


def _train_seconds(folder: Path) -> float | None:
    """Training wall time of a diffusion run: Lightning's Timer in its last checkpoint
    (summed across resumes), else the last line of eval_history.jsonl."""
    ckpt = folder / "checkpoints" / "last.ckpt"
    if ckpt.is_file():
        from vdiff.checkpoints import load_checkpoint_dict

        for key, state in load_checkpoint_dict(ckpt).get("callbacks", {}).items():
            if key.startswith("Timer") and "time_elapsed" in state:
                return round(float(state["time_elapsed"].get("train", 0.0)), 1)
    lines = (folder / "eval_history.jsonl").read_text().splitlines() \
        if (folder / "eval_history.jsonl").is_file() else []
    return json.loads(lines[-1]).get("train_seconds") if lines else None


def make_record(cell: Cell, data: Mapping[str, Any], source: str) -> dict[str, Any]:
    """The committed form of one evaluation (an EvalReport JSON) of a cell: what it scored
    (every episode's return), what produced it (the resolved config and its hash, the
    commit, the seeds, the model) and what it cost (wall times, threads)."""
    import torch

    cfg = cell.cfg
    budget = cfg.budget if cell.column.is_baseline else cfg.budget.name
    if cell.column.is_baseline:
        train_seconds = data.get("train_wall_seconds")
    elif cell.column.depends:  # an evaluation of another column's training has none of its own
        train_seconds = None
    else:
        train_seconds = data.get("train_seconds") or _train_seconds(cell.folder)
    keys = ("score_mean", "score_se", "return_mean", "return_se", "success_rate", "episodes",
            "returns", "privileged", "knowledge", "planner", "checkpoint_step", "train_steps",
            "train_finished", "decisions_per_second", "commit", "checkpoint_commit", "eval_seed")
    run_config = data.get("config") or {}
    return {
        "record_version": RECORD_VERSION,
        "column": cell.column.key, "label": cell.column.label, "maze": cell.maze,
        "seed": cell.seed, "budget": budget, "config_hash": cell.config_hash,
        **{k: data.get(k) for k in keys},
        "train_seconds": train_seconds, "eval_seconds": data.get("wall_seconds"),
        # the training's threads are its own config's (not part of the hash); the evaluation's
        # are this process's
        "threads": {"train": (run_config.get("train") or {}).get("num_threads"),
                    "eval": torch.get_num_threads(), "cpu_count": os.cpu_count()},
        "host": socket.gethostname(),
        "run_folder": str(cell.folder), "source": source,
        "model": str(cell.release) if cell.release is not None and cell.release.is_file()
        else None,
        "config": cell.config,
    }


def adoptable(cell: Cell) -> dict[str, Any] | None:
    """The ``eval.json`` a finished run left in its folder, when made with the cell's config
    (only for the columns whose result that file is)."""
    if cell.column.depends is not None:
        return None
    path = cell.folder / "eval.json"
    data = _read_json(path) if path.is_file() else None
    if data is None or "returns" not in data:
        return None
    kind = "baseline" if cell.column.is_baseline else "planner"
    if comparable(data.get("config", {}), kind) != cell.config:
        return None
    return make_record(cell, data, source=str(path))


# ----------------------------------------------------------------------------- running


def _writer_elsewhere(folder: Path) -> str | None:
    """Why another process seems to be writing ``folder``, or None. TensorBoard names its
    event files ``events.out.tfevents.<time>.<host>.<pid>.<n>``: the newest one names the
    process that last trained here; it is at work if it is alive on this host."""
    events = sorted(folder.glob("tensorboard/events.out.tfevents.*"),
                    key=lambda p: p.stat().st_mtime)
    if not events:
        return None
    parts = events[-1].name.split(".")
    host, pid = ".".join(parts[4:-2]), parts[-2]
    if host != socket.gethostname() or not pid.isdigit() or int(pid) == os.getpid():
        return None
    try:
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return None
    if b"python" not in cmdline and b"vdiff" not in cmdline:
        return None  # a recycled pid
    command = cmdline.replace(b"\0", b" ").decode(errors="replace").strip()[:120]
    return f"process {pid} ({command}) is writing {folder}"


def _check_folder(cell: Cell) -> None:
    """Raise CellBusy when another process works in the run folder. A diffusion run's folder
    holding a training of other settings raises ConfigError naming the keys (never
    continued); its evaluation settings may differ: the final evaluation is made again.
    (The baselines' own training refuses a checkpoint of other settings likewise.)"""
    busy = _writer_elsewhere(cell.folder)
    if busy:
        raise CellBusy(busy)
    path = cell.folder / "config.yaml"
    if cell.column.is_baseline or not path.is_file():
        return
    from omegaconf import OmegaConf

    from vdiff.config import config_to_dict
    from vdiff.config.schema import omit_neutral

    stored = omit_neutral(OmegaConf.to_container(OmegaConf.load(path)))  # type: ignore[arg-type]
    diff = _differences(_training(stored), _training(config_to_dict(cell.cfg)))
    if diff:
        raise ConfigError(f"{cell.folder} holds a training with other settings "
                          f"({', '.join(diff[:6])}): use another --run-dir or delete that folder")


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    """An exclusive lock on ``path`` (blocking), for as long as the block runs."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _train_cell(cell: Cell) -> dict[str, Any]:
    from vdiff.training.train import train

    _check_folder(cell)
    if cell.cfg.eval.final_episodes < 1:
        raise ConfigError("eval.final_episodes=0: a training without a final evaluation has "
                          "nothing to put in the table")
    log.info("%s: training %s", cell.name, cell.folder)
    metrics = train(cell.cfg)
    return make_record(cell, metrics["eval"], source=str(cell.folder / "eval.json"))


def _evaluate_cell(cell: Cell, dependency: Cell, opts: Options) -> dict[str, Any]:
    """The dependency's trained model (its checkpoint where it trained, else its release)
    evaluated with the column's overrides (planner, eta)."""
    if cell.evaluated is not None and cell.evaluated.eval.planner.scorer == "learned":
        ensure_dynamics(opts, cell.maze)
    obtain(dependency, force=False)
    if dependency.record is None:
        raise CellBusy(f"needs {dependency.name}: {dependency.status}")
    model = dependency.checkpoint
    if model is None or not model.is_file():
        model = dependency.release
    if model is None or not model.is_file():
        raise CellBusy(f"needs the model of {dependency.name}: neither {dependency.checkpoint} "
                       f"nor {dependency.release} exists")
    return make_record(cell, evaluate_model(cell, model), source=str(cell.cache))


def evaluate_model(cell: Cell, model: Path) -> dict[str, Any]:
    """Evaluate a trained model of the cell (a checkpoint or a release) as the cell says
    -> the EvalReport JSON. Diffusion models run on the GPU when there is one (sampling K
    candidates per replan is nearly all of the cost of MPPI); MPPI (``model`` unused) plans
    on the simulator."""
    if cell.column.is_baseline:
        from vdiff.baselines.run import (
            BASELINES,
            evaluate_baseline,
            prepare_released,
        )

        log.info("%s: evaluating %s", cell.name, model if cell.column.baseline != "mppi"
                 else "MPPI on the simulator")
        prepared = (BASELINES["mppi"](cell.cfg, cell.folder) if cell.column.baseline == "mppi"
                    else prepare_released(cell.cfg, model))
        return evaluate_baseline(cell.cfg, prepared)
    import torch

    from vdiff.evaluation.report import evaluate_planner
    from vdiff.planning.bundle import load_planner

    c = cell.evaluated or cell.cfg
    device = "cuda" if torch.cuda.is_available() else "cpu"
    log.info("%s: evaluating %s%s on %s", cell.name, model,
             f" with {' '.join(cell.column.evaluate)}" if cell.column.evaluate else "", device)
    bundle = load_planner(model).to(device)
    if bundle.cfg.diffusion.eta != c.diffusion.eta:
        bundle = bundle.with_eta(c.diffusion.eta)
    report = evaluate_planner(bundle, episodes=c.eval.final_episodes, seed=c.eval.seed,
                             task=c.maze.task, progress=c.train.progress, eval_cfg=c.eval)
    meta = bundle.meta
    data = {**report.to_json(), "checkpoint": str(model), "device": device,
            "checkpoint_step": meta.get("global_step"), "checkpoint_commit": meta.get("commit"),
            "train_steps": meta.get("global_step")}
    if not cell.column.depends:
        data["train_seconds"] = meta.get("train_seconds")
    return data


def usable_release(cell: Cell) -> Path | None:
    """The cell's own released model when it holds the training the cell asks for (a
    training column whose model was released, on any machine)."""
    if cell.column.depends or cell.release is None or not cell.release.is_file():
        return None
    from vdiff.release import read_meta

    meta = read_meta(cell.release)
    if cell.column.is_baseline:
        from vdiff.baselines.config import training_identity

        same = meta.get("identity") == json.loads(json.dumps(training_identity(cell.cfg)))
    else:
        from vdiff.config import config_to_dict
        from vdiff.config.schema import omit_neutral

        same = not _differences(_training(omit_neutral(meta.get("config", {}))),
                                _training(config_to_dict(cell.cfg)))
    return cell.release if same else None


def _training(config: Mapping[str, Any]) -> dict[str, Any]:
    """What defines a diffusion training: its config less the evaluation and the machine."""
    return {k: v for k, v in comparable(config, "planner").items() if k != "eval"}


def _release(cell: Cell) -> None:
    """Export the checkpoint a training column made here as the cell's release (again
    when the checkpoint has moved on)."""
    ckpt = cell.checkpoint
    if cell.column.depends or ckpt is None or cell.release is None or not ckpt.is_file():
        return
    from vdiff.checkpoints import load_checkpoint_dict
    from vdiff.release import read_meta, release_checkpoint

    if cell.release.is_file():
        meta = read_meta(cell.release)
        step = load_checkpoint_dict(ckpt).get(
            "step" if cell.column.is_baseline else "global_step")
        if meta.get("step" if cell.column.is_baseline else "global_step") == step:
            return
    meta = release_checkpoint(ckpt, cell.release)
    log.info("%s: released %s (%.1f MB, sha256 %s)", cell.name, cell.release,
             meta["bytes"] / 1e6, meta["sha256"][:12])


def _baseline_cell(cell: Cell, force: bool) -> dict[str, Any]:
    from vdiff.baselines.run import EVAL_FILE, run_baseline

    _check_folder(cell)
    result = cell.folder / EVAL_FILE
    if force and result.is_file():  # run_baseline reuses its own eval.json: set it aside
        os.replace(result, result.with_name("eval.previous.json"))
    log.info("%s: running the %s baseline in %s", cell.name, cell.column.baseline, cell.folder)
    return make_record(cell, run_baseline(cell.cfg), source=str(result))


def _dependency(cell: Cell, opts: Options) -> Cell:
    return resolve_cell(_BY_KEY[cell.column.depends], cell.maze, cell.seed, opts)


def obtain(cell: Cell, force: bool = False, opts: Options | None = None,
           run: bool = True) -> Cell:
    """Fill ``cell.record`` (and ``cell.status``): from the cache, an adoptable eval.json,
    or (``run``) by training / evaluating under the cell's lock (another process making
    the same cell is waited for). Errors of one cell are kept in its status."""
    if not force and (record := cached_record(cell)) is not None:
        cell.record, cell.status = record, "cached"
        if run and record.get("model") is None and cell.checkpoint and cell.checkpoint.is_file():
            _release(cell)  # a record made before releases existed gets its model
            _keep(cell, record, "cached")
        return cell
    if not run:  # reading only: no lock, so a cell in the making elsewhere is not waited for
        _keep(cell, None if force else adoptable(cell), "adopted")
        if cell.record is None and (busy := _writer_elsewhere(cell.folder)):
            cell.status = f"running elsewhere: {busy}"
        return cell
    with _locked(cell.cache.with_suffix(".lock")):
        if not force and (record := cached_record(cell)) is not None:  # made meanwhile
            cell.record, cell.status = record, "cached"
            return cell
        if not force and (record := adoptable(cell)) is not None:
            _release(cell)
            return _keep(cell, record, "adopted")
        try:
            trained_here = cell.checkpoint is not None and cell.checkpoint.is_file()
            if cell.column.depends:
                record = _evaluate_cell(cell, _dependency(cell, opts or Options()),
                                        opts or Options())
            elif not trained_here and (model := usable_release(cell)) is not None:
                # another machine trained it: evaluate its release instead of training again
                record = make_record(cell, evaluate_model(cell, model), source=str(model))
            elif cell.column.is_baseline:
                record = _baseline_cell(cell, force)
            else:
                record = _train_cell(cell)
        except CellBusy as err:
            cell.status = f"running elsewhere: {err}"
            log.warning("%s: skipped, %s", cell.name, err)
            return cell
        except Exception as err:  # one failed cell must not lose the others
            first = str(err).splitlines()[0] if str(err) else ""
            cell.status = f"failed: {type(err).__name__}: {first}"
            log.error("%s: %s", cell.name, cell.status, exc_info=log.isEnabledFor(logging.DEBUG))
            return cell
        _release(cell)
        return _keep(cell, record, "done")


def _keep(cell: Cell, record: dict[str, Any] | None, status: str) -> Cell:
    """Cache a new record in the cell (None: the cell stays "not run")."""
    if record is None:
        cell.status = "not run"
        return cell
    if cell.release is not None and cell.release.is_file():
        from vdiff.release import sha256

        record = {**record, "model": str(cell.release), "model_sha256": sha256(cell.release)}
    write_text_atomic(cell.cache, json.dumps(record, indent=2) + "\n")
    cell.record, cell.status = record, status
    return cell


def _ensure_datasets(cells: Sequence[Cell]) -> None:
    """Generate the generated datasets the cells need, one process at a time (parallel
    invocations would otherwise write the same temporary file)."""
    from vdiff.data.io import default_dataset_path, ensure_dataset

    wanted = set()
    for cell in cells:
        data = cell.cfg.data
        if cell.column.baseline == "mppi" or data.path:
            continue
        wanted.add((cell.maze, data.generate_steps, data.seed))
    for maze, steps, seed in sorted(wanted, key=str):
        path = default_dataset_path(maze, steps, seed)
        with _locked(path.with_name(path.name + ".lock")):
            ensure_dataset(maze, steps=steps, seed=seed)


def require_gpu(budget: str) -> None:
    """The `gpu` budget stops here, before any work, when torch sees no CUDA device."""
    if budget != "gpu":
        return
    import torch

    if not torch.cuda.is_available():
        raise ConfigError(f"budget=gpu needs a CUDA GPU, and torch {torch.__version__} sees none "
                          f"(CUDA build: {torch.version.cuda}); use --budget cpu or smoke here")


# ----------------------------------------------------------------------------- the table


def _short(commit: str | None) -> str:
    if not commit:
        return "unknown"
    return commit[:7] + ("+dirty" if commit.endswith("+dirty") else "")


def summarize_column(maze: str, column: Column, cells: Sequence[Cell], seeds: int) -> dict[str, Any]:
    """One (maze, column) entry of the table from its cells."""
    from vdiff.evaluation.scores import summarize_runs

    recorded = [c for c in cells if c.record is not None]
    done = [c.record for c in recorded]
    row: dict[str, Any] = {
        "maze": maze, "column": column.key, "label": column.label,
        "paper": column.paper.get(maze), "seeds": seeds, "seeds_done": len(done),
        "statuses": {f"seed{c.seed}": c.status for c in cells},
    }
    if not done:
        problems = sorted({c.status for c in cells if c.status not in ("not run", "pending")})
        row["status"] = problems[0] if problems else "not run"
        return row
    s = summarize_runs([r["returns"] for r in done], maze)
    se_over = s["se_over"]
    row.update({
        "status": "ok" if len(done) == seeds else f"{len(done)} of {seeds} seeds",
        "score_mean": s["score_mean"], "score_se": s["score_se"], "se_over": se_over,
        "return_mean": s["return_mean"], "success_rate": s["success_rate"],
        "episodes_per_seed": sorted({r["episodes"] for r in done}),
        "budget": sorted({r["budget"] for r in done}),
        "privileged": any(r.get("privileged") for r in done),
        "commits": sorted({_short(r.get("commit")) for r in done}),
        "checkpoint_steps": [r.get("checkpoint_step") for r in done],
        "train_seconds": _total(r.get("train_seconds") for r in done),
        "eval_seconds": _total(r.get("eval_seconds") for r in done),
        "records": [str(c.cache) for c in recorded],
        "models": [r.get("model") for r in done],
        # records made before planners declared it know what their column says
        "knowledge": sorted({str(r.get("knowledge") or column.knows) for r in done}),
        "per_seed": [{"seed": r["seed"], "score_mean": r["score_mean"],
                      "score_se": r["score_se"]} for r in done],
    })
    return row


def _total(values) -> float | None:
    values = [v for v in values if v is not None]
    return round(sum(values), 1) if values else None


def _cell_text(row: Mapping[str, Any]) -> str:
    if "score_mean" not in row:
        return row["status"].split(":")[0]
    text = f"{row['score_mean']:.3f} ± {row['score_se']:.3f}"
    return text if row["status"] == "ok" else f"{text} ({row['status']})"


def _minutes(seconds: float | None) -> str:
    return "" if seconds is None else f"{seconds / 60:.1f}"


def format_markdown(table: Mapping[str, Any], out_dir: Path) -> str:
    rows, made = table["rows"], table["made_by"]
    budget, seeds = table["budget"], table["seeds"]
    lines = [
        f"# Table I, reproduced: `{budget}` budget, {seeds} seed{'s' if seeds != 1 else ''}",
        "",
        "Normalized score (1.0 = D4RL's expert), ours as mean ± standard error (between seeds "
        "when there are several, else over episodes), the paper's Table I beside it. Every "
        "number is a run of vdiff; a cell we did not run says so.",
        "",
        "| maze | " + " | ".join(c.heading for c in COLUMNS) + " |",
        "|---|" + "---|" * len(COLUMNS),
    ]
    by_key = {(r["maze"], r["column"]): r for r in rows}
    for maze in table["mazes"]:
        cells = []
        for c in COLUMNS:
            r = by_key[(maze, c.key)]
            paper = "—" if r["paper"] is None else f"{r['paper']:.3f}"
            cells.append(f"{_cell_text(r)} (paper {paper})")
        lines.append(f"| {MAZE_LABELS[maze]} | " + " | ".join(cells) + " |")
    avg = {r["column"]: r for r in table.get("average", ())}
    if avg:
        cells = []
        for c in COLUMNS:
            r = avg[c.key]
            paper = "—" if r["paper"] is None else f"{r['paper']:.3f}"
            text = (f"{r['score_mean']:.3f} ± {r['score_se']:.3f}" if "score_mean" in r
                    else r["status"])
            cells.append(f"{text} (paper {paper})")
        lines.append("| Single-task Avg | " + " | ".join(cells) + " |")
    lines += [
        "", "## Every column", "",
        "| maze | column | ours | paper | seeds | episodes / seed | budget | knows | "
        "train steps | train min | eval min | commit | records |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        paper = "—" if r["paper"] is None else f"{r['paper']:.3f}"
        if "score_mean" not in r:
            status = r["status"].split(" (")[0][:100]  # the full one is in table.json
            lines.append(f"| {r['maze']} | {r['label']} | {status} | {paper} | 0 of "
                         f"{r['seeds']} | | | | | | | | |")
            continue
        links = ", ".join(f"[seed{s['seed']}]({os.path.relpath(p, out_dir)})"
                          for s, p in zip(r["per_seed"], r["records"], strict=True))
        lines.append(
            f"| {r['maze']} | {r['label']} | {_cell_text(r)} (SE over {r['se_over']}) | {paper} | "
            f"{r['seeds_done']} of {r['seeds']} | {', '.join(map(str, r['episodes_per_seed']))} | "
            f"{', '.join(r['budget'])} | {', '.join(r['knowledge'])} | "
            f"{', '.join(sorted({str(s) for s in r['checkpoint_steps'] if s is not None}))} | "
            f"{_minutes(r['train_seconds'])} | {_minutes(r['eval_seconds'])} | "
            f"{', '.join(r['commits'])} | {links} |")
    lines += [
        "",
        "- \"knows\": what a column's planner uses beyond the dataset and the goal: "
        "`simulator` (†: it plans on the true MuJoCo simulator), `dynamics+map` (a "
        "hand-written copy of the point mass's equations and the wall map), `none`.",
        "- MPPI plans on the true simulator; CQL and IQL are d3rlpy on our generated datasets. "
        "VD eta=0.5 is the VD eta=0 model sampled with eta=0.5 (eta is read by the sampler "
        "only). VD+MPPI+Replan is the VD eta=0 model under the paper's procedure (the `paper` "
        "preset, conf/planner/paper.yaml: 16 candidates rolled out H-1 steps in the "
        "simulator, weights exp(normalized score / 4), their weighted mean followed, "
        "anchored replanning every H/4 steps while t < H), so it is marked † as the paper's "
        "MPPI is. VD+MPPI (dynamics+map) is ours, not the paper's: the `mppi` preset "
        "(conf/planner/mppi.yaml: 16 candidates arriving on rows (1, 3/4, 1/2, 1/4) x (H-1), "
        "scored on the point mass's equations and the wall map, the best followed, receding "
        "replanning).",
        "- Train and eval minutes are wall time summed over seeds, on whatever machine ran them "
        "(training: Lightning's Timer / d3rlpy's clock; MPPI has no training). The columns "
        "that evaluate the VD eta=0 model have no training time of their own.",
        *([f"- Where our numbers differ from the paper's, and what we believe causes it: "
           f"[{NOTES.name}]({os.path.relpath(NOTES, out_dir)})."]
          if budget == "cpu" and NOTES.is_file() else []),
        f"- Records: `{table['records_dir']}` (one JSON per cell: config, commit, seeds, "
        f"every episode's return); released models: `{table['releases_dir']}`.",
        f"- Made by `{made['command']}` at commit {_short(made['commit'])}; "
        f"this invocation took {made['wall_seconds'] / 60:.1f} minutes.",
    ]
    return "\n".join(lines) + "\n"


CSV_FIELDS = ("maze", "column", "label", "score_mean", "score_se", "se_over", "paper",
              "seeds_done", "seeds", "episodes_per_seed", "budget", "privileged", "knowledge", "status",
              "train_seconds", "eval_seconds", "commits", "records")


def format_csv(rows: Sequence[Mapping[str, Any]]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CSV_FIELDS, lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: (";".join(map(str, v)) if isinstance(v, list) else v)
                         for k, v in r.items() if k in CSV_FIELDS})
    return buf.getvalue()


#: The paper's "Single-task Avg" row (Table I); VD+MPPI+Replan has no Large score there.
PAPER_AVERAGE = {"mppi": 0.162, "cql": 0.077, "iql": 0.470, "diffuser": 1.195, "vd": 1.272,
                 "vd_eta05": 1.257}


def average_row(column: Column, rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The mean over the mazes of one column's cells, with SE sqrt(sum SE^2) / n (the
    mazes are independent runs); filled only when every maze has the column."""
    row: dict[str, Any] = {"maze": "avg", "column": column.key, "label": column.label,
                           "paper": PAPER_AVERAGE.get(column.key), "mazes": [r["maze"] for r in rows]}
    if not rows or any("score_mean" not in r for r in rows):
        missing = [r["maze"] for r in rows if "score_mean" not in r]
        row["status"] = f"needs {', '.join(missing)}" if missing else "not run"
        return row
    n = len(rows)
    row.update({
        "status": "ok" if all(r["status"] == "ok" for r in rows) else "partial seeds",
        "score_mean": sum(r["score_mean"] for r in rows) / n,
        "score_se": math.sqrt(sum(r["score_se"] ** 2 for r in rows)) / n,
        "se_over": "mazes",
    })
    return row


def build_table(cells: Sequence[Cell], mazes: Sequence[str], opts: Options, command: str,
                wall_seconds: float) -> dict[str, Any]:
    """The table as data: a row per (maze, column), the average over mazes, and each cell's
    record file. Only ``made_by`` depends on the invocation: the rest is a function of the
    records."""
    from vdiff.provenance import git_commit

    rows = []
    for maze in mazes:
        for column in COLUMNS:
            mine = [c for c in cells if c.maze == maze and c.column.key == column.key]
            rows.append(summarize_column(maze, column, mine, opts.seeds))
    averages = [average_row(c, [r for r in rows if r["column"] == c.key]) for c in COLUMNS]
    return {
        "budget": opts.budget, "seeds": opts.seeds, "mazes": list(mazes),
        "overrides": list(opts.overrides), "baseline_overrides": list(opts.baseline_overrides),
        "records_dir": str(opts.records_dir), "releases_dir": str(opts.releases_dir),
        "rows": rows, "average": averages,
        "cells": [{"column": c.column.key, "maze": c.maze, "seed": c.seed,
                   "status": c.status, "record": str(c.cache) if c.record else None}
                  for c in cells],
        "made_by": {"command": command, "commit": git_commit(),
                    "wall_seconds": round(wall_seconds, 1)},
    }


def write_table(table: Mapping[str, Any], out_dir: Path) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    texts = (format_markdown(table, out_dir), format_csv(table["rows"]),
             json.dumps(table, indent=2) + "\n")
    paths = [out_dir / name for name in TABLE_FILES]
    for path, text in zip(paths, texts, strict=True):
        write_text_atomic(path, text)
    return paths


# hand-written, about the committed `cpu` table: why our numbers differ from the paper's
NOTES = Path(__file__).resolve().parents[1] / "results" / "table_notes.md"


def default_out_dir(budget: str) -> Path:
    """``results/`` for the committed `cpu` table, ``results/<budget>/`` for the others."""
    return Path("results") if budget == "cpu" else Path("results") / budget


def reproduce_table(mazes: Sequence[str] = MAZE_NAMES, columns: Sequence[str] = COLUMN_KEYS,
                    opts: Options | None = None, out_dir: str | Path | None = None,
                    force: bool = False, run: bool = True, command: str = "") -> dict[str, Any]:
    """Fill every cell of ``columns`` x ``mazes`` x seeds (from the cache where it can) and
    write the table of all columns and mazes: the cells not asked for come from the cache
    or say "not run", so tables built maze by maze add up. ``run=False`` trains and
    evaluates nothing."""
    opts = opts or Options()
    unknown = sorted(set(columns) - set(COLUMN_KEYS)) + sorted(set(mazes) - set(MAZE_NAMES))
    if unknown:
        raise ConfigError(f"{unknown[0]}: not a column {COLUMN_KEYS} or maze {MAZE_NAMES}")
    if opts.seeds < 1:
        raise ConfigError(f"seeds: must be >= 1, got {opts.seeds}")
    start = time.perf_counter()
    cells = resolve_cells(MAZE_NAMES, COLUMN_KEYS, opts)  # every config checked before any work
    wanted = [c for c in cells if c.column.key in columns and c.maze in mazes]
    if run:
        require_gpu(opts.budget)
        if any(cached_record(c) is None for c in wanted):
            _ensure_datasets(wanted)
    out = Path(out_dir) if out_dir is not None else default_out_dir(opts.budget)

    def table() -> dict[str, Any]:
        return build_table(cells, MAZE_NAMES, opts, command, time.perf_counter() - start)

    for cell in wanted + [c for c in cells if c not in wanted]:
        asked = cell in wanted
        obtain(cell, force=force and asked, opts=opts, run=run and asked)
        if cell.record is not None:
            log.info("%s: %s, score %.3f ± %.3f", cell.name, cell.status,
                     cell.record["score_mean"], cell.record["score_se"])
        if cell.status == "done":  # a long table shows its progress
            write_table(table(), out)
    for cell in cells:  # a column not asked for may have been made as a dependency since
        if cell.record is None and (record := cached_record(cell)) is not None:
            cell.record = record
        if cell.record is not None:  # the written table is a function of the records alone
            cell.status = "recorded"
    result = table()
    write_table(result, out)
    return result


# ----------------------------------------------------------------------------- CLI


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("reproduce-table", help="train and evaluate every column of Table I",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("overrides", nargs="*", help="key=value for the diffusion columns' runs "
                   "(e.g. eval.final_episodes=50); baseline.KEY=VALUE for MPPI / CQL / IQL")
    p.add_argument("--mazes", nargs="+", default=list(MAZE_NAMES),
                   help="mazes (space or comma separated; default all three)")
    p.add_argument("--columns", nargs="+", default=None,
                   help=f"columns to run (default all): {', '.join(COLUMN_KEYS)}")
    p.add_argument("--budget", default="cpu", help="smoke | cpu | paper | gpu (conf/budget/)")
    p.add_argument("--seeds", type=int, default=3, help="seeds 0 .. N-1 of every column")
    p.add_argument("--run-dir", default="runs", dest="run_dir")
    p.add_argument("--records-dir", default=str(RECORDS), dest="records_dir",
                   help="the result records the table is built from (committed)")
    p.add_argument("--releases-dir", default=str(RELEASES), dest="releases_dir",
                   help="the released models (committed)")
    p.add_argument("--from-released", action="store_true", dest="from_released",
                   help="train nothing: evaluate every recorded cell's released model again "
                        "and compare with its record (table in <run-dir>/released/)")
    p.add_argument("--out-dir", default=None, dest="out_dir",
                   help="where table.md/csv/json go (default results/, results/<budget>/ "
                        "for budgets other than cpu)")
    p.add_argument("--force", action="store_true",
                   help="evaluate again whatever is cached (finished trainings are kept)")
    p.add_argument("--table-only", action="store_true", dest="table_only",
                   help="train and evaluate nothing: the table from what is there")
    p.add_argument("--dry-run", action="store_true", dest="dry_run",
                   help="print what each cell would do, write nothing")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_cmd)


def _split(values: Sequence[str]) -> list[str]:
    return [v for item in values for v in item.replace(",", " ").split()]


def _cmd(args: argparse.Namespace) -> int:
    overrides = [o for o in args.overrides if not o.startswith("baseline.")]
    baseline = [o.removeprefix("baseline.") for o in args.overrides if o.startswith("baseline.")]
    opts = Options(budget=args.budget, seeds=args.seeds, run_dir=args.run_dir,
                   records_dir=args.records_dir, releases_dir=args.releases_dir,
                   overrides=tuple(overrides), baseline_overrides=tuple(baseline),
                   progress=not args.quiet)
    mazes = _split(args.mazes)
    columns = _split(args.columns) if args.columns else list(COLUMN_KEYS)
    unknown = sorted(set(columns) - set(COLUMN_KEYS)) + sorted(set(mazes) - set(MAZE_NAMES))
    if unknown:
        raise ConfigError(f"{unknown[0]}: not a column ({', '.join(COLUMN_KEYS)}) or maze "
                          f"({', '.join(MAZE_NAMES)})")
    if args.dry_run:
        return _dry_run(mazes, columns, opts, args.force)
    command = "vdiff " + " ".join(sys.argv[1:])
    if args.from_released:
        table = from_released(mazes, columns, opts, out_dir=args.out_dir, command=command,
                              include_mppi=bool(args.columns) and "mppi" in columns)
        for row in table["checks"]:
            if "now" in row:
                print(f"{row['cell']}: {row['status']} (recorded {row['recorded']:.3f} ± "
                      f"{row['recorded_se']:.3f}, now {row['now']:.3f}; "
                      f"{row['episodes_changed']} episodes changed)")
            else:
                print(f"{row['cell']}: {row['status']}")
        return 1 if any(r["status"] == "differs" for r in table["checks"]) else 0
    table = reproduce_table(mazes, columns, opts, out_dir=args.out_dir, force=args.force,
                            run=not args.table_only, command=command)
    out = Path(args.out_dir) if args.out_dir else default_out_dir(opts.budget)
    print(format_markdown(table, out).split("\n## ")[0].rstrip())
    print(f"\nwritten: {', '.join(str(out / n) for n in TABLE_FILES)}")
    failed = [c for c in table["cells"] if str(c.get("status", "")).startswith("failed")]
    return 1 if failed else 0


# ----------------------------------------------------------------------------- released


def from_released(mazes: Sequence[str], columns: Sequence[str], opts: Options,
                  out_dir: str | Path | None = None, command: str = "",
                  include_mppi: bool = False) -> dict[str, Any]:
    """Evaluate the released model of every recorded cell again, with the record's own
    settings (evaluation seed, episodes, planner), and compare with the record: the same
    returns on the machine that recorded them, within the cell's SE elsewhere. Nothing
    trains. MPPI has no model (it plans on the simulator): ``include_mppi`` runs it again.
    New records go to ``<run_dir>/released/records``, their table to ``out_dir`` (default
    ``<run_dir>/released``); the committed records are only read."""
    start = time.perf_counter()
    cells = resolve_cells(mazes, columns, opts)
    check = Path(opts.run_dir) / "released"
    checks: list[dict[str, Any]] = []
    for cell in cells:
        recorded = cached_record(cell)
        row: dict[str, Any] = {"cell": cell.name}
        model = None if cell.column.baseline == "mppi" else cell.release
        if recorded is None:
            row["status"] = "no record"
        elif cell.column.baseline == "mppi" and not include_mppi:
            row["status"] = "no model (plans on the simulator; --columns mppi runs it again)"
        elif model is not None and not model.is_file():
            row["status"] = f"no released model ({model})"
        else:
            if model is not None and recorded.get("model_sha256") not in (None, _sha(model)):
                log.warning("%s: %s is not the file the record was made with", cell.name, model)
            data = evaluate_model(cell, model) if model is not None else evaluate_model(
                cell, Path("simulator"))
            cell.cache = check / "records" / cell.cache.relative_to(opts.records_dir)
            fresh = make_record(cell, data, source=str(model or "simulator"))
            _keep(cell, fresh, "re-evaluated")
            row.update(compare_records(recorded, fresh))
        checks.append(row)
        log.info("%s: %s", cell.name, row["status"])
    table = build_table(cells, MAZE_NAMES, opts, command, time.perf_counter() - start)
    table["checks"] = checks
    write_table(table, Path(out_dir) if out_dir is not None else check)
    return table


def _sha(path: Path) -> str:
    from vdiff.release import sha256

    return sha256(path)


def compare_records(recorded: Mapping[str, Any], fresh: Mapping[str, Any]) -> dict[str, Any]:
    """How a re-evaluation agrees with its record: ``identical`` (every return), ``within
    SE`` (the score moved by at most the record's SE) or ``differs``."""
    same = list(recorded["returns"]) == list(fresh["returns"])
    delta = float(fresh["score_mean"]) - float(recorded["score_mean"])
    status = "identical" if same else ("within SE" if abs(delta) <= recorded["score_se"]
                                       else "differs")
    changed = sum(a != b for a, b in zip(recorded["returns"], fresh["returns"], strict=False))
    return {"status": status, "recorded": recorded["score_mean"], "recorded_se":
            recorded["score_se"], "now": fresh["score_mean"], "delta": delta,
            "episodes_changed": changed, "recorded_host": recorded.get("host")}


# ----------------------------------------------------------------------------- dry run


Estimate = tuple[float | None, float | None]  # (training, evaluation) minutes; None: unknown


def _plan(cell: Cell, opts: Options, force: bool, cost: Costs) -> tuple[str, Estimate]:
    """What ``obtain`` would do for the cell, in words, and its estimated minutes; nothing
    is written."""
    if not force and cached_record(cell) is not None:
        return "cached" + (" (model released)" if cell.release and cell.release.is_file()
                           else ""), (0.0, 0.0)
    if not force and adoptable(cell) is not None:
        return f"adopt {cell.folder / 'eval.json'}", (0.0, 0.0)
    evaluation = cost.eval_minutes(cell)
    if cell.column.depends:
        dependency = _dependency(cell, opts)
        text, (training, _) = _plan(dependency, opts, False, cost)
        if text.startswith(("cached", "adopt")):
            training = 0.0
        # the dependency's own evaluation is its own cell's estimate
        return (f"evaluate with {' '.join(cell.column.evaluate)} after "
                f"{dependency.column.key}: {text}"), (training, evaluation)
    busy = _writer_elsewhere(cell.folder)
    if busy:
        return f"running elsewhere ({busy})", (None, evaluation)
    trained_here = cell.checkpoint is not None and cell.checkpoint.is_file()
    if not trained_here and usable_release(cell) is not None:
        return f"released: evaluate {cell.release}", (0.0, evaluation)
    if cell.column.baseline == "mppi":
        return f"to run in {cell.folder} (no training)", (0.0, evaluation)
    if trained_here:
        from vdiff.checkpoints import load_checkpoint_dict

        done = load_checkpoint_dict(cell.checkpoint).get(
            "step" if cell.column.is_baseline else "global_step") or 0
        total = cell.cfg.train.steps if cell.column.is_baseline else cell.cfg.train.max_steps
        if done >= total:
            return f"trained in {cell.folder} (step {done}): evaluate", (0.0, evaluation)
        minutes = cost.train_minutes(cell)
        return (f"to resume in {cell.folder} from step {done} of {total}",
                (None if minutes is None else minutes * (total - done) / total, evaluation))
    return f"to train in {cell.folder}", (cost.train_minutes(cell), evaluation)


class Costs:
    """Estimated minutes per cell: training from the measured step cost of the cell's model
    on this machine (diffusion columns; a few timed steps, once per model) or from the
    records of the same column and budget (CQL / IQL: seconds per step), evaluation from
    those records' wall times."""

    def __init__(self, opts: Options) -> None:
        self.opts = opts
        self._steps: dict[str, float] = {}
        self._records: list[dict[str, Any]] = [
            r for path in sorted(Path(opts.records_dir, opts.budget).rglob("seed*.json"))
            if (r := _read_json(path)) is not None]

    def _similar(self, cell: Cell) -> list[dict[str, Any]]:
        same = [r for r in self._records if r.get("column") == cell.column.key]
        return [r for r in same if r.get("maze") == cell.maze] or same

    def eval_minutes(self, cell: Cell) -> float | None:
        seconds = [r["eval_seconds"] for r in self._similar(cell) if r.get("eval_seconds")]
        return sum(seconds) / len(seconds) / 60 if seconds else None

    def train_minutes(self, cell: Cell) -> float | None:
        if cell.column.baseline == "mppi":
            return 0.0
        if cell.column.is_baseline:
            rates = [r["train_seconds"] / r["train_steps"] for r in self._similar(cell)
                     if r.get("train_seconds") and r.get("train_steps")]
            return cell.cfg.train.steps * sum(rates) / len(rates) / 60 if rates else None
        from vdiff.training.steptime import measure_step_seconds

        key = config_hash({k: v for k, v in cell.config.items() if k in ("model", "maze", "train")})
        if key not in self._steps:
            self._steps[key] = measure_step_seconds(cell.cfg)
        return cell.cfg.train.max_steps * self._steps[key] / 60


def _dry_run(mazes: Sequence[str], columns: Sequence[str], opts: Options, force: bool) -> int:
    require_gpu(opts.budget)
    cost = Costs(opts)
    total, unknown = 0.0, 0

    def minutes(value: float | None) -> str:
        return "?" if value is None else f"~{value:.0f}"

    counted: set[Path] = set()  # a training several columns evaluate is counted once
    for cell in resolve_cells(mazes, columns, opts):
        text, (training, evaluation) = _plan(cell, opts, force, cost)
        if training and cell.folder in counted:
            training = 0.0
        elif training:
            counted.add(cell.folder)
        unknown += (training is None) + (evaluation is None)
        total += (training or 0.0) + (evaluation or 0.0)
        print(f"{cell.name}: {text}  [train {minutes(training)} min, eval "
              f"{minutes(evaluation)} min; config {cell.config_hash[:12]}]")
    print(f"total: ~{total:.0f} min on this machine (training from the step cost measured now"
          f"{', on a busy machine' if os.getloadavg()[0] > 1.0 else ''}; evaluation from the "
          f"records)" + (f", plus {unknown} estimates unknown (no record of their column yet)"
                         if unknown else ""))
    return 0
