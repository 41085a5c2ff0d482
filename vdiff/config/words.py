"""One shape for every command line: ``vdiff <command> [paths] key=value ...``.

Settings of a run are ``key=value`` overrides of its config (``vdiff.config.loading``). A
command's own options (``--episodes``, ``--seeds``, ``--dry-run``) are accepted the same way:
``episodes=50``, ``seeds=3``, ``dry_run=true`` are the option they name (``_`` or ``-``
alike), parsed and checked by argparse as the flag would be. Dotted keys are never options,
so a config override (``eval.final_episodes=50``) always reaches the config.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

from vdiff.config.schema import ConfigError

#: Positional arguments that take a run's ``key=value`` overrides: a ``key=value`` word that
#: names no option goes there; a command without one (its positionals are paths) refuses it
#: in one line.
OVERRIDE_DESTS = ("overrides", "words", "args")

_TRUE = ("true", "yes", "1", "on")
_FALSE = ("false", "no", "0", "off")


def _subparsers(parser: argparse.ArgumentParser) -> argparse._SubParsersAction | None:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action
    return None


def as_flags(parser: argparse.ArgumentParser, argv: Sequence[str]) -> list[str]:
    """``argv`` with each ``key=value`` word that names a long option of ``parser`` (or of
    the subcommand it selects, however deep) rewritten as that option."""
    argv = list(argv)
    sub = _subparsers(parser)
    if sub is not None:
        for i, word in enumerate(argv):
            if word in sub.choices:
                return argv[:i + 1] + as_flags(sub.choices[word], argv[i + 1:])
    options = {opt[2:]: action for action in parser._actions for opt in action.option_strings
               if opt.startswith("--") and opt != "--help"}
    takes_overrides = any(a.dest in OVERRIDE_DESTS for a in parser._actions if not a.option_strings)
    out: list[str] = []
    lists: list[str] = []  # last: a list option takes every word after it up to the next option
    for word in argv:
        key, eq, value = word.partition("=")
        name = key.strip().replace("_", "-")
        if not eq or word.startswith("-") or "." in key or Path(word).exists():
            out.append(word)
        elif name in options:
            (lists if options[name].nargs in ("+", "*") else out).extend(
                _flag(name, options[name], value))
        elif takes_overrides:
            out.append(word)
        else:
            known = ", ".join(sorted(o.replace("-", "_") for o in options)) or "none"
            raise ConfigError(f"{key}: not a setting of {parser.prog} (its settings: {known})")
    return out + lists


def _flag(name: str, action: argparse.Action, value: str) -> list[str]:
    if action.nargs == 0:  # a switch: key=true / key=false
        if value.strip().lower() not in _TRUE + _FALSE:
            raise ConfigError(f"{name.replace('-', '_')}: must be true or false, got {value!r}")
        return [f"--{name}"] if value.strip().lower() in _TRUE else []
    if action.nargs == "?" and action.const is not None:  # an optional value: key=true
        lowered = value.strip().lower()  # is the flag alone (its const), key=false no flag
        if lowered in _TRUE + _FALSE:
            return [f"--{name}"] if lowered in _TRUE else []
    if action.nargs in ("+", "*"):  # lists: key=a,b
        return [f"--{name}", *[v for v in value.split(",") if v]]
    return [f"--{name}={value}"]


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose refusals are one line (``prog: error: ...``, exit code 2), as
    a bad ``key=value`` is: not the usage block first."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (--help for usage)\n")
