"""Compose ``conf/`` into a validated :class:`RunConfig`.

``conf/config.yaml`` holds the base values and the default choice of each group
(``variant``, ``maze``, ``param``, ``budget``, and ``planner``, the preset of ``eval.planner``:
open loop unless e.g. ``planner=vdiff``). A run is the merge, in this order, of the schema,
the base, the chosen group files, their entries for the run's maze (``per_maze``) and the
``key=value`` overrides; ``maze=medium`` picks a group file, ``train.lr=1e-3`` sets a value.
No Hydra: plain OmegaConf.
"""

from __future__ import annotations

import copy
import dataclasses
import enum
import functools
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from vdiff.config.planner import moved_keys, parts
from vdiff.config.schema import ConfigError, RunConfig, omit_neutral

GROUPS = ("variant", "maze", "param", "budget", "planner")  # merge order: later override earlier

T = TypeVar("T")


def conf_dir() -> Path:
    """The folder of YAML configs: ``$VDIFF_CONF_DIR`` or the repository's ``conf/``."""
    env = os.environ.get("VDIFF_CONF_DIR")
    path = Path(env) if env else Path(__file__).resolve().parents[2] / "conf"
    if not (path / "config.yaml").is_file():
        raise ConfigError(f"conf dir: no config.yaml in {path} (set VDIFF_CONF_DIR)")
    return path


def group_options(group: str, root: Path | None = None) -> list[str]:
    root = root or conf_dir()
    return sorted(p.stem for p in (root / group).glob("*.yaml"))


def one_line(err: OmegaConfBaseException) -> str:
    """An OmegaConf error as the one line ``key: message`` every config error is."""
    key = getattr(err, "full_key", None) or getattr(err, "key", None) or "config"
    msg = str(err).splitlines()[0]
    return f"{key}: {msg}"


def _parse_overrides(overrides: Iterable[str], groups: Iterable[str],
                     refuse: Mapping[str, str]) -> tuple[dict[str, str], list[str]]:
    choices: dict[str, str] = {}
    dotted: list[str] = []
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"{item}: an override must look like key=value")
        key, value = item.split("=", 1)
        key = key.strip()
        if not key:
            raise ConfigError(f"{item}: empty key")
        if key in refuse:
            raise ConfigError(f"{key}: {refuse[key]}")
        if key in groups:
            choices[key] = value.strip()
        else:
            dotted.append(f"{key}={value}")
    return choices, dotted


def compose_layers(schema: type, base: DictConfig, groups: Mapping[str, Path | Mapping[str, Any]],
                   overrides: Iterable[str] = (), *, record: Iterable[str] = (),
                   fixed: Mapping[str, Any] | None = None, refuse: Mapping[str, str] | None = None,
                   maze_key: str = "maze.name", variant_key: str | None = None,
                   every_maze: Iterable[str] = (), what: str = "") -> DictConfig:
    """The one composition of every config vdiff has (runs, baselines, dynamics models):
    the ``schema``, its ``base`` values, the chosen option of each group in order, the
    groups' ``per_maze`` entries for the config's maze, their ``per_variant`` entries for
    its variant (``variant_key``) and maze, then the ``key=value`` overrides.

    A group's options are the YAML files of a folder (the runs' ``conf/maze/`` ...) or a
    table of configs (a baseline's ``budgets:``, popped from its base by the caller); an
    option's ``extends: <other option>`` merges that one first. ``group=option`` on the
    command line picks one; otherwise the base's ``defaults:`` entry or, for a table, the
    base's own value of that key. An option of a group in ``every_maze`` that has a
    ``per_maze`` table must name the config's maze in it (its settings are chosen per maze:
    a maze it was not chosen on is refused, not given the base alone). Groups in ``record``
    keep their chosen option's name as that key's value; ``fixed`` values are set after the
    groups; keys in ``refuse`` may not be overridden (the message says why). Any problem is
    one ConfigError line naming the key."""
    refuse = dict(refuse or {})
    choices, dotted = _parse_overrides(overrides, groups, refuse)
    try:
        base = base.copy()
        defaults = dict(base.pop("defaults", {}) or {})
        layers: list[Any] = [_structured(schema)]
        layers.append(base)
        per_maze: dict[str, Any] = {}
        per_variant: dict[str, Any] = {}
        chosen: dict[str, str] = {}
        for group, source in groups.items():
            option = choices.get(group, defaults.get(group))
            if option is None and not isinstance(source, Path):
                option = base.get(group)
            if option is None:
                continue
            table = _Folder(source) if isinstance(source, Path) else source
            if option not in table:
                raise ConfigError(f"{group}: unknown option {option!r}{what}, choose from "
                                  f"{sorted(table)}")
            own, per_maze[group], per_variant[group] = _split(_table_option(table, option, group))
            layers.append(own)
            chosen[group] = option
        # A group's `per_maze: {<maze>: {...}}` holds what it sets differently on one maze (a
        # budget's horizon and step count, measured per maze); it applies after every group
        # and before the command line's overrides. `per_variant: {<variant>: {<maze>: ...}}`
        # is what one variant sets differently on one maze (Diffuser's own horizon, with
        # the step count of the same training time), applied after every `per_maze`.
        late = OmegaConf.create({**{g: chosen[g] for g in record if g in chosen},
                                 **dict(fixed or {})})
        command_line = from_dotlist(dotted)
        # Which maze and variant: read from the layers without the schema's, as merging
        # onto the structured schema (a deep copy of every node) is most of a compose's cost.
        unstructured = OmegaConf.merge(*layers[1:], late, command_line)

        def chosen_value(key: str) -> Any:
            value = OmegaConf.select(unstructured, key)
            return OmegaConf.select(layers[0], key) if value is None else value

        maze = chosen_value(maze_key)
        for group in every_maze:
            table = per_maze.get(group)
            if table and maze not in table:
                raise ConfigError(f"{group}: {chosen[group]} has no per_maze entry for maze "
                                  f"{maze!r} (it has {', '.join(table)})")
        layers += [table[maze] for table in per_maze.values() if maze in table]
        variant = chosen_value(variant_key) if variant_key else None
        if variant is not None:
            layers += [table[variant][maze] for table in per_variant.values()
                       if maze in (table.get(variant) or {})]
        return OmegaConf.merge(*layers, late, command_line)
    except OmegaConfBaseException as err:
        raise ConfigError(one_line(err)) from None


def _split(layer: DictConfig) -> tuple[DictConfig, Any, Any]:
    """A group option's own values, its ``per_maze`` and its ``per_variant`` tables."""
    return layer, layer.pop("per_maze", {}), layer.pop("per_variant", {})


def _stamp(path: Path) -> tuple[int, int]:
    stat = path.stat()
    return stat.st_mtime_ns, stat.st_size


class _Folder(Mapping):
    """A group's folder as the table of its options: ``name`` -> its YAML file's content."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder

    def __getitem__(self, option: str) -> dict[str, Any]:
        path = self.folder / f"{option}.yaml"
        if not path.is_file():
            raise KeyError(option)
        return OmegaConf.to_container(_option_file(path, _stamp(path)))

    def __iter__(self):
        return (p.stem for p in sorted(self.folder.glob("*.yaml")))

    def __len__(self) -> int:
        return sum(1 for _ in self)


@functools.lru_cache(maxsize=512)
def _option_file(path: Path, stamp: tuple[int, int]) -> DictConfig:
    """A group's YAML file, parsed once per content stamp (a table composes hundreds of
    configs from the same few files). Never changed by its users: read as a copy
    (``_Folder``), like the cached schema below."""
    return OmegaConf.load(path)


@functools.cache
def _structured(schema: type) -> DictConfig:
    """The schema's defaults as a config, built once per schema: building it walks every
    dataclass (~0.2 s for RunConfig), and a table composes hundreds of configs.
    ``OmegaConf.merge`` copies its inputs, so the cached node is never changed."""
    return OmegaConf.structured(schema)


def plain(obj: Any) -> Any:
    """A validated config dataclass as plain dicts, lists and scalars (what
    ``OmegaConf.to_container(OmegaConf.structured(obj))`` gives, without building a config)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, list | tuple):
        return [plain(v) for v in obj]
    if isinstance(obj, Mapping):
        return {k: plain(v) for k, v in obj.items()}
    if isinstance(obj, enum.Enum):  # a choice (vdiff.config.choices): its name, a plain str
        return obj.value
    return obj


def _table_option(table: Mapping[str, Any], option: str, group: str) -> DictConfig:
    """A table's option; ``extends: <other option>`` merges that one first (a GPU budget
    that is the cpu budget on another device, a planner preset built on another)."""
    entry = dict(table[option] or {})
    parent = entry.pop("extends", None)
    if parent is None:
        return OmegaConf.create(entry)
    if parent not in table or parent == option:
        raise ConfigError(f"{group}.{option}.extends: no option {parent!r}, choose from "
                          f"{sorted(set(table) - {option})}")
    inherited = OmegaConf.to_container(_table_option(table, parent, group))
    own = {k: v for k, v in entry.items() if k not in ("per_maze", "per_variant")}
    for name in ("per_maze", "per_variant"):  # the option's own values beat its parent's
        for key, layer in (inherited.get(name) or {}).items():  # per-maze ones too
            inherited[name][key] = _without(layer or {}, own)
    return OmegaConf.merge(OmegaConf.create(inherited), entry)


def _without(layer: Mapping[str, Any], own: Mapping[str, Any]) -> dict[str, Any]:
    """``layer`` less every leaf that ``own`` sets."""
    out = {}
    for key, value in layer.items():
        if key in own and isinstance(value, Mapping) and isinstance(own[key], Mapping):
            out[key] = _without(value, own[key])
        elif key not in own:
            out[key] = value
    return out


def compose(overrides: Iterable[str] = (), root: Path | None = None) -> DictConfig:
    """A run's config (``RunConfig``): ``conf/config.yaml``, its groups' files and the
    overrides (``compose_layers``); raises ConfigError (one line) on any problem."""
    root = root or conf_dir()
    try:
        base = OmegaConf.load(root / "config.yaml")
    except OmegaConfBaseException as err:
        raise ConfigError(one_line(err)) from None
    return compose_layers(RunConfig, base, {g: root / g for g in GROUPS}, overrides,
                          variant_key="variant.name", every_maze=("planner",),
                          refuse=moved_keys())


def from_dotlist(dotted: Iterable[str]) -> DictConfig:
    """``OmegaConf.from_dotlist``, with a value that is not YAML (``model.dim_mults=[1,2``)
    refused in one line naming its key instead of a parser traceback."""
    import yaml

    layers = []
    for item in dotted:
        try:
            layers.append(OmegaConf.from_dotlist([item]))
        except yaml.YAMLError as err:
            key, value = item.split("=", 1)
            raise ConfigError(f"{key}: {value!r} is not a valid YAML value "
                              f"({str(err).splitlines()[0]})") from None
    return OmegaConf.merge(*layers) if layers else OmegaConf.create({})


def to_validated(cfg: DictConfig | Mapping[str, Any], schema: type[T]) -> T:
    """Resolve interpolations, build the ``schema`` dataclasses (a plain mapping is merged
    onto the schema first) and validate ranges; any failure is a one-line ConfigError."""
    try:
        if not isinstance(cfg, DictConfig):
            cfg = OmegaConf.merge(_structured(schema), OmegaConf.create(dict(cfg)))
        obj = OmegaConf.to_object(cfg)
    except OmegaConfBaseException as err:
        raise ConfigError(one_line(err)) from None
    if not isinstance(obj, schema):  # pragma: no cover - the schema guarantees it
        raise ConfigError(f"config: expected a {schema.__name__}, got {type(obj).__name__}")
    return _plain_choices(obj).validate()


def _plain_choices(obj: Any) -> Any:
    """``obj`` with every choice (a member of a vdiff.config.choices enum, which OmegaConf
    has checked) replaced by its plain string, in place: the code, the checkpoints and
    torch's weights-only loader see the strings they always saw."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if isinstance(value, enum.Enum):
            setattr(obj, f.name, value.value)
        elif dataclasses.is_dataclass(value):
            _plain_choices(value)
    return obj


def to_run_config(cfg: DictConfig | Mapping[str, Any]) -> RunConfig:
    """Resolve interpolations, build the dataclasses and validate ranges; a stored config
    (a checkpoint's, a release's) with its planner in the flat form of key version 2 is
    read in parts (``planner.parts``)."""
    return to_validated(cfg if isinstance(cfg, DictConfig) else stored(cfg), RunConfig)


def stored(config: Mapping[str, Any]) -> dict[str, Any]:
    """A stored run config (plain dicts) with ``eval.planner`` in parts: a new dict when
    it was flat, else ``config``."""
    planner = (config.get("eval") or {}).get("planner")
    if not isinstance(planner, Mapping) or parts(dict(planner)) == planner:
        return dict(config)
    return {**config, "eval": {**config["eval"], "planner": parts(dict(planner))}}


def load_config(overrides: Iterable[str] = (), root: Path | None = None) -> RunConfig:
    """The validated config of a run: ``load_config(["maze=medium", "train.lr=1e-3"])``.
    A new object each call, composed once per (overrides, conf/ files' content stamps): the
    table resolves the same cells many times, and composing is ~0.1-0.3 s each."""
    root = Path(root) if root is not None else conf_dir()
    stamps = tuple((str(p), *_stamp(p)) for p in sorted(root.rglob("*.yaml")))
    return copy.deepcopy(_load_config(tuple(overrides), root, stamps))


@functools.lru_cache(maxsize=256)
def _load_config(overrides: tuple[str, ...], root: Path, stamps: tuple) -> RunConfig:
    cfg = to_run_config(compose(overrides, root))
    presets = group_options("planner", root)
    for name in cfg.eval.also:
        if name not in presets:
            raise ConfigError(f"eval.also: unknown planner preset {name!r}, choose from {presets}")
        try:  # on this maze (a preset without an entry for it): before any training
            planner_preset(name, cfg, root)
        except ConfigError as err:
            raise ConfigError(f"eval.also: {err}") from None
    return cfg


def planner_preset(name: str, run: RunConfig | None = None, root: Path | None = None) -> Any:
    """The ``PlannerConfig`` of the preset ``conf/planner/<name>.yaml`` as ``run`` (its maze
    and budget; default: the default run's) would evaluate with it, validated."""
    where = [] if run is None else [f"maze={run.maze.name}", f"budget={run.budget.name}"]
    return load_config([*where, f"planner={name}", "eval.also=[]"], root).eval.planner


def config_to_dict(cfg: RunConfig) -> dict[str, Any]:
    """Plain, resolved containers (safe for ``torch.load(weights_only=True)`` and YAML),
    without the settings declared with a ``neutral`` value (``config.roles``) at that value."""
    return omit_neutral(plain(cfg))


def config_to_yaml(cfg: RunConfig) -> str:
    return OmegaConf.to_yaml(config_to_dict(cfg))


def differences(old: Any, new: Any, prefix: str = "") -> list[tuple[str, Any, Any]]:
    """``(dotted key, old value, new value)`` for every leaf where two nested dicts differ."""
    if isinstance(old, Mapping) and isinstance(new, Mapping):
        out: list[tuple[str, Any, Any]] = []
        for key in sorted(set(old) | set(new)):
            out += differences(old.get(key), new.get(key), f"{prefix}{key}.")
        return out
    return [] if old == new else [(prefix.rstrip("."), old, new)]
