"""``vdiff``: the command line. Each subcommand is a thin shell over a library function.

    vdiff train [key=value ...]            train a planner (conf/ + overrides)
    vdiff config [key=value ...]           print the resolved config of a run
    vdiff data generate ENV [steps=N]      generate a Maze2D dataset (D4RL's procedure)
    vdiff eval CHECKPOINT [planner=NAME] [eval.KEY=VALUE ...] [episodes=N]
                                           evaluate a trained planner in the environment
    vdiff plan CHECKPOINT start=X,Y goal=X,Y out=plan.png [planner=NAME] [key=value ...]
                                           draw one planning decision
    vdiff refscores MAZE                   random / expert / oracle reference returns
    vdiff dynamics train [key=value ...]   learn the dynamics from the dataset (`learned` scorer)
    vdiff reproduce-table [mazes=...]      train and evaluate every column of Table I
    vdiff release CHECKPOINT OUT           export a checkpoint as a released model (safetensors)
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import os
import sys
from collections.abc import Callable, Sequence

from vdiff.atomic import writable_dir, writable_file
from vdiff.cli.planner import (
    PLANNER_COMMANDS,
    cmd_eval,
    cmd_plan,
    planner_words,
    print_eval,
    retired_flag,
)
from vdiff.config.choices import VideoBackend, names
from vdiff.config.schema import TASKS
from vdiff.config.words import OneLineParser


def _cmd_train(args: argparse.Namespace) -> int:
    from vdiff.config import load_config
    from vdiff.lineage import resolve_init

    # fails here, in one line, before any work (a start model is read and checked too)
    cfg = resolve_init(load_config(args.overrides))
    from vdiff.config.loading import planner_preset
    from vdiff.planning.build import released_dynamics

    for planner in (cfg.eval.planner, *(planner_preset(n, cfg) for n in cfg.eval.also)):
        # the dynamics model a preset plans with is here
        released_dynamics(planner, cfg.budget.name, cfg.maze.name, present=True)
    from vdiff.devices import require_device

    require_device(cfg.train.accelerator, "train.accelerator")
    writable_dir(cfg.run_dir, "run_dir", make=False)  # made by the run, once its inputs are good
    from vdiff.training.train import train

    metrics = train(cfg)
    print(json.dumps({k: v for k, v in metrics.items() if k != "eval"}, indent=2))
    if "eval" in metrics:
        print_eval(metrics["eval"])
    return 0


def _cmd_config(args: argparse.Namespace) -> int:
    from vdiff.config import config_to_yaml, load_config
    from vdiff.lineage import resolve_init

    cfg = resolve_init(load_config(args.overrides))  # a start model's sha256 names the folder
    print(f"# run folder: {cfg.run_dir}/{cfg.run_name}")
    print(config_to_yaml(cfg), end="")
    return 0


# What `vdiff data generate` reads of a run config: the dataset `vdiff train` with the same
# words trains on (maze=, budget= for its generate_steps, data.generate_steps, data.seed, data.path).
DATA_KEYS = ("maze", "budget", "data.generate_steps", "data.seed", "data.path")


def _cmd_data_generate(args: argparse.Namespace) -> int:
    from vdiff.config import ConfigError, load_config
    from vdiff.data.generate import generate_dataset
    from vdiff.envs.maps import get_maze

    names = [w for w in args.words if "=" not in w]
    overrides = [w for w in args.words if "=" in w]
    if len(names) > 1:
        raise ConfigError(f"vdiff data generate: one maze, got {' '.join(names)}")
    for word in overrides:
        if word.split("=", 1)[0].strip() not in DATA_KEYS:
            raise ConfigError(f"{word.split('=', 1)[0]}: not a dataset setting; vdiff data generate "
                              f"takes {', '.join(DATA_KEYS)}")
    if names:
        overrides.insert(0, f"maze={get_maze(names[0]).name}")
    cfg = load_config(overrides)  # the default budget leaves the size to D4RL's 1M / 2M / 4M
    steps = args.steps if args.steps is not None else cfg.data.generate_steps
    seed = args.seed if args.seed is not None else cfg.data.seed
    out = args.out or cfg.data.path
    if out:
        writable_file(out, "data.path")
    path = generate_dataset(cfg.maze.name, steps=steps, seed=seed, out=out, progress=not args.quiet)
    print(path)
    return 0


def _cmd_release(args: argparse.Namespace) -> int:
    from vdiff.release import release_checkpoint, write_index

    if args.checkpoint:
        if not args.out:
            raise ValueError("vdiff release CHECKPOINT OUT: OUT (a .safetensors path) is missing")
        if not str(args.out).endswith(".safetensors"):
            raise ValueError(f"{args.out}: a release is a .safetensors file")
        meta = release_checkpoint(args.checkpoint, args.out)
        print(json.dumps({"out": args.out, "sha256": meta["sha256"], "bytes": meta["bytes"],
                          "step": meta.get("global_step", meta.get("step"))}))
    if args.index:
        print(write_index(args.index))
    if not args.checkpoint and not args.index:
        raise ValueError("vdiff release: give CHECKPOINT OUT, or index=FOLDER")
    return 0


def _cmd_refscores(args: argparse.Namespace) -> int:
    from vdiff.evaluation.refscores import run

    run(args, "vdiff refscores " + " ".join(sys.argv[2:]))
    return 0


def _add_refscores(sub: argparse._SubParsersAction, help: str) -> None:
    from vdiff.evaluation.refscores import add_arguments

    p = sub.add_parser("refscores", help=help)
    add_arguments(p)
    p.set_defaults(func=_cmd_refscores)


def _package_parser(module: str) -> Callable[[argparse._SubParsersAction, str], None]:
    def build(sub: argparse._SubParsersAction, help: str) -> None:
        importlib.import_module(module).add_parser(sub, help)
    return build


#: Commands whose options are defined by their own package, which imports torch or MuJoCo
#: (5-10 s): only the command being run builds its options, so that `vdiff --help` and a
#: bad key of another command answer at once. Each entry: the command's help, listed by
#: `vdiff --help` either way, and what adds its parser.
PACKAGE_COMMANDS: dict[str, tuple[str, Callable[[argparse._SubParsersAction, str], None]]] = {
    "refscores": ("random / expert / oracle reference returns", _add_refscores),
    "baseline": ("Table I baselines: vdiff baseline mppi|cql|iql MAZE [budget=...] [seed=...]",
                 _package_parser("vdiff.baselines.cli")),
    "reproduce-table": ("train and evaluate every column of Table I",
                        _package_parser("vdiff.reproduce.cli")),
    "dynamics": ("learned dynamics for the `learned` scorer", _package_parser("vdiff.dynamics.cli")),
    "migrate": ("rewrite committed results keyed by an older key version",
                _package_parser("vdiff.migrate")),
    "compare": ("the planner grid (conf/compare/<grid>.yaml) over the same checkpoints and "
                "episodes", _package_parser("vdiff.compare")),
}


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """vdiff's parser, every command with its options; given the command line ``argv``, of
    the PACKAGE_COMMANDS only the one it names (its first word that is not an option)."""
    every = argv is None
    command = next((w for w in argv or () if not w.startswith("-")), None)
    parser = OneLineParser(prog="vdiff", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("train", help="train a planner: vdiff train maze=umaze param=v budget=cpu")
    p.add_argument("overrides", nargs="*", help="key=value (groups: variant, maze, param, budget)")
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser("config", help="print the resolved config of a run")
    p.add_argument("overrides", nargs="*")
    p.set_defaults(func=_cmd_config)

    p = sub.add_parser("data", help="datasets")
    dsub = p.add_subparsers(dest="data_command", required=True)
    g = dsub.add_parser("generate", help="generate a Maze2D dataset with D4RL's procedure")
    g.add_argument("words", nargs="*", metavar="MAZE|key=value",
                   help="the maze (umaze, maze2d-medium-v1, ... or maze=NAME) and the dataset "
                        "settings of a training run: data.generate_steps (default: 1M / 2M / 4M "
                        "as D4RL; budget=smoke: its small one), data.seed, data.path (default: "
                        "data/<env>.hdf5): the dataset `vdiff train` with the same words uses")
    g.add_argument("--steps", type=int, default=None, help="the same as data.generate_steps")
    g.add_argument("--seed", type=int, default=None, help="the same as data.seed")
    g.add_argument("--out", default=None, help="the same as data.path")
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    g.set_defaults(func=_cmd_data_generate)

    p = sub.add_parser("eval", help="evaluate a checkpoint in the environment",
                       epilog=planner_words(), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("words", nargs="+", metavar="CHECKPOINT|key=value",
                   help="one or more checkpoints or released models (training seeds: several "
                        "are summarized together, the standard error taken between seeds), "
                        "and how to evaluate them: planner=NAME (a preset of conf/planner/, "
                        "default open_loop; planner=vdiff: the best), eval.KEY=VALUE (e.g. eval.planner.k=8 "
                        "eval.planner.scorer.kind=learned eval.sampling_steps=32)")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0, help="seed of the episodes' starts and goals")
    p.add_argument("--task", choices=TASKS, default="single")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", default=None, help="also write the full JSON result here")
    p.add_argument("--num-envs", type=int, default=None, dest="num_envs",
                   help="episodes stepped (and planned) together; default all, 1 = one at a time")
    p.add_argument("--video", default=None, help="write the first episodes as a GIF here")
    p.add_argument("--video-episodes", type=int, default=2, dest="video_episodes")
    p.add_argument("--video-backend", choices=names(VideoBackend), default="auto",
                   dest="video_backend",
                   help="auto: MuJoCo's offscreen renderer (MUJOCO_GL=egl), else matplotlib")
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("plan", help="draw one planning decision (its candidates and the plan followed)",
                       epilog=planner_words(), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("checkpoint")
    p.add_argument("overrides", nargs="*", metavar="key=value",
                   help="planner=NAME (default open_loop: one plan; planner=mppi or vdiff: "
                        "K candidates), eval.KEY=VALUE (as for vdiff eval)")
    p.add_argument("--start", required=True, help="x,y (at rest) or x,y,vx,vy in D4RL's frame")
    p.add_argument("--goal", required=True, help="x,y")
    p.add_argument("--out", default="plan.png")
    p.add_argument("--seed", type=int, default=0, help="seed of the sampler")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("release", help="export a checkpoint's EMA weights as a released model")
    p.add_argument("checkpoint", nargs="?", help="a training or baseline checkpoint")
    p.add_argument("out", nargs="?", help="the release, a .safetensors file")
    p.add_argument("--index", nargs="?", const="releases", default=None,
                   help="(re)write FOLDER/README.md listing every release with its sha256 "
                        "(default folder: releases)")
    p.set_defaults(func=_cmd_release)

    for name, (help_text, build) in PACKAGE_COMMANDS.items():
        if every or name == command:
            build(sub, help_text)
        else:  # listed by `vdiff --help`; its options are built only when it runs
            sub.add_parser(name, help=help_text)
    p = sub.add_parser("sweep", add_help=False, prefix_chars="\0",
                       help="the halved-horizon Optuna study (vdiff sweep --help; sweeps/README.md)")
    p.add_argument("args", nargs=argparse.REMAINDER)
    p.set_defaults(func=_cmd_sweep)
    return parser


def _cmd_sweep(args: argparse.Namespace) -> int:
    from vdiff.sweeps.horizon import main as sweep

    return sweep(args.args, prog="vdiff sweep")


def main(argv: Sequence[str] | None = None) -> int:
    # Before torch loads OpenMP: idle OpenMP threads sleep instead of spinning. On a shared
    # 2-core machine spinning threads made a training step 3x slower (docs/budgets.md).
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
    from vdiff.config.schema import ConfigError
    from vdiff.config.words import as_flags

    try:  # a command's options as key=value too (episodes=50: --episodes=50)
        argv = as_flags(parser, argv)
    except ConfigError as err:
        print(f"vdiff: error: {err}", file=sys.stderr)
        return 2
    args, extra = parser.parse_known_args(argv)
    # key=value words after the options (`vdiff eval CKPT --episodes 50 eval.planner.k=8`):
    # argparse stops filling a positional list at the first option
    words = {"eval": "words", "data": "words"}.get(args.command, "overrides")
    if extra and all("=" in w and not w.startswith("-") for w in extra) and hasattr(args, words) \
            and isinstance(getattr(args, words), list):
        getattr(args, words).extend(extra)
    elif extra:
        retired = next(((w, r) for w in extra if (r := retired_flag(w))), None)
        if retired and args.command in PLANNER_COMMANDS:
            flag, word = retired[0].split("=", 1)[0], retired[1]
            print(f"vdiff: error: {flag}: the planner's settings are key=value words: {word}",
                  file=sys.stderr)
            return 2
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    handler = logging.StreamHandler()
    handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    vlog = logging.getLogger("vdiff")  # Lightning logs through its own handler
    vlog.addHandler(handler)
    vlog.setLevel(logging.DEBUG if args.verbose else logging.INFO)
    from vdiff.errors import one_line_errors
    from vdiff.provenance import git_commit

    # the commit every record of this process names is the code it started with: asked
    # first at a record's writing, it named the tree as it was then (a later edit's +dirty)
    git_commit()

    try:  # a user's mistake or a refusal: one line (-v for the traceback)
        return one_line_errors("vdiff", args.verbose, lambda: args.func(args))
    except KeyboardInterrupt:
        print("vdiff: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
