"""Typed configuration: schemas (``schema``) and composition of ``conf/`` (``loading``)."""

from vdiff.config.loading import (
    compose,
    config_to_dict,
    config_to_yaml,
    differences,
    load_config,
    to_run_config,
)
from vdiff.config.schema import ConfigError, RunConfig

__all__ = [
    "ConfigError",
    "RunConfig",
    "compose",
    "config_to_dict",
    "config_to_yaml",
    "differences",
    "load_config",
    "to_run_config",
]
