"""Making cells: train, evaluate or adopt each under its lock, release its model, keep its
record; the whole table (``reproduce_table``). Re-evaluating the released models against
their records: ``reproduce.released``."""

from __future__ import annotations

import contextlib
import json
import logging
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from vdiff.atomic import existing_dir, write_text_atomic
from vdiff.config.choices import Scorer
from vdiff.config.schema import MAZE_NAMES, ConfigError
from vdiff.locks import LockHeld, exclusive
from vdiff.reproduce.cells import (
    BY_KEY,
    COLUMN_KEYS,
    RECORD_VERSION,
    Cell,
    Options,
    _differences,
    comparable,
    config_hash,
    ensure_dynamics,
    resolve_cell,
    resolve_cells,
)
from vdiff.reproduce.format import build_table, default_out_dir, write_table
from vdiff.reproduce.records import (
    adoptable,
    cached_record,
    check_records,
    make_record,
    newer_record,
)

log = logging.getLogger("vdiff.reproduce")


MADE_ELSEWHERE = "being made by another process"


class CellBusy(RuntimeError):
    """Another process is working in the cell's run folder."""




def writer_elsewhere_says(folder: Path) -> str | None:
    """Why another process is writing ``folder``, or None: a live ``vdiff train`` or baseline
    run holds the folder's writer lock (``vdiff.locks``) for as long as it runs."""
    from vdiff.locks import LOCK_NAME, writer_elsewhere

    return f"another process holds {folder / LOCK_NAME}" if writer_elsewhere(folder) else None


def _check_folder(cell: Cell) -> None:
    """Raise CellBusy when another process works in the run folder. A diffusion run's folder
    holding a training of other settings raises ConfigError naming the keys (never
    continued); its evaluation settings may differ: the final evaluation is made again.
    (The baselines' own training refuses a checkpoint of other settings likewise.)"""
    busy = writer_elsewhere_says(cell.folder)
    if busy:
        raise CellBusy(busy)
    path = cell.folder / "config.yaml"
    if cell.column.is_baseline or not path.is_file():
        return
    from omegaconf import OmegaConf

    from vdiff.config.identity import training_config

    stored = OmegaConf.to_container(OmegaConf.load(path))
    diff = _differences(training_config(stored), training_config(cell.cfg))  # type: ignore[arg-type]
    if diff:
        raise ConfigError(f"{cell.folder} holds a training with other settings "
                          f"({', '.join(diff[:6])}): use another run_dir= or delete that folder")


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
    if cell.evaluated is not None and cell.evaluated.eval.planner.scorer.kind == Scorer.learned:
        ensure_dynamics(opts, cell.maze)
        # keyed by the dynamics model's content, which exists only now when it was just trained
        from vdiff.config import config_to_dict

        cell.config = comparable(config_to_dict(cell.evaluated), "planner")
        cell.config_hash = config_hash(cell.config)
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
        from vdiff.baselines.run import evaluate_baseline, prepare, prepare_released

        log.info("%s: evaluating %s", cell.name, model if cell.column.has_model
                 else "MPPI on the simulator")
        prepared = (prepare(cell.cfg, cell.folder) if not cell.column.has_model
                    else prepare_released(cell.cfg, model))
        return evaluate_baseline(cell.cfg, prepared)
    import torch

    from vdiff.evaluation.report import evaluate_planner
    from vdiff.planning.bundle import load_planner

    c = cell.evaluated or cell.cfg
    device = "cuda" if torch.cuda.is_available() else "cpu"
    log.info("%s: evaluating %s%s on %s", cell.name, model,
             f" with {' '.join(cell.evaluate)}" if cell.evaluate else "", device)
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

    return cell.release if release_differs(cell, read_meta(cell.release)) is None else None


def release_differs(cell: Cell, meta: Mapping[str, Any]) -> str | None:
    """What a release's own metadata says differently from the training ``cell`` asks for
    (a release of another maze, network or seed put in its place), or None."""
    from vdiff.config import differences

    if cell.column.is_baseline:
        from vdiff.baselines.config import training_identity

        diff = differences(meta.get("identity") or {},
                           json.loads(json.dumps(training_identity(cell.cfg))))
    else:
        from vdiff.config.identity import training_config

        diff = differences(training_config(meta.get("config") or {}), training_config(cell.cfg))
    if not diff:
        return None
    diff.sort(key=lambda d: "maze" not in d[0])  # the maze first: the likeliest mix-up
    said = ", ".join(f"{key}={a!r} (not {b!r})" for key, a, b in diff[:4])
    return f"its metadata is of another model than {cell.name} asks for: {said}"


def _release(cell: Cell) -> None:
    """Export the checkpoint a training column made here as the cell's release (again
    when the checkpoint has moved on)."""
    ckpt = cell.checkpoint
    if cell.column.depends or ckpt is None or cell.release is None or not ckpt.is_file():
        return
    from vdiff.checkpoints import load_checkpoint_dict
    from vdiff.release import read_meta, release_checkpoint, write_index

    if cell.release.is_file():
        meta = read_meta(cell.release)
        step = load_checkpoint_dict(ckpt).get(
            "step" if cell.column.is_baseline else "global_step")
        if meta.get("step" if cell.column.is_baseline else "global_step") == step:
            return
    meta = release_checkpoint(ckpt, cell.release)
    log.info("%s: released %s (%.1f MB, sha256 %s)", cell.name, cell.release,
             meta["bytes"] / 1e6, meta["sha256"][:12])
    write_index(cell.release.parents[3])  # <releases>/<budget>/<maze>/<column>/seedK


def _baseline_cell(cell: Cell, force: bool) -> dict[str, Any]:
    from vdiff.baselines.run import EVAL_FILE, run_baseline

    _check_folder(cell)
    result = cell.folder / EVAL_FILE
    if force and result.is_file():  # run_baseline reuses its own eval.json: set it aside
        os.replace(result, result.with_name("eval.previous.json"))
    log.info("%s: running the %s baseline in %s", cell.name, cell.column.baseline, cell.folder)
    return make_record(cell, run_baseline(cell.cfg), source=str(result))


def _dependency(cell: Cell, opts: Options) -> Cell:
    return resolve_cell(BY_KEY[cell.column.depends], cell.maze, cell.seed, opts)


def obtain(cell: Cell, force: bool = False, opts: Options | None = None,
           run: bool = True, wait: bool = True) -> Cell:
    """Fill ``cell.record`` (and ``cell.status``): from the cache, an adoptable eval.json,
    or (``run``) by training / evaluating under the cell's lock (another process making
    the same cell is waited for; ``wait=False``: the cell is left, status MADE_ELSEWHERE).
    Errors of one cell are kept in its status."""
    if (newer := newer_record(cell)) is not None:  # an older checkout must not overwrite it
        cell.status = (f"failed: its record is version {newer}, newer than this checkout's "
                       f"{RECORD_VERSION}: update vdiff")
        return cell
    if not force and (record := cached_record(cell)) is not None:
        cell.record, cell.status = record, "cached"
        if run and record.get("model") is None and cell.checkpoint and cell.checkpoint.is_file():
            _release(cell)  # a record made before releases existed gets its model
            _keep(cell, record, "cached")
        return cell
    if not run:  # reading only: no lock, so a cell in the making elsewhere is not waited for
        _keep(cell, None if force else adoptable(cell), "adopted")
        if cell.record is None and (busy := writer_elsewhere_says(cell.folder)):
            cell.status = f"running elsewhere: {busy}"
        return cell
    lock = contextlib.ExitStack()
    try:
        lock.enter_context(exclusive(cell.lock, wait=wait))
    except LockHeld:
        cell.status = MADE_ELSEWHERE
        return cell
    with lock:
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
        from vdiff.provenance import repo_relative
        from vdiff.release import sha256

        record = {**record, "model": repo_relative(cell.release),
                  "model_sha256": sha256(cell.release)}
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
        if not cell.column.has_model or data.path:  # MPPI reads no dataset
            continue
        wanted.add((cell.maze, data.generate_steps, data.seed))
    for maze, steps, seed in sorted(wanted, key=str):
        path = default_dataset_path(maze, steps, seed)
        with exclusive(path.with_name(path.name + ".lock")):
            ensure_dataset(maze, steps=steps, seed=seed)


def require_gpu(budget: str) -> None:
    """A budget whose runs ask for a CUDA device (the planners' ``train.accelerator``, the
    baselines' ``train.device``) stops here, before any work, when torch sees none."""
    from vdiff.baselines.config import SCHEMAS, load_baseline_config
    from vdiff.config import load_config
    from vdiff.devices import require_device

    require_device(load_config([f"budget={budget}"]).train.accelerator,
                   f"budget={budget}: train.accelerator")
    for name in SCHEMAS:
        require_device(load_baseline_config(name, "umaze", [f"budget={budget}"]).train.device,
                       f"budget={budget}: {name}'s train.device")


def _check_overrides_have_records(wanted: Sequence[Cell], opts: Options) -> None:
    """A table from the records with overrides: the cells they change must have records
    made with them, or the table would say "not run" where the committed one has scores."""
    plain = {(c.column.key, c.maze, c.seed): c.config_hash
             for c in resolve_cells(MAZE_NAMES, COLUMN_KEYS,
                                    replace(opts, overrides=(), baseline_overrides=()))}
    changed = [c for c in wanted if plain[(c.column.key, c.maze, c.seed)] != c.config_hash]
    if changed and all(cached_record(c) is None for c in changed):
        given = " ".join((*opts.overrides, *(f"baseline.{o}" for o in opts.baseline_overrides)))
        raise ConfigError(f"table_only=true with {given}: no record in {opts.records_dir} was "
                          f"made with them ({len(changed)} cells would read \"not run\"); drop "
                          "them, or give the records_dir their records were written to")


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
    if not run:  # the table from the records alone: a mistyped folder is no table of "not run"
        existing_dir(opts.records_dir, "records_dir")
    cells = resolve_cells(MAZE_NAMES, COLUMN_KEYS, opts)  # every config checked before any work
    check_records(cells, opts.records_dir, opts.budget)  # and every record
    wanted = [c for c in cells if c.column.key in columns and c.maze in mazes]
    if not run and (opts.overrides or opts.baseline_overrides):
        _check_overrides_have_records(wanted, opts)
    if run:
        require_gpu(opts.budget)
        if any(cached_record(c) is None for c in wanted):
            _ensure_datasets(wanted)
    out = Path(out_dir) if out_dir is not None else default_out_dir(opts.budget)

    def table() -> dict[str, Any]:
        return build_table(cells, MAZE_NAMES, opts, command, time.perf_counter() - start)

    def report(cell: Cell) -> None:
        if cell.record is not None:
            log.info("%s: %s, score %.3f ± %.3f", cell.name, cell.status,
                     cell.record["score_mean"], cell.record["score_se"])
        if cell.status == "done":  # a long table shows its progress
            write_table(table(), out)

    # a cell another invocation is making is left for last, so that the same command run
    # twice on one machine splits the cells between them
    later = []
    for cell in wanted + [c for c in cells if c not in wanted]:
        asked = cell in wanted
        obtain(cell, force=force and asked, opts=opts, run=run and asked, wait=False)
        if cell.status == MADE_ELSEWHERE:
            log.info("%s: another process is making it; back to it after the rest", cell.name)
            later.append(cell)
        else:
            report(cell)
    for cell in later:  # its maker's fresh record is served once it lets go
        report(obtain(cell, force=False, opts=opts, run=run))
    for cell in cells:  # a column not asked for may have been made as a dependency since
        if cell.record is None and (record := cached_record(cell)) is not None:
            cell.record = record
        if cell.record is not None:  # the written table is a function of the records alone
            cell.status = "recorded"
    result = table()
    write_table(result, out)
    return result
