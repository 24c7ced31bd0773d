"""Load the TOML config into :class:`~robotd.config.schema.Config`, validated.

Precedence, highest first (as the usual command-line tools have it):

1. CLI overrides: ``--set section.key=value`` (value in TOML syntax; bare words are strings);
2. environment: ``ROBOTD_<SECTION>__<KEY>=value`` (e.g. ``ROBOTD_IMU__RATE_HZ=400``);
3. the TOML file given with ``--config``;
4. the defaults in schema.py (the simulated robot).

Every error is a :class:`~robotd.errors.ConfigError` whose one-line message names the
key, the bad value and what is allowed; unknown keys are errors (with a suggestion).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
import tomllib
import types
import typing
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from robotd.config.schema import Config
from robotd.errors import ConfigError

ENV_PREFIX = "ROBOTD_"


def _parse_scalar(text: str) -> Any:
    """A TOML value if the text is one (``400``, ``true``, ``[1, 2]``), else the text itself.

    Raises ConfigError for text that the parser cannot take at all: arrays nested past its
    recursion limit, integers past the interpreter's 4300 digits.
    """
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
    except RecursionError:
        raise ConfigError(f"value {text[:40]!r}...: arrays nested too deeply to parse") from None
    except ValueError:  # int()'s digit limit, which tomllib lets through
        raise ConfigError(f"value {text[:40]!r}...: a number too long to parse") from None


def _suggest(name: str, known: Iterable[str]) -> str:
    close = difflib.get_close_matches(name, list(known), n=1)
    return f"; did you mean {close[0]!r}?" if close else ""


def _merge(base: dict[str, Any], key_path: str, value: Any) -> None:
    section, _, key = key_path.partition(".")
    if not key:
        raise ConfigError(f"override {key_path!r} must look like section.key=value")
    base.setdefault(section, {})
    if not isinstance(base[section], dict):
        raise ConfigError(f"[{section}] must be a table, got {base[section]!r}")
    base[section][key] = value


def _env_overrides(env: Mapping[str, str]) -> list[tuple[str, Any]]:
    out = []
    for name, text in env.items():
        if name.startswith(ENV_PREFIX) and "__" in name:
            section, _, key = name[len(ENV_PREFIX) :].partition("__")
            out.append((f"{section.lower()}.{key.lower()}", _parse_scalar(text)))
    return out


def _coerce(where: str, value: Any, hint: Any) -> Any:
    """Check ``value`` against the annotation ``hint``; int is accepted where float is."""
    origin = typing.get_origin(hint)
    if origin is list:
        (item,) = typing.get_args(hint)
        if not isinstance(value, list):
            raise ConfigError(f"{where} = {value!r}: expected a list of {item.__name__}")
        return [_coerce(f"{where}[{i}]", v, item) for i, v in enumerate(value)]
    if origin in (typing.Union, types.UnionType):
        errors = []
        for option in typing.get_args(hint):
            try:
                return _coerce(where, value, option)
            except ConfigError as err:
                errors.append(str(err))
        raise ConfigError(errors[0])
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where} = {value!r}: expected a number")
        try:
            number = float(value)
        except OverflowError:  # an integer of hundreds of digits
            raise ConfigError(
                f"{where} = an integer of {len(str(abs(value)))} digits: too large for a number"
            ) from None
        # TOML has nan and inf literals; no setting means either, and NaN passes every
        # min/max comparison.
        if not math.isfinite(number):
            raise ConfigError(f"{where} = {value!r}: expected a finite number")
        return number
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} = {value!r}: expected an integer")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} = {value!r}: expected true or false")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} = {value!r}: expected a string")
        return value
    raise ConfigError(f"{where}: unsupported type {hint!r} in the schema")  # a bug in schema.py


def _check_limits(where: str, value: Any, meta: Mapping[str, Any]) -> None:
    items = value if isinstance(value, list) else [value]
    for v in items:
        if meta.get("choices") is not None and v not in meta["choices"]:
            allowed = ", ".join(repr(c) for c in meta["choices"])
            raise ConfigError(f"{where} = {v!r}: must be one of {allowed}")
        if meta.get("min") is not None and v < meta["min"]:
            raise ConfigError(f"{where} = {v!r}: must be >= {meta['min']}")
        if meta.get("max") is not None and v > meta["max"]:
            raise ConfigError(f"{where} = {v!r}: must be <= {meta['max']}")


def _build_section(name: str, cls: type, data: Mapping[str, Any]) -> Any:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in data.items():
        where = f"[{name}] {key}"
        if key not in fields:
            raise ConfigError(
                f"unknown key {where}{_suggest(key, fields)} (known: {', '.join(fields)})"
            )
        coerced = _coerce(where, value, hints[key])
        _check_limits(where, coerced, fields[key].metadata)
        kwargs[key] = coerced
    return cls(**kwargs)


def config_from_dict(data: Mapping[str, Any]) -> Config:
    """Validate a nested mapping (as parsed from TOML) into a :class:`Config`."""
    hints = typing.get_type_hints(Config)
    sections = {f.name for f in dataclasses.fields(Config)}
    kwargs = {}
    for name, body in data.items():
        if name not in sections:
            raise ConfigError(
                f"unknown section [{name}]{_suggest(name, sections)} (known: {', '.join(sorted(sections))})"
            )
        if not isinstance(body, Mapping):
            raise ConfigError(f"[{name}] must be a table of keys, got {body!r}")
        kwargs[name] = _build_section(name, hints[name], body)
    return Config(**kwargs)


def parse_toml(
    data: bytes | str, source: str = "<config>", *, what: str = "config file"
) -> dict[str, Any]:
    """Parse TOML text (UTF-8 bytes or str); ConfigError "``what`` ``source`` is not ..." if
    it is not TOML.

    Refused with the reason: bytes that are not UTF-8, TOML syntax errors (line and column),
    integers longer than the interpreter converts (4300 digits), and arrays or inline tables
    nested too deeply for the parser (its recursion limit).
    """
    if isinstance(data, bytes | bytearray):
        try:
            text = bytes(data).decode("utf-8")
        except UnicodeDecodeError as err:
            raise ConfigError(
                f"{what} {source} is not UTF-8 text (byte 0x{err.object[err.start]:02x} "
                f"at offset {err.start})"
            ) from None
    else:
        text = data
    try:
        return tomllib.loads(text)
    except ValueError as err:  # TOMLDecodeError, and int()'s digit limit that tomllib lets out
        reason = str(err).split("; use sys.set_int_max_str_digits")[0]
        raise ConfigError(f"{what} {source} is not valid TOML: {reason}") from None
    except RecursionError:  # tomllib parses nested arrays and inline tables recursively
        raise ConfigError(
            f"{what} {source} is not TOML this parser reads: arrays or inline tables "
            "nested too deeply"
        ) from None


def read_toml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Parse a TOML file; ConfigError naming the file for a missing file or a syntax error."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise ConfigError(
            f"config file {p} does not exist; pass an existing --config FILE"
        ) from None
    except PermissionError as err:
        raise ConfigError(f"config file {p} is not readable by this user ({err})") from err
    except IsADirectoryError:
        raise ConfigError(f"config file {p} is a directory; pass a TOML file") from None
    return parse_toml(data, str(p))


def config_from_toml(data: bytes | str, source: str = "<config>") -> Config:
    """Validate TOML text into a :class:`Config` (what :func:`load_config` does with a file).

    Every problem, from undecodable bytes to an out-of-range value, is a ConfigError.
    """
    return config_from_dict(parse_toml(data, source))


def load_config(
    path: str | os.PathLike[str] | None = None,
    *,
    env: Mapping[str, str] | None = None,
    overrides: Iterable[str] = (),
    base_toml: str | None = None,
) -> Config:
    """Load defaults < ``base_toml`` < file < environment < CLI ``overrides``
    (``"section.key=value"``). ``base_toml``: a whole configuration as TOML text (a match
    log's, for a replay), refused like a file."""
    data: dict[str, Any] = parse_toml(base_toml, "<logged config>") if base_toml else {}
    if path is not None:
        for section, table in read_toml(path).items():
            if isinstance(table, dict) and isinstance(data.get(section), dict):
                data[section].update(table)
            else:
                data[section] = table
    for key_path, value in _env_overrides(os.environ if env is None else env):
        _merge(data, key_path, value)
    for item in overrides:
        key_path, sep, text = item.partition("=")
        if not sep:
            raise ConfigError(f"override {item!r} must look like section.key=value")
        _merge(data, key_path.strip(), _parse_scalar(text.strip()))
    return config_from_dict(data)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)


def dump_toml(config: Config) -> str:
    """The config as TOML text, each key with its doc and constraints as a comment."""
    lines = []
    for sec in dataclasses.fields(config):
        body = getattr(config, sec.name)
        lines.append(f"[{sec.name}]")
        for f in dataclasses.fields(body):
            meta = f.metadata
            notes = [meta.get("doc") or ""]
            if meta.get("choices"):
                notes.append("one of " + ", ".join(map(repr, meta["choices"])))
            for bound in ("min", "max"):
                if meta.get(bound) is not None:
                    notes.append(f"{bound} {meta[bound]}")
            comment = "; ".join(n for n in notes if n)
            line = f"{f.name} = {_toml_value(getattr(body, f.name))}"
            lines.append(f"{line}  # {comment}" if comment else line)
        lines.append("")
    return "\n".join(lines)
