"""``vdiff dynamics train [key=value ...]``: learn a maze's dynamics from its dataset alone.

Writes ``<run_dir>/<maze>/dynamics-<budget>/seed<k>/dynamics.safetensors`` and its held-out
errors (``metrics.json``); plan with it by ``--scorer learned --dynamics PATH``. Examples::

    vdiff dynamics train maze=umaze                 # cpu budget: a few minutes, one thread
    vdiff dynamics train maze=umaze budget=smoke run_dir=/tmp/runs
    vdiff dynamics train maze=umaze --show-config   # the resolved config, nothing run
"""

from __future__ import annotations

import argparse
import json


def _cmd_train(args: argparse.Namespace) -> int:
    from omegaconf import OmegaConf

    from vdiff.dynamics.config import dynamics_config_to_dict, load_dynamics_config

    cfg = load_dynamics_config(args.overrides)  # fails here, in one line, before any work
    if args.show_config:
        print(f"# run folder: {cfg.run_dir}/{cfg.run_name}")
        print(OmegaConf.to_yaml(dynamics_config_to_dict(cfg)), end="")
        return 0
    from vdiff.dynamics.train import train_dynamics

    print(json.dumps(train_dynamics(cfg), indent=2))
    return 0


def add_parser(subparsers: argparse._SubParsersAction, help: str) -> argparse.ArgumentParser:
    """Add the ``dynamics`` subcommand to ``vdiff``'s subparsers."""
    p = subparsers.add_parser("dynamics", help=help,
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="dynamics_command", required=True)
    t = sub.add_parser("train", help="train a dynamics ensemble: vdiff dynamics train maze=umaze")
    t.add_argument("overrides", nargs="*",
                   help="key=value: maze=umaze, budget=smoke|cpu, seed=1, train.max_steps=...")
    t.add_argument("--show-config", action="store_true", help="print the resolved config and stop")
    t.set_defaults(func=_cmd_train)
    return p
