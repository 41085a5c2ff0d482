"""``vdiff baseline mppi|cql|iql MAZE [key=value ...]``: the Table I baselines.

Trains where needed (CQL, IQL; resumes a killed run, skips a finished one), evaluates on
the planners' episodes and writes ``eval.json`` to the run folder and to stdout. Examples::

    vdiff baseline iql umaze                      # cpu budget, seed 0
    vdiff baseline cql umaze budget=smoke seed=1
    vdiff baseline mppi medium mppi.cost=dense eval.episodes=20
    vdiff baseline iql umaze --show-config        # the resolved config, nothing run
"""

from __future__ import annotations

import argparse
import json
import sys

from vdiff.baselines.config import BASELINE_NAMES


def _cmd_baseline(args: argparse.Namespace) -> int:
    from vdiff.baselines.config import baseline_config_to_yaml, load_baseline_config

    cfg = load_baseline_config(args.name, args.maze, args.overrides)  # fails here, before work
    if args.show_config:
        print(f"# run folder: {cfg.run_dir}/{cfg.run_name}")
        print(baseline_config_to_yaml(cfg), end="")
        return 0
    from vdiff.devices import require_device

    require_device(cfg.train.device, "train.device")
    from vdiff.baselines.run import format_result, run_baseline

    data = run_baseline(cfg)
    print(format_result(data), file=sys.stderr)
    print(json.dumps(data, indent=2))
    return 0


def add_parser(subparsers: argparse._SubParsersAction, help: str) -> argparse.ArgumentParser:
    """Add the ``baseline`` subcommand to ``vdiff``'s subparsers."""
    p = subparsers.add_parser(
        "baseline", help=help,
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("name", choices=BASELINE_NAMES, help="mppi (true dynamics), cql or iql (d3rlpy)")
    p.add_argument("maze", help="umaze | medium | large (or maze2d-*-v1)")
    p.add_argument("overrides", nargs="*",
                   help="key=value: budget=smoke|cpu|paper, seed=1, eval.episodes=100, mppi.samples=256, ...")
    p.add_argument("--show-config", action="store_true", help="print the resolved config and stop")
    p.set_defaults(func=_cmd_baseline)
    return p
