"""Errors that are a user's mistake or a refusal, not a bug: the CLI prints them in one line.

Kept free of heavy imports so that ``vdiff.cli`` can name them without loading Lightning.
"""


class RunExistsError(RuntimeError):
    """A run folder with a checkpoint exists and ``resume`` was not asked for."""


class NonFiniteLossError(RuntimeError):
    """The loss became NaN or infinite; the run stops and keeps its last good checkpoint."""
