"""The one-line refusal every config check makes, and the check of a dataclass's choices."""

from __future__ import annotations

import dataclasses
import enum
import functools
import typing
from dataclasses import fields, is_dataclass
from typing import Any

from vdiff.config.choices import names


class ConfigError(ValueError):
    """A configuration problem, reported as one line that names the offending key."""


def check(ok: bool, key: str, message: str, value: Any) -> None:
    if not ok:
        raise ConfigError(f"{key}: {message}, got {value!r}")


@functools.cache
def choice_fields(cls: type) -> dict[str, type[enum.StrEnum]]:
    """The fields of a schema dataclass that take a choice, with its enum
    (vdiff.config.choices)."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in fields(cls)
            if isinstance(hints[f.name], type) and issubclass(hints[f.name], enum.StrEnum)}


def check_choices(obj: Any, prefix: str = "") -> None:
    """Every choice of ``obj`` and of its sections is one of its enum's names: OmegaConf
    checks the composed configs, this a dataclass built in Python (``ScorerConfig(kind=
    ...)``). A section with a ``validate`` of its own checks its choices there."""
    kinds = choice_fields(type(obj))
    for f in fields(obj):
        value = getattr(obj, f.name)
        if f.name in kinds:
            allowed = names(kinds[f.name])
            check(value in allowed, f"{prefix}{f.name}", f"must be one of {allowed}", value)
        elif is_dataclass(value) and not hasattr(value, "validate"):
            check_choices(value, f"{prefix}{f.name}.")


def check_applies(obj: Any, prefix: str = "") -> None:
    """Every setting of ``obj`` declared to apply to some values of its siblings
    (``setting(applies=...)``) holds its default unless they hold them: a learned scorer's
    setting under ``kind=model`` is refused, not ignored."""
    for f in fields(obj):
        applies = f.metadata.get("applies")
        value = getattr(obj, f.name)
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        if not applies or value == default:
            continue
        for sibling, allowed in applies.items():
            now = getattr(obj, sibling)
            check(now in allowed, f"{prefix}{f.name}", f"applies to {prefix}{sibling}="
                  f"{'|'.join(allowed)} only, not {prefix}{sibling}={now}", value)
