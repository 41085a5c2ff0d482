"""Compose ``conf/`` into a validated :class:`RunConfig`.

``conf/config.yaml`` holds the base values and the default choice of each group
(``variant``, ``maze``, ``param``, ``budget``; ``planner`` presets of ``eval.planner`` are
chosen only when asked for, e.g. ``planner=mppi``). A run is the merge, in this order, of the
schema, the base, the chosen group files and the ``key=value`` overrides; ``maze=medium``
picks a group file, ``train.lr=1e-3`` sets a value. No Hydra: plain OmegaConf.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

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


def _one_line(err: OmegaConfBaseException) -> str:
    key = getattr(err, "full_key", None) or getattr(err, "key", None) or "config"
    msg = str(err).splitlines()[0]
    return f"{key}: {msg}"


def _parse_overrides(overrides: Iterable[str]) -> tuple[dict[str, str], list[str]]:
    choices: dict[str, str] = {}
    dotted: list[str] = []
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"{item}: an override must look like key=value")
        key, value = item.split("=", 1)
        key = key.strip()
        if not key:
            raise ConfigError(f"{item}: empty key")
        if key in GROUPS:
            choices[key] = value.strip()
        else:
            dotted.append(f"{key}={value}")
    return choices, dotted


def compose(overrides: Iterable[str] = (), root: Path | None = None) -> DictConfig:
    """Merge schema, base, groups and overrides; raises ConfigError (one line) on any problem."""
    root = root or conf_dir()
    choices, dotted = _parse_overrides(overrides)
    try:
        schema = OmegaConf.structured(RunConfig)
        base = OmegaConf.load(root / "config.yaml")
        defaults = dict(base.pop("defaults", {}))
        unknown = set(choices) - set(GROUPS)
        if unknown:
            raise ConfigError(f"{sorted(unknown)[0]}: not a config group {GROUPS}")
        layers, per_maze = [schema, base], []
        for group in GROUPS:
            option = choices.get(group, defaults.get(group))
            if option is None:
                continue
            path = root / group / f"{option}.yaml"
            if not path.is_file():
                raise ConfigError(
                    f"{group}: unknown option {option!r}, choose from {group_options(group, root)}"
                )
            layer = OmegaConf.load(path)
            per_maze.append(layer.pop("per_maze", {}))
            layers.append(layer)
        # A group's `per_maze: {<maze>: {...}}` holds what it sets differently on one maze (a
        # budget's horizon and step count, measured per maze); it applies after every group
        # and before the command line's overrides.
        overrides = from_dotlist(dotted)
        maze = OmegaConf.merge(*layers, overrides).maze.name
        layers += [table[maze] for table in per_maze if maze in table]
        layers.append(overrides)
        return OmegaConf.merge(*layers)
    except OmegaConfBaseException as err:
        raise ConfigError(_one_line(err)) from None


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
            cfg = OmegaConf.merge(OmegaConf.structured(schema), OmegaConf.create(dict(cfg)))
        obj = OmegaConf.to_object(cfg)
    except OmegaConfBaseException as err:
        raise ConfigError(_one_line(err)) from None
    if not isinstance(obj, schema):  # pragma: no cover - the schema guarantees it
        raise ConfigError(f"config: expected a {schema.__name__}, got {type(obj).__name__}")
    return obj.validate()


def to_run_config(cfg: DictConfig | Mapping[str, Any]) -> RunConfig:
    """Resolve interpolations, build the dataclasses and validate ranges."""
    return to_validated(cfg, RunConfig)


def load_config(overrides: Iterable[str] = (), root: Path | None = None) -> RunConfig:
    """The validated config of a run: ``load_config(["maze=medium", "train.lr=1e-3"])``."""
    cfg = to_run_config(compose(overrides, root))
    presets = group_options("planner", root)
    for name in cfg.eval.also:
        if name not in presets:
            raise ConfigError(f"eval.also: unknown planner preset {name!r}, choose from {presets}")
    return cfg


def planner_preset(name: str, root: Path | None = None) -> Any:
    """The ``PlannerConfig`` of the preset ``conf/planner/<name>.yaml``, validated."""
    return load_config([f"planner={name}"], root).eval.planner


def config_to_dict(cfg: RunConfig) -> dict[str, Any]:
    """Plain, resolved containers (safe for ``torch.load(weights_only=True)`` and YAML),
    without the settings of ``schema.OMITTED_AT`` at their neutral values."""
    plain = OmegaConf.to_container(OmegaConf.structured(cfg), resolve=True)
    return omit_neutral(plain)  # type: ignore[arg-type]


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
