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

Each finished cell is cached in ``<run_dir>/table/<budget>/<maze>/<column>/seed<k>.json``
with the sha256 of its resolved config (``config_hash``) and the commit that made it. A
cell whose cache has the same hash is served from it; failing that, an ``eval.json`` that a
finished run already left in its folder (``vdiff train``, ``vdiff baseline``) is adopted
when its config resolves the same. The hash leaves out what only says where or how fast a
run goes (``MACHINE_KEYS``): folders, progress bars, thread counts, device, logging and
checkpoint intervals. Results from another commit are reused and their commit is shown;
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
import os
import socket
import sys
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from vdiff.baselines.run import PAPER_SCORES
from vdiff.config.schema import MAZE_NAMES, ConfigError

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

    @property
    def is_baseline(self) -> bool:
        return self.baseline is not None


#: The columns in the paper's order (SPEC.md section 4). Paper scores of the diffusion
#: columns are from the paper's Table I; the baselines' live in vdiff.baselines.run.
COLUMNS: tuple[Column, ...] = (
    Column("mppi", "MPPI", PAPER_SCORES["mppi"], baseline="mppi"),
    Column("cql", "CQL", PAPER_SCORES["cql"], baseline="cql"),
    Column("iql", "IQL", PAPER_SCORES["iql"], baseline="iql"),
    Column("diffuser", "Diffuser", {"umaze": 1.139, "medium": 1.215, "large": 1.230},
           train=("variant=diffuser",)),
    Column("vd", "VD eta=0", {"umaze": 1.341, "medium": 1.232, "large": 1.244},
           train=("variant=vd",)),
    Column("vd_eta05", "VD eta=0.5", {"umaze": 1.355, "medium": 1.322, "large": 1.094},
           train=("variant=vd",), evaluate=("diffusion.eta=0.5",), depends="vd"),
    Column("vd_mppi", "VD+MPPI+Replan", {"umaze": 1.379, "medium": 1.391, "large": None},
           train=("variant=vd",), evaluate=("planner=mppi",), depends="vd"),
)
COLUMN_KEYS = tuple(c.key for c in COLUMNS)
_BY_KEY = {c.key: c for c in COLUMNS}

#: Keys that say where or how fast a run goes, not what it computes: left out of the hash.
MACHINE_KEYS = {
    "planner": ("run_dir", "resume", "train.progress", "train.num_threads", "train.log_every",
                "train.ckpt_every", "data.num_workers", "eval.figure"),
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


@dataclasses.dataclass
class Options:
    budget: str = "cpu"
    seeds: int = 3
    run_dir: str = "runs"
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
    cache: Path
    evaluated: Any = None  # RunConfig the dependency's checkpoint is evaluated with
    status: str = "pending"
    record: dict[str, Any] | None = None

    @property
    def name(self) -> str:
        return f"{self.column.key} {self.maze} seed{self.seed}"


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


def _differences(a: Any, b: Any, prefix: str = "") -> list[str]:
    """Dotted keys whose values differ between two nested dicts."""
    if isinstance(a, dict) and isinstance(b, dict):
        out: list[str] = []
        for key in sorted(set(a) | set(b)):
            out += _differences(a.get(key), b.get(key), f"{prefix}{key}.")
        return out
    return [] if a == b else [prefix.rstrip(".")]


def baseline_budget(budget: str) -> tuple[str, tuple[str, ...]]:
    """(the baselines' budget, extra overrides) for a planners' budget name."""
    return BASELINE_BUDGETS.get(budget, (budget, ()))


def resolve_cell(column: Column, maze: str, seed: int, opts: Options) -> Cell:
    """The cell's resolved config (ConfigError, one line, on a bad override)."""
    cache = Path(opts.run_dir) / "table" / opts.budget / maze / column.key / f"seed{seed}.json"
    if column.is_baseline:
        from vdiff.baselines.config import baseline_config_to_dict, load_baseline_config
        from vdiff.baselines.run import run_dir

        budget, extra = baseline_budget(opts.budget)
        quiet = () if opts.progress else ("train.progress=false", "eval.progress=false")
        cfg = load_baseline_config(column.baseline, maze, [
            f"budget={budget}", f"seed={seed}", f"run_dir={opts.run_dir}", *extra, *quiet,
            *opts.baseline_overrides])
        config = comparable(baseline_config_to_dict(cfg), "baseline")
        return Cell(column, maze, seed, cfg, config, config_hash(config), run_dir(cfg), cache)
    from vdiff.config import config_to_dict, load_config

    overrides = [f"maze={maze}", f"budget={opts.budget}", *column.train, f"seed={seed}",
                 f"run_dir={opts.run_dir}", "resume=true",
                 *(() if opts.progress else ("train.progress=false",)), *opts.overrides]
    cfg = load_config(overrides)
    evaluated = load_config([*overrides, *column.evaluate]) if column.evaluate else None
    if evaluated is not None:
        from vdiff.training.sweep import training_hash

        if training_hash(evaluated) != training_hash(cfg):  # e.g. eta with vlb_term on
            column = dataclasses.replace(column, train=(*column.train, *column.evaluate),
                                         evaluate=(), depends=None)
            return resolve_cell(column, maze, seed, opts)
    config = comparable(config_to_dict(evaluated or cfg), "planner")
    return Cell(column, maze, seed, cfg, config, config_hash(config),
                Path(cfg.run_dir) / cfg.run_name, cache, evaluated=evaluated)


def resolve_cells(mazes: Sequence[str], columns: Sequence[str], opts: Options) -> list[Cell]:
    return [resolve_cell(_BY_KEY[c], maze, seed, opts)
            for maze in mazes for c in columns for seed in range(opts.seeds)]


# ----------------------------------------------------------------------------- records


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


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
        from vdiff.training.checkpoint import load_checkpoint_dict

        for key, state in load_checkpoint_dict(ckpt).get("callbacks", {}).items():
            if key.startswith("Timer") and "time_elapsed" in state:
                return round(float(state["time_elapsed"].get("train", 0.0)), 1)
    lines = (folder / "eval_history.jsonl").read_text().splitlines() \
        if (folder / "eval_history.jsonl").is_file() else []
    return json.loads(lines[-1]).get("train_seconds") if lines else None


def make_record(cell: Cell, data: Mapping[str, Any], source: str) -> dict[str, Any]:
    """The cached form of one evaluation (an EvalReport JSON) of a cell."""
    cfg = cell.cfg
    budget = cfg.budget if cell.column.is_baseline else cfg.budget.name
    if cell.column.is_baseline:
        train_seconds = data.get("train_wall_seconds")
    else:  # an evaluation of another column's training has no training time of its own
        train_seconds = None if cell.column.depends else _train_seconds(cell.folder)
    keys = ("score_mean", "score_se", "return_mean", "return_se", "success_rate", "episodes",
            "returns", "privileged", "planner", "checkpoint_step", "train_steps",
            "train_finished", "decisions_per_second", "commit", "eval_seed")
    return {
        "column": cell.column.key, "label": cell.column.label, "maze": cell.maze,
        "seed": cell.seed, "budget": budget, "config_hash": cell.config_hash,
        **{k: data.get(k) for k in keys},
        "train_seconds": train_seconds, "eval_seconds": data.get("wall_seconds"),
        "run_folder": str(cell.folder), "config_path": str(cell.folder / "config.yaml"),
        "source": source, "config": cell.config,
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

    def training(config: Mapping[str, Any]) -> dict[str, Any]:
        return {k: v for k, v in comparable(config, "planner").items() if k != "eval"}

    stored = omit_neutral(OmegaConf.to_container(OmegaConf.load(path)))  # type: ignore[arg-type]
    diff = _differences(training(stored),
                        training(config_to_dict(cell.cfg)))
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


def _evaluate_cell(cell: Cell, dependency: Cell) -> dict[str, Any]:
    """The dependency's trained checkpoint evaluated with the column's overrides (planner,
    eta), on the GPU when there is one (sampling K candidates per replan is nearly all of
    the cost of MPPI)."""
    import torch

    from vdiff.training.evaluate import evaluate_system
    from vdiff.training.loading import load_system, with_eta

    obtain(dependency, force=False)
    if dependency.record is None:
        raise CellBusy(f"needs {dependency.name}: {dependency.status}")
    c = cell.evaluated
    path = cell.folder / "checkpoints" / "last.ckpt"
    device = "cuda" if torch.cuda.is_available() else "cpu"
    log.info("%s: evaluating %s with %s on %s", cell.name, path,
             " ".join(cell.column.evaluate), device)
    system = load_system(path).to(device)
    if system.cfg.diffusion.eta != c.diffusion.eta:
        with_eta(system, c.diffusion.eta)
    report = evaluate_system(system, episodes=c.eval.final_episodes, seed=c.eval.seed,
                             task=c.maze.task, progress=c.train.progress, eval_cfg=c.eval)
    data = {**report.to_json(), "checkpoint": str(path), "device": device,
            "checkpoint_step": system.checkpoint_meta.get("global_step"),
            "checkpoint_commit": system.checkpoint_meta.get("commit")}
    return make_record(cell, data, source=str(cell.cache))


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
            return _keep(cell, record, "adopted")
        try:
            if cell.column.depends:
                record = _evaluate_cell(cell, _dependency(cell, opts or Options()))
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
        return _keep(cell, record, "done")


def _keep(cell: Cell, record: dict[str, Any] | None, status: str) -> Cell:
    """Cache a new record in the cell (None: the cell stays "not run")."""
    if record is None:
        cell.status = "not run"
        return cell
    _write_atomic(cell.cache, json.dumps(record, indent=2) + "\n")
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

    done = [c.record for c in cells if c.record is not None]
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
        "configs": [r["config_path"] for r in done],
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
    rows = table["rows"]
    budget, seeds = table["budget"], table["seeds"]
    lines = [
        f"# Table I, reproduced: `{budget}` budget, {seeds} seed{'s' if seeds != 1 else ''}",
        "",
        "Normalized score (1.0 = D4RL's expert), ours as mean ± standard error (between seeds "
        "when there are several, else over episodes), the paper's Table I beside it. Every "
        "number is a run of vdiff; a cell we did not run says so.",
        "",
        "| maze | " + " | ".join(c.label for c in COLUMNS) + " |",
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
    lines += [
        "", "## Every column", "",
        "| maze | column | ours | paper | seeds | episodes / seed | budget | true dynamics | "
        "train steps | train min | eval min | commit | configs |",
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
                          for s, p in zip(r["per_seed"], r["configs"], strict=True))
        lines.append(
            f"| {r['maze']} | {r['label']} | {_cell_text(r)} (SE over {r['se_over']}) | {paper} | "
            f"{r['seeds_done']} of {r['seeds']} | {', '.join(map(str, r['episodes_per_seed']))} | "
            f"{', '.join(r['budget'])} | {'yes' if r['privileged'] else 'no'} | "
            f"{', '.join(sorted({str(s) for s in r['checkpoint_steps'] if s is not None}))} | "
            f"{_minutes(r['train_seconds'])} | {_minutes(r['eval_seconds'])} | "
            f"{', '.join(r['commits'])} | {links} |")
    lines += [
        "",
        "- MPPI plans on the true simulator (privileged); CQL and IQL are d3rlpy on our "
        "generated datasets. VD eta=0.5 is the VD eta=0 checkpoint sampled with eta=0.5 (eta "
        "is read by the sampler only; its config link is the training's, eta=0). "
        "VD+MPPI+Replan is the VD eta=0 checkpoint under the `mppi` preset "
        "(conf/planner/mppi.yaml: 16 candidates arriving on rows (1, 3/4, 1/2, 1/4) x (H-1), "
        "scored on a hand-written copy of the simulator, the point mass's equations and the "
        "wall map (it knows dynamics+map, which Diffuser, CQL and IQL never get), receding "
        "replanning); the paper scored candidates in the simulator (our `paper` preset).",
        "- Train and eval minutes are wall time summed over seeds, on whatever machine ran them "
        "(training: Lightning's Timer / d3rlpy's clock; MPPI has no training). VD eta=0.5's "
        "and VD+MPPI's training is VD eta=0's.",
        *([f"- Where our numbers differ from the paper's, and what we believe causes it: "
           f"[{NOTES.name}]({os.path.relpath(NOTES, out_dir)})."]
          if budget == "cpu" and NOTES.is_file() else []),
        f"- Made by `{table['command']}` at commit {_short(table['commit'])}; "
        f"this invocation took {table['wall_seconds'] / 60:.1f} minutes. Cached cells: "
        f"`{table['cache_dir']}`.",
    ]
    return "\n".join(lines) + "\n"


CSV_FIELDS = ("maze", "column", "label", "score_mean", "score_se", "se_over", "paper",
              "seeds_done", "seeds", "episodes_per_seed", "budget", "privileged", "status",
              "train_seconds", "eval_seconds", "commits", "configs")


def format_csv(rows: Sequence[Mapping[str, Any]]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CSV_FIELDS, lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: (";".join(map(str, v)) if isinstance(v, list) else v)
                         for k, v in r.items() if k in CSV_FIELDS})
    return buf.getvalue()


def build_table(cells: Sequence[Cell], mazes: Sequence[str], opts: Options, command: str,
                wall_seconds: float) -> dict[str, Any]:
    from vdiff.training.checkpoint import git_commit

    rows = []
    for maze in mazes:
        for column in COLUMNS:
            mine = [c for c in cells if c.maze == maze and c.column.key == column.key]
            rows.append(summarize_column(maze, column, mine, opts.seeds))
    return {
        "budget": opts.budget, "seeds": opts.seeds, "mazes": list(mazes),
        "overrides": list(opts.overrides), "baseline_overrides": list(opts.baseline_overrides),
        "command": command, "commit": git_commit(), "wall_seconds": round(wall_seconds, 1),
        "cache_dir": str(Path(opts.run_dir) / "table" / opts.budget),
        "rows": rows, "cells": [c.record or {"column": c.column.key, "maze": c.maze,
                                             "seed": c.seed, "status": c.status}
                                for c in cells],
    }


def write_table(table: Mapping[str, Any], out_dir: Path) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    texts = (format_markdown(table, out_dir), format_csv(table["rows"]),
             json.dumps(table, indent=2) + "\n")
    paths = [out_dir / name for name in TABLE_FILES]
    for path, text in zip(paths, texts, strict=True):
        _write_atomic(path, text)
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
            cell.record, cell.status = record, "cached"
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
    p.add_argument("--columns", nargs="+", default=list(COLUMN_KEYS),
                   help=f"columns to run (default all): {', '.join(COLUMN_KEYS)}")
    p.add_argument("--budget", default="cpu", help="smoke | cpu | paper | gpu (conf/budget/)")
    p.add_argument("--seeds", type=int, default=3, help="seeds 0 .. N-1 of every column")
    p.add_argument("--run-dir", default="runs", dest="run_dir")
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
                   overrides=tuple(overrides), baseline_overrides=tuple(baseline),
                   progress=not args.quiet)
    mazes, columns = _split(args.mazes), _split(args.columns)
    if args.dry_run:
        return _dry_run(mazes, columns, opts, args.force)
    command = "vdiff " + " ".join(sys.argv[1:])
    table = reproduce_table(mazes, columns, opts, out_dir=args.out_dir, force=args.force,
                            run=not args.table_only, command=command)
    out = Path(args.out_dir) if args.out_dir else default_out_dir(opts.budget)
    print(format_markdown(table, out).split("\n## ")[0].rstrip())
    print(f"\nwritten: {', '.join(str(out / n) for n in TABLE_FILES)}")
    failed = [c for c in table["cells"] if str(c.get("status", "")).startswith("failed")]
    return 1 if failed else 0


def _plan(cell: Cell, opts: Options, force: bool) -> str:
    """What ``obtain`` would do for the cell, in words (nothing is written)."""
    if not force and cached_record(cell) is not None:
        return "cached"
    if not force and adoptable(cell) is not None:
        return f"adopt {cell.folder / 'eval.json'}"
    if cell.column.depends:
        dependency = _dependency(cell, opts)
        return (f"evaluate {cell.folder} with {' '.join(cell.column.evaluate)} after "
                f"{dependency.column.key}: {_plan(dependency, opts, False)}")
    busy = _writer_elsewhere(cell.folder)
    return f"running elsewhere ({busy})" if busy else f"run in {cell.folder}"


def _dry_run(mazes: Sequence[str], columns: Sequence[str], opts: Options, force: bool) -> int:
    require_gpu(opts.budget)
    for cell in resolve_cells(mazes, columns, opts):
        print(f"{cell.name}: {_plan(cell, opts, force)}  [config {cell.config_hash[:12]}]")
    return 0
