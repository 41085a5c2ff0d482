"""The halved-horizon study: how few diffusion steps T and how short a horizon H does each
parameterization (eps, x0, v) need, and what does the posterior variance eta change?

    python sweeps/horizon.py --maze umaze --budget cpu --trials 40
    python sweeps/horizon.py --maze umaze --budget smoke --trials 4 --study try train.max_steps=30
    python sweeps/horizon.py --study NAME --report-only      # rewrite the report only
    python sweeps/horizon.py --study NAME --rebuild-from-report   # a lost storage, from its report

Each trial draws a parameterization, T (training and sampling), H and eta in [0, 1]
(optionally a fraction of T to sample with), trains the model those settings describe (or
reuses it: eta and sampling steps do not change the weights, so models are found by the hash
of their training config, under ``--models-dir/<hash>/``), evaluates it with vdiff's
evaluator (``evaluate_system``: normalized score over ``--episodes`` episodes) and times one
planning decision. The objective is the normalized score; ``--multi-objective`` adds the
planning cost (minimised) and reports the Pareto front. Trials are pruned on the in-training
evaluation scores (eval/score at each validation) by the median pruner.

The study lives in an RDB: ``sqlite:///sweeps/results/<study>.db`` unless ``--storage`` names
another SQLAlchemy URL (PostgreSQL, MySQL) shared by several workers running the same
command. ``--trials`` is the study's total of finished trials, so rerunning a killed command
continues where it stopped. ``key=value`` arguments go to vdiff's config (as for
``vdiff train``). At the end ``sweeps/results/<study>.md`` (and PNG plots beside it) is
written from the storage, and a SQLite storage is compacted: commit it with the report.
``--rebuild-from-report`` rebuilds a lost storage from its report. See sweeps/README.md.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import logging
import math
import re
import sqlite3
import subprocess
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import optuna
from optuna.trial import TrialState

from vdiff import markdown
from vdiff.atomic import writable_dir
from vdiff.config import ConfigError, load_config
from vdiff.config.choices import Parameterization, SweepPruner, SweepSampler, names
from vdiff.config.words import as_flags
from vdiff.errors import one_line_errors
from vdiff.locks import exclusive

HERE = Path(__file__).resolve().parents[2] / "sweeps"  # the repository's sweeps/: results/
PROG = "sweeps/horizon.py"
PARAMETERIZATIONS = names(Parameterization)
FINISHED = (TrialState.COMPLETE, TrialState.PRUNED)
COSTS = {
    "seconds": "decision_seconds",  # measured wall time of one planning decision
    "rows": "denoiser_rows",  # trajectory rows the denoiser processes per decision: S * K * H
}
log = logging.getLogger("vdiff.sweeps")


# ------------------------------------------------------------------------ command line
def _ints(text: str) -> list[int]:
    return sorted({int(v) for v in text.split(",") if v.strip()})


def _floats(text: str) -> list[float]:
    return sorted({float(v) for v in text.split(",") if v.strip()})


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("overrides", nargs="*", metavar="key=value",
                   help="vdiff config overrides, e.g. train.max_steps=2000 eval.episodes=10")
    p.add_argument("--maze", default="umaze")
    p.add_argument("--budget", default="cpu", help="conf/budget/<name>.yaml")
    p.add_argument("--trials", type=int, default=None,
                   help="finished (complete or pruned) trials the study should have in all "
                        "(default 20; grid and cross: every cell)")
    p.add_argument("--study", default=None, help="study name (default horizon-<maze>-<budget>)")
    p.add_argument("--storage", default=None,
                   help="SQLAlchemy URL (default sqlite:///<results-dir>/<study>.db)")
    p.add_argument("--results-dir", type=Path, default=HERE / "results")
    p.add_argument("--models-dir", type=Path, default=Path("runs/sweeps"),
                   help="trained models, one folder per training-config hash")
    p.add_argument("--params", default=",".join(PARAMETERIZATIONS),
                   help="parameterizations to draw from (comma-separated)")
    p.add_argument("--T", dest="t_choices", type=_ints, default=None,
                   help="diffusion steps to draw from (default: Diffuser's T of the maze /4, /2, x1)")
    p.add_argument("--H", dest="h_choices", type=_ints, default=None,
                   help="horizons to draw from (default: the budget's horizon /4, /2, x1)")
    p.add_argument("--eta", default="0:1", help="eta range LO:HI (default 0:1)")
    p.add_argument("--eta-grid", type=_floats, default=[0.0, 0.5],
                   help="eta values of --sampler grid (default 0,0.5: the paper's columns)")
    p.add_argument("--sampling-fractions", type=_floats, default=[1.0],
                   help="fractions of T to sample with (default 1: all T steps)")
    p.add_argument("--episodes", type=int, default=None,
                   help="evaluation episodes per trial (default: the budget's eval.final_episodes)")
    p.add_argument("--eval-seed", type=int, default=0)
    p.add_argument("--latency-reps", type=int, default=5,
                   help="timed planning decisions per trial (median)")
    p.add_argument("--multi-objective", action="store_true",
                   help="maximise the score and minimise the planning cost (Pareto front)")
    p.add_argument("--cost", choices=sorted(COSTS), default="seconds",
                   help="planning cost of --multi-objective: measured seconds per decision, or "
                        "denoiser rows per decision (steps x candidates x H, machine-free)")
    p.add_argument("--sampler", choices=names(SweepSampler), default="tpe",
                   help="tpe searches, random samples, grid runs every (param, T, H, eta) "
                        "once; cross runs only the cells the answer needs: every T at the "
                        "largest H and every H at the largest T (fewer models than grid)")
    p.add_argument("--pruner", choices=names(SweepPruner), default="median")
    p.add_argument("--startup-trials", type=int, default=4,
                   help="trials the median pruner lets finish before it prunes")
    p.add_argument("--seed", type=int, default=None,
                   help="sampler seed (leave unset when several workers share a study)")
    p.add_argument("--device", default="cpu", help="torch device of the evaluation")
    p.add_argument("--heartbeat", type=int, default=60,
                   help="seconds between heartbeats; a trial silent for 3x that is failed "
                        "and retried (a killed worker's trial)")
    p.add_argument("--report-only", action="store_true", help="only write the report")
    p.add_argument("--rebuild-from-report", nargs="?", const=True, default=None, metavar="MD",
                   help="rebuild a lost storage from the study's report (default "
                        "<results-dir>/<study>.md) into --storage; writes no report")
    p.add_argument("--rebuild-note", default=None, metavar="TEXT",
                   help="what else is known of the lost study, kept with the rebuilt one")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="a mistake's traceback, not its one line")
    return p


def checked(args: argparse.Namespace) -> argparse.Namespace:
    """``args`` completed (study name, parameterizations, eta range) and checked: a value
    that cannot be meant raises a one-line ValueError before any work."""
    args.study = args.study or f"horizon-{args.maze}-{args.budget}"
    args.params = [v for v in args.params.split(",") if v]
    bad = sorted(set(args.params) - set(PARAMETERIZATIONS))
    if bad:
        raise ValueError(f"--params: unknown {bad}, choose from {PARAMETERIZATIONS}")
    lo, _, hi = args.eta.partition(":")
    try:
        args.eta_range = (float(lo), float(hi or lo))
    except ValueError:
        raise ValueError(f"--eta: expected LO:HI (or one value), numbers in [0, 1], got "
                         f"{args.eta!r}") from None
    if not 0.0 <= args.eta_range[0] <= args.eta_range[1] <= 1.0:
        raise ValueError(f"--eta: need 0 <= LO <= HI <= 1, got {args.eta!r}")
    if not all(0 < f <= 1 for f in args.sampling_fractions):
        raise ValueError(f"--sampling-fractions: each must be in (0, 1], got "
                         f"{args.sampling_fractions}")
    for flag, value in (("--trials", args.trials), ("--episodes", args.episodes),
                        ("--latency-reps", args.latency_reps), ("--heartbeat", args.heartbeat)):
        if value is not None and value < 1:  # --episodes 0 is not the budget's default
            raise ValueError(f"{flag}: must be >= 1, got {value}")
    return args


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    return checked(parser().parse_args(argv))


def base_overrides(args: argparse.Namespace) -> list[str]:
    return [f"maze={args.maze}", f"budget={args.budget}", "train.progress=false",
            *args.overrides]


def search_space(args: argparse.Namespace) -> dict[str, Any]:
    """The choices of T and H (defaults from the maze and budget) and the other ranges,
    each value checked against vdiff's config validation before any trial runs."""
    base = base_overrides(args)
    cfg = load_config(base)
    full_t = load_config(["variant=diffuser", *base]).diffusion.n_timesteps  # Diffuser's T
    full_h = cfg.maze.horizon
    t_choices = args.t_choices or sorted({max(1, full_t // 4), max(1, full_t // 2), full_t})
    h_choices = args.h_choices or sorted({full_h // 4, full_h // 2, full_h} - {0})
    for t in t_choices:
        load_config([*base, f"diffusion.n_timesteps={t}"])
    for h in h_choices:
        load_config([*base, f"maze.horizon={h}"])
    return {"parameterization": list(args.params), "T": t_choices, "H": h_choices,
            "eta": list(args.eta_range), "eta_grid": args.eta_grid,
            "sampling_fraction": args.sampling_fractions}


def study_setup(args: argparse.Namespace, space: dict[str, Any]) -> dict[str, Any]:
    """What a study is: a rerun with other values would mix incomparable trials."""
    return {"maze": args.maze, "budget": args.budget, "overrides": list(args.overrides),
            "space": space, "episodes": args.episodes, "eval_seed": args.eval_seed,
            "multi_objective": args.multi_objective,
            "cost": args.cost if args.multi_objective else None}


# ------------------------------------------------------------------------ the study
def storage_url(args: argparse.Namespace) -> str:
    return args.storage or f"sqlite:///{args.results_dir / args.study}.db"


def sqlite_file(url: str) -> Path | None:
    """The database file of a SQLite URL; None for another database, one in memory, or a
    URL that does not parse."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        parsed = make_url(url)
    except ArgumentError:
        return None
    if not parsed.drivername.startswith("sqlite") or parsed.database in (None, "", ":memory:"):
        return None
    return Path(parsed.database)


def shown_url(url: str) -> str:
    """The URL for the report: without its password; a SQLite file relative to the working
    directory when it lies below it; a URL that does not parse as given."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        parsed = make_url(url)
    except ArgumentError:
        return url
    if parsed.drivername.startswith("sqlite") and parsed.database:
        path = Path(parsed.database).resolve()
        if path.is_relative_to(Path.cwd()):
            return f"sqlite:///{path.relative_to(Path.cwd())}"
    return parsed.render_as_string(hide_password=True)


def grid_space(space: dict[str, Any]) -> dict[str, list]:
    """The cells of ``--sampler grid``: eta takes the values of ``--eta-grid``."""
    grid = {"parameterization": space["parameterization"], "T": space["T"], "H": space["H"],
            "eta": space["eta_grid"]}
    if len(space["sampling_fraction"]) > 1:
        grid["sampling_fraction"] = space["sampling_fraction"]
    return grid


def cross_cells(space: dict[str, Any]) -> list[dict[str, Any]]:
    """The cells of ``--sampler cross``: the grid's cells on the two lines through the full
    budget (every T at the largest H, every H at the largest T), which are all that the
    "smallest T and H" answer reads; the full-budget cell once."""
    grid = grid_space(space)
    t_full, h_full = max(space["T"]), max(space["H"])
    # the full budget first (every answer is measured against it), then the dearest cells;
    # every parameterization at each before the next, so a cut-short study still compares
    lines = sorted({(t, h_full) for t in space["T"]} | {(t_full, h) for h in space["H"]},
                   key=lambda th: (-th[0] * th[1], th))
    rest = {k: v for k, v in grid.items() if k not in ("T", "H", "parameterization")}
    return [{"parameterization": p, **dict(zip(rest, values, strict=True)), "T": t, "H": h}
            for values in itertools.product(*rest.values()) for t, h in lines
            for p in grid["parameterization"]]


def _same_cell(params: dict[str, Any], cell: dict[str, Any]) -> bool:
    return all(params.get(k) == v for k, v in cell.items())


LIVE = (*FINISHED, TrialState.RUNNING, TrialState.WAITING)


def _cell_params(trial: optuna.trial.FrozenTrial) -> dict[str, Any]:
    return {**trial.system_attrs.get("fixed_params", {}), **trial.params}


def enqueue_cross(study: optuna.Study, space: dict[str, Any]) -> int:
    """Enqueue every cross cell that no trial (finished, running or waiting) has; return the
    number of waiting cells. A failed trial's cell is enqueued again, and so is the cell of a
    trial whose worker died (no heartbeat for 3 beats: ``fail_stale_trials``)."""
    optuna.storages.fail_stale_trials(study)
    have = [_cell_params(t) for t in study.get_trials(deepcopy=False, states=LIVE)]
    for cell in cross_cells(space):
        if not any(_same_cell(params, cell) for params in have):
            study.enqueue_trial(cell)
    return len(study.get_trials(deepcopy=False, states=(TrialState.WAITING,)))


class NoCellLeft(Exception):
    """A cross-design trial that has no cell of its own: sampled because another worker took
    the last waiting cell, or a duplicate that two workers enqueued at the same moment."""


def check_cross_cell(study: optuna.Study, number: int, values: dict[str, Any],
                     cells: Sequence[dict[str, Any]]) -> None:
    """Raise NoCellLeft unless ``values`` is a cross cell that no earlier live trial has."""
    cell = next((c for c in cells if _same_cell(values, c)), None)
    if cell is None:
        raise NoCellLeft("every cross cell is taken")
    for t in study.get_trials(deepcopy=False, states=LIVE):
        if t.number < number and _same_cell(_cell_params(t), cell):
            raise NoCellLeft(f"trial {t.number} has this cell")


class _QuietNoCellLeft(logging.Filter):
    """Optuna logs a caught exception with its traceback; a NoCellLeft is routine."""

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        if isinstance(exc, NoCellLeft):
            log.info("a trial without a cell of its own was dropped: %s", exc)
            return False
        return True


@contextlib.contextmanager
def quiet_no_cell_left():
    """Optuna's report of a dropped NoCellLeft trial as one info line of ours, not its
    warning with a traceback: a filter on the handlers of Optuna's library logger
    ("optuna", where ``optuna.logging`` puts its default handler), which see the records of
    all its modules."""
    quiet = _QuietNoCellLeft()
    handlers = list(logging.getLogger("optuna").handlers)
    for handler in handlers:
        handler.addFilter(quiet)
    try:
        yield
    finally:
        for handler in handlers:
            handler.removeFilter(quiet)


def stop_when_no_cell_waits(study: optuna.Study, _trial) -> None:
    """A cross-design worker stops once no cell waits (the others are running elsewhere),
    instead of starting trials that could only fail. A dead worker's trial is retried by
    the next run of the command (``enqueue_cross``)."""
    optuna.storages.fail_stale_trials(study)
    if not study.get_trials(deepcopy=False, states=(TrialState.WAITING,)):
        study.stop()


def make_sampler(kind: str, space: dict[str, Any], seed: int | None) -> optuna.samplers.BaseSampler:
    if kind == "grid":
        return optuna.samplers.GridSampler(grid_space(space), seed=seed)
    if kind in ("random", "cross"):  # cross: every trial is an enqueued cell
        return optuna.samplers.RandomSampler(seed=seed)
    return optuna.samplers.TPESampler(seed=seed, multivariate=True)


@contextlib.contextmanager
def _creation_lock(url: str):
    """While Optuna creates its tables: the SQLite file's lock (``<file>.lock``); nothing for
    a server database, or where the folder cannot hold a lock (Optuna then says why)."""
    path = sqlite_file(url)
    with contextlib.ExitStack() as stack:
        if path is not None:
            with contextlib.suppress(OSError):
                stack.enter_context(exclusive(path.with_name(path.name + ".lock")))
        yield


def open_storage(args: argparse.Namespace, url: str) -> optuna.storages.RDBStorage:
    """The study's RDB storage; a URL that cannot be opened (an unknown dialect, a database
    driver that is not installed, a SQLite file that cannot be made) is one ValueError."""
    from sqlalchemy.exc import IntegrityError, ProgrammingError, SQLAlchemyError

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        # A trial whose worker was killed stops beating; the next trial start fails it and
        # enqueues it again with the same parameters (its model resumes from its checkpoint).
        retry = optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=2)
        # Workers started together on a new server database all create Optuna's tables; all
        # but one fail on the server's catalog (PostgreSQL: a duplicate key) and find them on
        # a second try.
        # a second try. SQLite has no such catalog (the loser's CREATE TABLE fails outright),
        # so workers of one SQLite file take turns through a lock file beside it.
        for attempt in range(4):
            try:
                with _creation_lock(url):
                    return optuna.storages.RDBStorage(
                        url, heartbeat_interval=args.heartbeat, grace_period=3 * args.heartbeat,
                        heartbeat_stale_trial_callback=retry)
            except (IntegrityError, ProgrammingError) as err:  # the tables' creation raced
                failure = err
                time.sleep(0.5 + attempt)
            except (SQLAlchemyError, ImportError) as err:
                failure = err
                break
        flag = "--storage" if args.storage else "storage"
        why = str(failure).splitlines()[0] if str(failure) else ""
        raise ValueError(f"{flag} {shown_url(url)}: cannot open it "
                         f"({failure.__class__.__name__}: {why})") from None


def open_study(args: argparse.Namespace, setup: dict[str, Any] | None) -> optuna.Study:
    """Create or load the study (``load_if_exists``); ``setup=None`` loads an existing one
    and refuses (ValueError) a study that does not exist, making no SQLite file for it."""
    url = storage_url(args)
    if setup is None:
        path = sqlite_file(url)
        if path is not None and not path.is_file():
            raise ValueError(f"no study {args.study!r} in {shown_url(url)}: the file does "
                             "not exist")
        try:
            return optuna.load_study(study_name=args.study, storage=open_storage(args, url))
        except KeyError:
            raise ValueError(f"no study {args.study!r} in {shown_url(url)}") from None
    storage = open_storage(args, url)
    sampler = make_sampler(args.sampler, setup["space"], args.seed)
    pruner: optuna.pruners.BasePruner = optuna.pruners.NopPruner()
    if args.pruner == "median" and not args.multi_objective:  # Optuna prunes single objectives
        pruner = optuna.pruners.MedianPruner(n_startup_trials=args.startup_trials)
    directions = ["maximize", "minimize"] if args.multi_objective else ["maximize"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        study = optuna.create_study(storage=storage, study_name=args.study, sampler=sampler,
                                    pruner=pruner, directions=directions, load_if_exists=True)
    if args.seed is not None and study.trials:
        # A seeded sampler would start its sequence again and repeat the first trials.
        study.sampler = make_sampler(args.sampler, setup["space"], args.seed + len(study.trials))
    known = study.user_attrs.get("setup")
    if known is None:
        study.set_user_attr("setup", setup)
    elif known != setup:
        diff = sorted(k for k in set(known) | set(setup) if known.get(k) != setup.get(k))
        raise SystemExit(f"study {args.study!r} in {shown_url(url)} was made with other settings "
                         f"({', '.join(diff)}: {[known.get(k) for k in diff]}); "
                         "use those, or another --study")
    return study


def trial_config(args: argparse.Namespace, values: dict[str, Any]):
    """The run config of one trial: the base, then the trial's values."""
    t = values["T"]
    steps = max(1, round(values["sampling_fraction"] * t))
    extra = [f"param={values['parameterization']}", f"diffusion.n_timesteps={t}",
             f"maze.horizon={values['H']}", f"diffusion.eta={values['eta']}"]
    if steps != t:
        extra.append(f"eval.sampling_steps={steps}")
    return load_config([*base_overrides(args), *extra])


def suggest(trial: optuna.Trial, space: dict[str, Any]) -> dict[str, Any]:
    values = {
        "parameterization": trial.suggest_categorical("parameterization",
                                                      space["parameterization"]),
        "T": trial.suggest_categorical("T", space["T"]),
        "H": trial.suggest_categorical("H", space["H"]),
        "eta": trial.suggest_float("eta", *space["eta"]),
    }
    fractions = space["sampling_fraction"]
    values["sampling_fraction"] = (trial.suggest_categorical("sampling_fraction", fractions)
                                   if len(fractions) > 1 else fractions[0])
    return values


def make_objective(args: argparse.Namespace, space: dict[str, Any]):
    import torch

    from vdiff.evaluation.report import evaluate_planner
    from vdiff.planning.build import decision_seconds
    from vdiff.planning.bundle import load_planner
    from vdiff.training.sweep import ModelCache, OptunaPruning

    cache = ModelCache(args.models_dir)
    pruning = args.pruner != "none" and not args.multi_objective
    cells = cross_cells(space)

    def objective(trial: optuna.Trial):
        values = suggest(trial, space)
        if args.sampler == "cross":
            check_cross_cell(trial.study, trial.number, values, cells)
        cfg = trial_config(args, values)
        episodes = cfg.eval.final_episodes if args.episodes is None else args.episodes
        trial.set_user_attr("model", cache.folder(cfg).name)
        callbacks = [OptunaPruning(trial)] if pruning else []
        try:
            model = cache.get(cfg, callbacks)
        except optuna.TrialPruned:
            trial.set_user_attr("trained", True)
            raise
        trial.set_user_attr("trained", model.trained)
        trial.set_user_attr("train_seconds", model.record["metrics"].get("train_seconds"))
        if cfg.train.num_threads:
            # a reused model skipped train(), which sets them: evaluate and time the decision
            # with the threads the worker was given, not torch's default of one per core
            torch.set_num_threads(cfg.train.num_threads)
        bundle = load_planner(model.checkpoint).to(args.device).with_eta(values["eta"])
        report = evaluate_planner(bundle, episodes=episodes, seed=args.eval_seed,
                                 task=cfg.maze.task, progress=False, eval_cfg=cfg.eval)
        with torch.inference_mode():
            latency = decision_seconds(bundle, cfg.eval, reps=args.latency_reps)
        s = report.summary
        steps = cfg.eval.sampling_steps or cfg.diffusion.n_timesteps
        attrs = {
            "score_se": float(s["score_se"]), "success_rate": float(s["success_rate"]),
            "return_mean": float(s["return_mean"]), "episodes": episodes,
            "sampling_steps": steps, "decision_seconds": round(latency, 5),
            "denoiser_rows": steps * cfg.eval.planner.k * cfg.maze.horizon,
            "decisions_per_second": report.meta["decisions_per_second"],
            "plan_stats": report.meta["plan_stats"], "planner": report.meta["planner"],
            "privileged": report.meta["privileged"], "eval_seconds": round(report.wall_seconds, 2),
            "torch_threads": torch.get_num_threads(),
        }
        for key, value in attrs.items():
            trial.set_user_attr(key, value)
        score = float(s["score_mean"])
        log.info("trial %d: %s T=%d H=%d eta=%.2f -> score %.3f +- %.3f (%s model %s), "
                 "%.3f s per decision", trial.number, values["parameterization"], values["T"],
                 values["H"], values["eta"], score, attrs["score_se"],
                 "trained" if model.trained else "reused", model.key, latency)
        if args.multi_objective:
            return score, float(attrs[COSTS[args.cost]])
        return score

    return objective


def run_study(args: argparse.Namespace) -> Path:
    from vdiff.training.system import NonFiniteLossError

    if args.rebuild_from_report:
        return rebuild_command(args)
    if args.report_only:
        study = open_study(args, None)  # a study that does not exist: refused, nothing made
        writable_dir(args.results_dir, "--results-dir")
        return write_report(study, args.results_dir, storage_url(args))
    # checked before any trial: the report's and the models' folders, the config, the storage
    writable_dir(args.results_dir, "--results-dir")
    writable_dir(args.models_dir, "--models-dir")
    space = search_space(args)
    study = open_study(args, study_setup(args, space))
    done = len(study.get_trials(deepcopy=False, states=FINISHED))
    grid_size = math.prod(len(v) for v in grid_space(space).values())
    if args.trials is None:
        args.trials = {"grid": grid_size,
                       "cross": len(cross_cells(space))}.get(args.sampler, 20)
    todo = args.trials - done
    if args.sampler == "grid":  # an exhausted grid would only re-run a cell
        todo = min(todo, grid_size - done)
    if args.sampler == "cross":
        todo = min(todo, enqueue_cross(study, space))
    try:
        if todo > 0:
            log.info("study %s: %d finished trials, running up to %d more", args.study, done, todo)
            with quiet_no_cell_left():
                study.optimize(make_objective(args, space), n_trials=todo,
                               catch=(NonFiniteLossError, NoCellLeft),
                               callbacks=[optuna.study.MaxTrialsCallback(args.trials,
                                                                         states=FINISHED),
                                          *([stop_when_no_cell_waits]
                                            if args.sampler == "cross" else [])])
        else:
            grid = " or a finished grid" if args.sampler in ("grid", "cross") else ""
            log.info("study %s: nothing to run, %d finished trials (--trials %d%s)", args.study,
                     done, args.trials, grid)
    finally:
        path = write_report(study, args.results_dir, storage_url(args))
        compact_sqlite(storage_url(args))
    return path


# ------------------------------------------------------------------------ the report
def _rows(study: optuna.Study) -> list[dict[str, Any]]:
    rows = []
    for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
        if t.values is None:
            continue
        rows.append({"number": t.number, **t.params, "score": t.values[0],
                     "cost": t.values[1] if len(t.values) > 1 else None, **t.user_attrs})
    return rows


def best_by_cell(rows: list[dict[str, Any]]) -> dict[tuple[str, int, int], dict[str, Any]]:
    """The best trial (over eta and sampling steps: knobs that need no retraining) of each
    (parameterization, T, H)."""
    best: dict[tuple[str, int, int], dict[str, Any]] = {}
    for r in rows:
        key = (r["parameterization"], r["T"], r["H"])
        if key not in best or r["score"] > best[key]["score"]:
            best[key] = r
    return best


def smallest_reaching(rows: list[dict[str, Any]], space: dict[str, Any],
                      fraction: float = 0.95) -> dict[str, dict[str, Any]]:
    """For each parameterization: the full-budget score (the best at the largest T and H of
    the study), and the smallest T (at the full H), the smallest H (at the full T) and the
    cheapest (T, H) by T * H whose best score reaches ``fraction`` of it, against its own
    full-budget score ("own") and against the best full-budget score of all ("common")."""
    cells = best_by_cell(rows)
    t_full, h_full = max(space["T"]), max(space["H"])
    full = {p: cells[(p, t_full, h_full)]["score"] for p in space["parameterization"]
            if (p, t_full, h_full) in cells}
    common = max(full.values()) if full else None
    answer: dict[str, dict[str, Any]] = {}
    for p in space["parameterization"]:
        tried = {(t, h): c["score"] for (q, t, h), c in cells.items() if q == p}
        entry: dict[str, Any] = {"full": full.get(p), "tried": tried}
        for bar_name, ref in (("own", full.get(p)), ("common", common)):
            if ref is None or ref <= 0:
                entry[bar_name] = None
                continue
            bar = fraction * ref
            ok = {th: s for th, s in tried.items() if s >= bar}
            t_ok = sorted(t for (t, h) in ok if h == h_full)
            h_ok = sorted(h for (t, h) in ok if t == t_full)
            entry[bar_name] = {
                "bar": bar,
                "T": t_ok[0] if t_ok else None,
                "T_untried_below": [t for t in space["T"] if t_ok and t < t_ok[0]
                                    and (t, h_full) not in tried],
                "H": h_ok[0] if h_ok else None,
                "H_untried_below": [h for h in space["H"] if h_ok and h < h_ok[0]
                                    and (t_full, h) not in tried],
                "cheapest": min(ok, key=lambda th: (th[0] * th[1], th)) if ok else None,
            }
        answer[p] = entry
    return answer


def _plot(rows: list[dict[str, Any]], space: dict[str, Any], axis: str, path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.5, 3.8), layout="constrained")
    ax = fig.add_subplot()
    other = "H" if axis == "T" else "T"
    for i, p in enumerate(space["parameterization"]):
        mine = [r for r in rows if r["parameterization"] == p]
        if not mine:
            continue
        color = f"C{i}"
        ax.scatter([r[axis] for r in mine], [r["score"] for r in mine], color=color, alpha=0.35,
                   s=18)
        xs = sorted({r[axis] for r in mine})
        best = [max((r for r in mine if r[axis] == x), key=lambda r: r["score"]) for x in xs]
        ax.errorbar(xs, [r["score"] for r in best], yerr=[r.get("score_se") or 0 for r in best],
                    fmt="-o", capsize=3, color=color, label=f"{p} (best over {other}, eta; +- SE)")
    ax.set_xscale("log", base=2)
    ax.set_xticks(space[axis], [str(v) for v in space[axis]])
    ax.set_xlabel({"T": "diffusion steps T (training and sampling)", "H": "horizon H"}[axis])
    ax.set_ylabel("normalized score")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)


def _plot_front(study: optuna.Study, cost: str, path: Path) -> None:
    """Optuna's own Pareto-front plot of a two-objective study (every trial, the front marked)."""
    import warnings

    import matplotlib.pyplot as plt
    from optuna.visualization.matplotlib import plot_pareto_front

    with warnings.catch_warnings():  # optuna marks its matplotlib backend experimental
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        ax = plot_pareto_front(study, target_names=["normalized score", f"{cost} per decision"])
    ax.figure.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(ax.figure)


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


NOT_RECORDED = "not recorded"


def _attr(r: dict[str, Any], key: str, digits: int = 3) -> str:
    """A user attribute for the report; a study rebuilt from its report lacks some (every
    trial that ran sets them all)."""
    return _fmt(r[key], digits) if key in r else NOT_RECORDED


def _trained(r: dict[str, Any]) -> str:
    if "trained" not in r:
        return NOT_RECORDED
    return "trained" if r["trained"] else "reused"


def _trial_line(r: dict[str, Any]) -> str:
    return markdown.row([r["number"], r["parameterization"], r["T"], r["H"], f"{r['eta']:.2f}",
                         r.get("sampling_steps", "-"), f"{r['score']:.3f} +- {_attr(r, 'score_se')}",
                         _attr(r, "success_rate", 2), _attr(r, "decision_seconds", 4), _trained(r)])


TRIAL_HEADER = "\n".join(markdown.table(["trial", "param", "T", "H", "eta", "sampling steps", "score +- SE",
                                         "success", "s / decision", "model"]))


def _answer_lines(answer: dict[str, dict[str, Any]], space: dict[str, Any]) -> list[str]:
    t_full, h_full = max(space["T"]), max(space["H"])
    lines = []
    for bar_name, title in (("own", "95% of its own full-budget score"),
                            ("common", "95% of the best full-budget score of any parameterization")):
        body = []
        for p, entry in answer.items():
            res = entry[bar_name]
            if entry["full"] is None:
                body.append([p, "-", "-", f"not determined: no completed trial at T = {t_full}, H = {h_full}",
                             "", ""])
                continue
            if res is None:
                body.append([p, f"{entry['full']:.3f}", "-", "not determined: the reference score is <= 0", "", ""])
                continue

            def smallest(key: str, res=res) -> str:
                if res[key] is None:
                    return "not reached"
                untried = res[f"{key}_untried_below"]
                note = f" (not determined below: {untried} untried)" if untried else ""
                return f"{res[key]}{note}"

            cheap = res["cheapest"]
            body.append([p, f"{entry['full']:.3f}", f"{res['bar']:.3f}", smallest("T"), smallest("H"),
                         cheap if cheap else "not reached"])
        lines += [f"Against {title}:", "",
                  *markdown.table(["param", "full-budget score", "bar", f"smallest T (H = {h_full})",
                                   f"smallest H (T = {t_full})", "cheapest (T, H) by T x H"], body), ""]
    return lines


def _cell_lines(rows: list[dict[str, Any]]) -> list[str]:
    """Every (param, T, H) tried: its best trial and the scores of all its trials."""
    body = []
    for (p, t, h), best in sorted(best_by_cell(rows).items()):
        mine = sorted((r for r in rows if (r["parameterization"], r["T"], r["H"]) == (p, t, h)),
                      key=lambda r: r["eta"])
        several = len({r.get("sampling_steps") for r in mine}) > 1

        def label(r: dict[str, Any], several: bool = several) -> str:
            return f"{r['eta']:.2f}" + (f" ({r.get('sampling_steps')} steps)" if several else "")

        every = ", ".join(f"{label(r)}: {r['score']:.3f}" for r in mine)
        body.append([p, t, h, f"{best['score']:.3f} +- {_attr(best, 'score_se')}", f"{best['eta']:.2f}",
                     _attr(best, "success_rate", 2), _attr(best, "decision_seconds", 4), every])
    return ["## Every (param, T, H) completed", "",
            *markdown.table(["param", "T", "H", "best score +- SE", "its eta", "success", "s / decision",
                             "every trial (eta [sampling steps]: score)"], body), ""]


def write_report(study: optuna.Study, out_dir: Path, url: str) -> Path:
    """``<out_dir>/<study>.md`` with the best trials, the answer and two PNG plots beside it."""
    out_dir.mkdir(parents=True, exist_ok=True)
    setup = study.user_attrs.get("setup", {})
    space = setup.get("space")
    rows = _rows(study)
    name = study.study_name
    counts = {s.name.lower(): len(study.get_trials(deepcopy=False, states=(s,)))
              for s in TrialState}
    lines = [f"# Halved-horizon study `{name}`", "",
             f"Maze `{setup.get('maze')}`, budget `{setup.get('budget')}`, overrides "
             f"`{' '.join(setup.get('overrides', [])) or 'none'}`; evaluation "
             f"{setup.get('episodes') or 'the budget default of'} episodes per trial, eval seed "
             f"{setup.get('eval_seed')}. Trials: "
             + ", ".join(f"{v} {k}" for k, v in counts.items() if v) + ".", "",
             "Search space: " + (json.dumps({k: v for k, v in space.items()}) if space else "?"),
             "", f"Storage `{shown_url(url)}`; this page is rewritten at the end of every run "
             f"(`python sweeps/horizon.py --study {name} --report-only` rewrites it alone); "
             f"watch the study live with `optuna-dashboard {shown_url(url)}`.", ""]
    rebuilt = study.user_attrs.get("rebuilt")
    if rebuilt:
        lines += [f"This storage was rebuilt from `{rebuilt['from']}` ({rebuilt['why']}); "
                  f"it lacks {rebuilt['lacks']}.", ""]
    if not rows or not space:
        lines.append("No completed trials yet.")
    else:
        multi = setup.get("multi_objective")
        if multi:
            cost = setup.get("cost")
            lines += [f"## Pareto front (score max, {cost} per decision min)", "", TRIAL_HEADER]
            front = sorted(study.best_trials, key=lambda t: t.values[1])
            by_number = {r["number"]: r for r in rows}
            lines += [_trial_line(by_number[t.number]) for t in front if t.number in by_number]
            png = out_dir / f"{name}_pareto_front.png"
            _plot_front(study, cost, png)
            lines += ["", f"![Pareto front]({png.name})", ""]
        lines += ["## Best trials", "", TRIAL_HEADER]
        lines += [_trial_line(r) for r in sorted(rows, key=lambda r: -r["score"])[:10]]
        lines += ["", "## Smallest T and H reaching 95% of the full-budget score", "",
                  f"Full budget: T = {max(space['T'])}, H = {max(space['H'])} (the largest in the "
                  "study). Each (param, T, H) counts with its best trial over eta and sampling "
                  "steps (they need no retraining); scores are means over the episodes, compare "
                  "them with their SE in the tables above. A (T, H) that was never tried cannot "
                  "be ruled in or out.", ""]
        answer = smallest_reaching(rows, space)
        lines += _answer_lines(answer, space)
        lines += _cell_lines(rows)
        for axis in ("T", "H"):
            png = out_dir / f"{name}_score_vs_{axis}.png"
            _plot(rows, space, axis, png)
            lines += [f"![score against {axis}]({png.name})", ""]
    path = out_dir / f"{name}.md"
    path.write_text("\n".join(lines).rstrip() + "\n")
    return path


# ------------------------------------------------------------------------ the storage file
def compact_sqlite(url: str) -> None:
    """VACUUM a SQLite storage, so the committed file holds no free pages. Skipped while
    another worker holds the file (it compacts it when it ends)."""
    path = sqlite_file(url)
    if path is None:
        return
    try:
        with contextlib.closing(sqlite3.connect(path, timeout=1)) as con:
            con.execute("VACUUM")
    except sqlite3.OperationalError as err:
        log.info("%s not compacted: %s", path, err)


# ------------------------------------------------------------------------ rebuilding a storage
# What a study rebuilt from its report cannot have: the report shows neither these user
# attributes nor the trials' times, and rounds what it shows.
REBUILD_LACKS = (
    "per-episode returns and return_mean, the model hashes, train and eval seconds, "
    "decisions_per_second, plan_stats, planner, privileged and denoiser_rows of every trial; "
    "start and end times (a rebuilt trial's are the rebuild's); intermediate values; the failed "
    "trial's parameters; the score SE, success rate, seconds per decision and trained/reused of "
    "a trial that is neither among the report's best trials nor its cell's best (not recorded); "
    "and full precision (values as the report rounds them: score and SE 3 decimals, eta and "
    "success 2, seconds per decision 4; a full-budget score is the middle of the interval its "
    "rounded score and 95% bar allow, stored as score_bounds)")
_SCORE = r"(-?\d+\.\d+|nan)"
_HEADER = re.compile(
    r"Maze `(?P<maze>[^`]*)`, budget `(?P<budget>[^`]*)`, overrides `(?P<overrides>[^`]*)`; "
    r"evaluation (?P<episodes>.+?) episodes per trial, eval seed (?P<seed>\S+)\. "
    r"Trials: (?P<counts>.*)\.$")
_ENTRY = re.compile(rf"(?P<eta>\d+\.\d+)(?: \((?P<steps>\d+) steps\))?: {_SCORE}$")


def _table(lines: list[str], heading: str) -> list[list[str]]:
    """The body rows of the first markdown table after ``heading``, as stripped cells."""
    rows: list[list[str]] = []
    for line in lines[lines.index(heading) + 1:]:
        if line.startswith("|"):
            rows.append([c.strip() for c in line.strip()[1:-1].split("|")])
        elif rows:
            break
    return rows[2:]  # below the header and the |---| line


def _value(text: str) -> float | None:
    return None if text == "-" else float(text)


def _shown_attrs(score: str, success: str, seconds: str) -> dict[str, Any]:
    """The user attributes a report row shows; one it says is not recorded stays absent."""
    score_text, _, se = score.partition(" +- ")
    attrs = {"score": float(score_text)}
    for key, text in (("score_se", se), ("success_rate", success), ("decision_seconds", seconds)):
        if text != NOT_RECORDED:
            attrs[key] = _value(text)
    return attrs


def _narrow_full_budget_scores(lines: list[str], space: dict[str, Any],
                               best_of: dict[tuple[str, int, int], dict[str, Any]]) -> None:
    """A full-budget score rounded to 3 decimals can move its 95% bar by 0.001 in a rewritten
    report. The report's bar narrows the score: store the middle of what both allow, and
    the interval as ``score_bounds``."""
    full = (max(space["T"]), max(space["H"]))
    for p, score, bar, *_ in _table(lines, "Against 95% of its own full-budget score:"):
        trial = best_of.get((p, *full))
        if trial is None or "-" in (score, bar):
            continue
        lo = max(float(score) - 5e-4, (float(bar) - 5e-4) / 0.95)
        hi = min(float(score) + 5e-4, (float(bar) + 5e-4) / 0.95)
        if lo < hi:
            trial["score"] = round((lo + hi) / 2, 6)
            trial["score_bounds"] = [round(lo, 6), round(hi, 6)]


def parse_report(text: str) -> dict[str, Any]:
    """What a study report written by ``write_report`` records: the study's name and setup,
    its trial counts by state, and every complete trial it shows, with the trial number
    where the report gives it (its best trials) and None elsewhere."""
    lines = text.splitlines()
    name = re.fullmatch(r"# Halved-horizon study `(.+)`", lines[0]).group(1)
    head = next(m for m in map(_HEADER.match, lines) if m)
    space = json.loads(next(x for x in lines if x.startswith("Search space: "))[14:])
    if "## Best trials" not in lines or any(x.startswith("## Pareto front") for x in lines):
        raise ValueError("only a single-objective report with completed trials can be parsed")
    episodes = head["episodes"]
    setup = {"maze": head["maze"], "budget": head["budget"],
             "overrides": [] if head["overrides"] == "none" else head["overrides"].split(" "),
             "space": space, "episodes": None if episodes == "the budget default of"
             else int(episodes), "eval_seed": int(head["seed"]), "multi_objective": False,
             "cost": None}
    counts = {state: int(n) for n, state in (c.split(" ") for c in head["counts"].split(", "))}
    shown = []
    for n, p, t, h, eta, steps, score, success, seconds, model in _table(lines, "## Best trials"):
        shown.append({"number": int(n), "parameterization": p, "T": int(t), "H": int(h),
                      "eta": float(eta), "sampling_steps": int(steps),
                      **_shown_attrs(score, success, seconds),
                      **({} if model == NOT_RECORDED else {"trained": model == "trained"})})
    trials, fractions, best_of = [], space["sampling_fraction"], {}
    for p, t, h, best, best_eta, success, seconds, every in _table(
            lines, "## Every (param, T, H) completed"):
        cell = {"parameterization": p, "T": int(t), "H": int(h)}
        best_attrs = {**_shown_attrs(best, success, seconds), "eta": float(best_eta)}
        for entry in every.split(", "):
            m = _ENTRY.match(entry)
            trial = {**cell, "eta": float(m["eta"]), "score": float(m[3])}
            if m["steps"]:
                trial["sampling_steps"] = int(m["steps"])
            elif len(fractions) == 1:  # the one sampling fraction fixes the steps
                trial["sampling_steps"] = max(1, round(fractions[0] * trial["T"]))
            same = next((s for s in shown if all(s.get(k) == v for k, v in trial.items())), None)
            is_best = (p, trial["T"], trial["H"]) not in best_of and all(
                best_attrs[k] == trial[k] for k in ("eta", "score"))  # ties: the first
            if same is not None:
                shown.remove(same)
                trial = same
            elif is_best:  # the cell's best shows what its other trials do not
                trial = {**best_attrs, **trial, "number": None}
            else:
                trial["number"] = None
            if is_best:
                best_of[(p, trial["T"], trial["H"])] = trial
            trials.append(trial)
    if shown:
        raise ValueError(f"best trials missing from the table of every cell: {shown}")
    if len(trials) != counts.get("complete", 0):
        raise ValueError(f"{len(trials)} complete trials in the tables, the header says "
                         f"{counts.get('complete', 0)}")
    _narrow_full_budget_scores(lines, space, best_of)
    return {"name": name, "setup": setup, "counts": counts, "trials": trials}


def _rebuilt_trial(t: dict[str, Any], space: dict[str, Any],
                   source: str) -> optuna.trial.FrozenTrial:
    dists: dict[str, optuna.distributions.BaseDistribution] = {
        "parameterization": optuna.distributions.CategoricalDistribution(
            space["parameterization"]),
        "T": optuna.distributions.CategoricalDistribution(space["T"]),
        "H": optuna.distributions.CategoricalDistribution(space["H"]),
        "eta": optuna.distributions.FloatDistribution(*space["eta"]),
    }
    params = {k: t[k] for k in dists}
    fractions = space["sampling_fraction"]
    if len(fractions) > 1:  # a searched fraction, as suggest() draws it
        f = [f for f in fractions if max(1, round(f * t["T"])) == t.get("sampling_steps")]
        if f:
            dists["sampling_fraction"] = optuna.distributions.CategoricalDistribution(fractions)
            params["sampling_fraction"] = f[0]
    attrs = {k: t[k] for k in ("score_se", "success_rate", "sampling_steps",
                               "decision_seconds", "trained", "score_bounds") if k in t}
    return optuna.trial.create_trial(
        value=t["score"], params=params, distributions={k: dists[k] for k in params},
        user_attrs={**attrs, "rebuilt_from": source, "number_recorded": t["number"] is not None})


def rebuild_from_report(text: str, storage: str | optuna.storages.BaseStorage, source: str,
                        report_commit: str | None = None, note: str | None = None) -> optuna.Study:
    """Create the study a report describes, in a new study of ``storage``, with Optuna's
    public API: its setup, every complete trial the report shows (numbered as the report
    numbers it) and a parameterless trial for each failed or pruned one. Trials the report
    gives no number take the free numbers in (parameterization, eta, T, H) order, which is
    how the cross design enqueues its cells; failed and pruned trials take the numbers left.
    Every trial carries ``rebuilt_from`` and ``number_recorded``; the study, ``rebuilt``."""
    report = parse_report(text)
    space, counts = report["setup"]["space"], report["counts"]
    if set(counts) - {"complete", "fail", "pruned"}:
        raise ValueError(f"the report was written while trials were unfinished: {counts}")
    total = sum(counts.values())
    slots: list[optuna.trial.FrozenTrial | None] = [None] * total
    unnumbered = []
    for t in report["trials"]:
        if t["number"] is None:
            unnumbered.append(t)
        else:
            slots[t["number"]] = _rebuilt_trial(t, space, source)
    order = {p: i for i, p in enumerate(space["parameterization"])}
    unnumbered.sort(key=lambda t: (order[t["parameterization"]], t["eta"], t["T"], t["H"]))
    rest = [*(_rebuilt_trial(t, space, source) for t in unnumbered),
            *(optuna.trial.create_trial(state=state, user_attrs={
                "rebuilt_from": source, "number_recorded": False})
              for state in (TrialState.FAIL, TrialState.PRUNED)
              for _ in range(counts.get(state.name.lower(), 0)))]
    free = [i for i, s in enumerate(slots) if s is None]
    for i, trial in zip(free, rest, strict=True):
        slots[i] = trial
    study = optuna.create_study(storage=storage, study_name=report["name"], direction="maximize")
    study.set_user_attr("setup", report["setup"])
    numbered = sorted(t["number"] for t in report["trials"] if t["number"] is not None)
    study.set_user_attr("rebuilt", {
        "from": source, "report_commit": report_commit,
        "why": "the original storage was lost: its SQLite file was not committed, the report was",
        "lacks": REBUILD_LACKS,
        "numbers": f"trials {numbered} are numbered as the report numbers them; the others "
                   "(number_recorded false) take the free numbers in (parameterization, eta, "
                   "T, H) order, then failed and pruned trials (without parameters)",
        **({"note": note} if note else {})})
    for trial in slots:  # add_trial numbers trials in the order they are added
        study.add_trial(trial)
    return study


def _git_commit(path: Path) -> str | None:
    """The last commit of ``path``, or None outside a git checkout."""
    try:
        out = subprocess.run(["git", "log", "-1", "--format=%H", "--", path.name], check=True,
                             capture_output=True, text=True, cwd=path.parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None
    return out or None


def rebuild_command(args: argparse.Namespace) -> Path:
    """``--rebuild-from-report``: the storage of a study whose storage was lost, from its
    report; refused when the storage already has the study."""
    report = (args.results_dir / f"{args.study}.md" if args.rebuild_from_report is True
              else Path(args.rebuild_from_report))
    path = report.resolve()
    source = str(path.relative_to(Path.cwd()) if path.is_relative_to(Path.cwd()) else path)
    text = report.read_text()
    if parse_report(text)["name"] != args.study:
        raise SystemExit(f"{report} is the report of another study than {args.study!r}")
    url = storage_url(args)
    if args.storage is None:
        writable_dir(args.results_dir, "--results-dir")  # where the SQLite file goes
    storage = open_storage(args, url)
    try:
        optuna.load_study(study_name=args.study, storage=storage)
    except KeyError:
        pass
    else:
        raise SystemExit(f"study {args.study!r} is in {shown_url(url)} already; not rebuilt")
    rebuild_from_report(text, storage, source, _git_commit(path), args.rebuild_note)
    compact_sqlite(url)
    log.info("rebuilt %s in %s; --report-only writes its report", args.study, shown_url(url))
    return sqlite_file(url) or report


def main(argv: Sequence[str] | None = None, prog: str = PROG) -> int:
    """A mistake in the arguments, the config or the storage is one line on stderr and exit
    code 2, before any trial runs (``-v``: its traceback)."""
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    p = parser()
    p.prog = prog
    try:  # its options as key=value too (sampler=tpe: --sampler=tpe)
        argv = as_flags(p, sys.argv[1:] if argv is None else argv)
    except ConfigError as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return 2
    args = p.parse_args(argv)

    def run() -> int:
        print(run_study(checked(args)))
        return 0

    return one_line_errors(prog, args.verbose, run)

