"""Markdown tables, the one renderer of every page vdiff writes (the table, the release
index, reference scores, planner comparisons, sweep and baseline reports)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any


def row(cells: Iterable[Any]) -> str:
    """``| a | b |``; an empty cell is ``| |``."""
    return "|" + "".join(f" {c} |" if str(c) != "" else " |" for c in cells)


def table(header: Sequence[Any], rows: Iterable[Iterable[Any]] = ()) -> list[str]:
    """The lines of a table: its header, the ``|---|`` rule, one line per row."""
    return [row(header), "|" + "---|" * len(header), *(row(r) for r in rows)]
