"""What each setting is for, declared where the setting is: on the schema's fields.

Every cache key of vdiff (a run's folder, a trained model, a table cell's record, a planner
row of the comparison, a baseline's checkpoint) is a selection of one config by these
declarations (``vdiff.config.identity``), so no module keeps its own list of keys to leave
out. A field's declaration is inherited by the fields of its section unless they declare
their own:

- ``MODEL``: what the model is: changes the trained weights.
- ``EVALUATION``: how it is evaluated: changes a result, never the weights.
- ``MACHINE``: where and how fast it runs, how it is watched: changes neither.
- ``LABEL``: a name whose meaning is already resolved into other settings (``budget=cpu``
  is its ``train.*`` values): two configs that differ only here compute the same thing.

and three refinements:

- ``neutral``: a setting added after results were recorded, with the value that computes
  what was computed before it existed. Left out of every plain form while it holds that
  value, so keys made before it existed still match.
- ``resumable``: a model setting a resumed run may change (how long it trains).
- ``model_if``: an evaluation setting that becomes a model setting when the boolean setting
  it names (a dotted key from the config's root) is on.
"""

from __future__ import annotations

import dataclasses
from typing import Any

MODEL = "model"
EVALUATION = "evaluation"
MACHINE = "machine"
LABEL = "label"
ROLES = (MODEL, EVALUATION, MACHINE, LABEL)

#: The version of the keys these declarations derive. A change of any declaration that
#: changes a committed key bumps it, and ``vdiff migrate`` rewrites the committed results.
#: 1: each module's own key lists; 2: every key from the schema's declarations; 3: the
#: planner's settings in parts (``eval.planner.scorer`` / ``replan`` / ``goals``).
KEY_VERSION = 3

_UNSET = object()


def setting(default: Any = dataclasses.MISSING, *, factory: Any = dataclasses.MISSING,
            role: str | None = None, neutral: Any = _UNSET, resumable: bool = False,
            model_if: str | None = None, help: str | None = None,
            applies: dict[str, tuple[str, ...]] | None = None) -> Any:
    """A dataclass field with its declaration (see the module's doc), and for the command
    line, its ``help`` (its choices are its type's, vdiff.config.choices). ``applies``: the
    setting may leave its default only while each named sibling field holds one of its
    values (``{"kind": ("learned",)}``; ``checks.check_applies``)."""
    if role is not None and role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}, got {role!r}")
    meta: dict[str, Any] = {}
    if role is not None:
        meta["role"] = role
    if neutral is not _UNSET:
        meta["neutral"] = neutral
    if resumable:
        meta["resumable"] = True
    if model_if:
        meta["model_if"] = model_if
    if help:
        meta["help"] = help
    if applies:
        meta["applies"] = applies
    return dataclasses.field(default=default, default_factory=factory, metadata=meta)


def section_type(f: dataclasses.Field | None) -> type | None:
    """The dataclass a field holds, when it is a section of the schema."""
    if f is None:
        return None
    factory = f.default_factory
    return factory if isinstance(factory, type) and dataclasses.is_dataclass(factory) else None


def _lookup(plain: Any, dotted: str) -> Any:
    for key in dotted.split("."):
        plain = plain.get(key) if isinstance(plain, dict) else None
    return plain


def select(plain: dict[str, Any], schema: type, roles: set[str] | frozenset[str], *,
           resumable: bool = True) -> dict[str, Any]:
    """The settings of ``plain`` (a config of ``schema`` as nested dicts) whose role is one of
    ``roles``, less those at their neutral value (and less the resumable ones when
    ``resumable=False``); a new dict. Keys the schema does not know (a config written by an
    older vdiff) take their section's role."""
    return _select(plain, schema, frozenset(roles), resumable, plain, MODEL)


def _select(node: dict[str, Any], cls: type | None, roles: frozenset[str], resumable: bool,
            root: dict[str, Any], inherited: str) -> dict[str, Any]:
    fields = {f.name: f for f in dataclasses.fields(cls)} if cls is not None else {}
    out: dict[str, Any] = {}
    for key, value in node.items():
        f = fields.get(key)
        meta = f.metadata if f is not None else {}
        if "neutral" in meta and value == meta["neutral"]:
            continue
        role = meta.get("role", inherited)
        if meta.get("model_if") and _lookup(root, meta["model_if"]):
            role = MODEL
        sub = section_type(f)
        if isinstance(value, dict) and (sub is not None or f is None):
            inner = _select(value, sub, roles, resumable, root, role)
            if inner or role in roles:
                out[key] = inner
        elif role in roles and (resumable or not meta.get("resumable")):
            out[key] = value
    return out


def omit_neutral(plain: dict[str, Any], schema: type) -> dict[str, Any]:
    """``plain`` without the settings that hold their ``neutral`` value (a new dict)."""
    return select(plain, schema, frozenset(ROLES))


def not_kept(schema: type, roles: set[str] | frozenset[str], *, resumable: bool = True,
             prefix: str = "", inherited: str = MODEL) -> tuple[str, ...]:
    """The dotted keys that ``select(..., roles, resumable=resumable)`` may leave out (whole
    sections by their name when nothing of them is kept), for messages that say what may
    differ. Conditional ones (``model_if``) are listed."""
    out: list[str] = []
    for f in dataclasses.fields(schema):
        role = f.metadata.get("role", inherited)
        sub = section_type(f)
        dotted = f"{prefix}{f.name}"
        if sub is not None:
            inner = not_kept(sub, roles, resumable=resumable, prefix=dotted + ".", inherited=role)
            whole = role not in roles and not _keeps_any(sub, roles, resumable, role)
            out += [dotted] if whole else inner
        elif role not in roles or (not resumable and f.metadata.get("resumable")) \
                or f.metadata.get("model_if"):
            out.append(dotted)
    return tuple(out)


def _keeps_any(schema: type, roles: frozenset[str] | set[str], resumable: bool,
               inherited: str) -> bool:
    for f in dataclasses.fields(schema):
        role = f.metadata.get("role", inherited)
        sub = section_type(f)
        if sub is not None:
            if _keeps_any(sub, roles, resumable, role):
                return True
        elif role in roles and (resumable or not f.metadata.get("resumable")):
            return True
    return False
