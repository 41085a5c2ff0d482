"""The halved-horizon study: how few diffusion steps T and how short a horizon H does each
parameterization (eps, x0, v) need, and what does the posterior variance eta change?

    python sweeps/horizon.py maze=umaze budget=cpu trials=40
    python sweeps/horizon.py maze=umaze budget=smoke trials=4 study=try train.max_steps=30
    python sweeps/horizon.py study=NAME report_only=true        # rewrite the report only
    python sweeps/horizon.py study=NAME rebuild_from_report=true   # a lost storage, from its report

Each trial draws a parameterization, T (training and sampling), H and eta in [0, 1]
(optionally a fraction of T to sample with), trains the model those settings describe (or
reuses it: eta and sampling steps do not change the weights, so models are found by the hash
of their training config, under ``models_dir/<hash>/``), evaluates it with vdiff's
evaluator (``evaluate_system``: normalized score over ``episodes=N`` episodes) and times one
planning decision. The objective is the normalized score; ``multi_objective=true`` adds the
planning cost (minimised) and reports the Pareto front. Trials are pruned on the in-training
evaluation scores (eval/score at each validation) by the median pruner.

The study lives in an RDB: ``sqlite:///sweeps/results/<study>.db`` unless ``storage=URL`` names
another SQLAlchemy URL (PostgreSQL, MySQL) shared by several workers running the same
command. ``trials=N`` is the study's total of finished trials, so rerunning a killed command
continues where it stopped. ``key=value`` arguments go to vdiff's config (as for
``vdiff train``). At the end ``sweeps/results/<study>.md`` (and PNG plots beside it) is
written from the storage, and a SQLite storage is compacted: commit it with the report.
``rebuild_from_report=true`` rebuilds a lost storage from its report. See sweeps/README.md.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import optuna

from vdiff.atomic import writable_dir
from vdiff.config import ConfigError, load_config
from vdiff.config.choices import Parameterization, SweepPruner, SweepSampler, names
from vdiff.config.words import OneLineParser, as_flags
from vdiff.errors import one_line_errors
from vdiff.sweeps.design import (
    FINISHED,
    NoCellLeft,
    check_cross_cell,
    cross_cells,
    enqueue_cross,
    grid_space,
    quiet_no_cell_left,
    stop_when_no_cell_waits,
)
from vdiff.sweeps.rebuild import rebuild_command
from vdiff.sweeps.report import write_report
from vdiff.sweeps.storage import compact_sqlite, open_study, storage_url

HERE = Path(__file__).resolve().parents[2] / "sweeps"  # the repository's sweeps/: results/


PROG = "sweeps/horizon.py"


PARAMETERIZATIONS = names(Parameterization)


COSTS = {
    "seconds": "decision_seconds",  # measured wall time of one planning decision
    "rows": "denoiser_rows",  # trajectory rows the denoiser processes per decision: S * K * H
}


log = logging.getLogger("vdiff.sweeps")


def _ints(text: str) -> list[int]:
    return sorted({int(v) for v in text.split(",") if v.strip()})


def _floats(text: str) -> list[float]:
    return sorted({float(v) for v in text.split(",") if v.strip()})


def parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog=PROG, description=__doc__.split("\n\n")[0],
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
    from vdiff.planning.build import released_dynamics  # torch: not for --help

    # the dynamics model a preset plans with (planner=vdiff) is here
    released_dynamics(cfg.eval.planner, args.budget, args.maze, present=True)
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
    pruning = args.pruner != SweepPruner.none and not args.multi_objective
    cells = cross_cells(space)

    def objective(trial: optuna.Trial):
        values = suggest(trial, space)
        if args.sampler == SweepSampler.cross:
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
    if args.sampler == SweepSampler.grid:  # an exhausted grid would only re-run a cell
        todo = min(todo, grid_size - done)
    if args.sampler == SweepSampler.cross:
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
                                            if args.sampler == SweepSampler.cross else [])])
        else:
            grid = " or a finished grid" if args.sampler in ("grid", "cross") else ""
            log.info("study %s: nothing to run, %d finished trials (trials=%d%s)", args.study,
                     done, args.trials, grid)
    finally:
        path = write_report(study, args.results_dir, storage_url(args))
        compact_sqlite(storage_url(args))
    return path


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
