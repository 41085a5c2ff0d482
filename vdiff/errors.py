"""Errors that are a user's mistake or a refusal, not a bug: the CLI prints them in one line.

Kept free of heavy imports so that ``vdiff.cli`` can name them without loading Lightning.
"""

from __future__ import annotations

import sys
from collections.abc import Callable


class RunExistsError(RuntimeError):
    """A run folder with a checkpoint exists and ``resume`` was not asked for."""


class RunBusyError(RuntimeError):
    """Another process is writing the run folder (it holds the folder's writer lock)."""


class NonFiniteLossError(RuntimeError):
    """The loss became NaN or infinite; the run stops and keeps its last good checkpoint."""


def user_errors() -> tuple[type[BaseException], ...]:
    """What a command reports as a user's mistake or a refusal, in one line: a bad config,
    value or file (OSError covers an output path under a file, a directory given for a file,
    a folder that cannot be written), a run that exists, a loss that diverged."""
    from vdiff.config.schema import ConfigError

    expected: tuple[type[BaseException], ...] = (ConfigError, OSError, ValueError,
                                                 RunExistsError, RunBusyError, NonFiniteLossError)
    try:
        from vdiff.data.io import DatasetError

        expected += (DatasetError,)
    except ImportError:  # pragma: no cover - data package always present once installed
        pass
    return expected


def one_line_errors(prog: str, verbose: bool, run: Callable[[], int]) -> int:
    """``run()``, with a user's mistake (`user_errors`) printed as one line on stderr,
    ``<prog>: error: ...``, and exit code 2; ``verbose`` (the commands' ``-v``) raises it
    instead, for its traceback."""
    expected = user_errors()
    try:
        return run()
    except expected as err:
        if verbose:
            raise
        print(f"{prog}: error: {err}  (-v shows the traceback)", file=sys.stderr)
        return 2
