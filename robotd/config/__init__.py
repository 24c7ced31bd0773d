"""Typed, validated configuration (see loader.py for the precedence rules)."""

from robotd.config.loader import dump_toml, load_config
from robotd.config.schema import Config

__all__ = ["Config", "dump_toml", "load_config"]
