"""The settings reference (docs/SETTINGS.md), generated from the schema so it never drifts.

Every key of every section with its type, default, unit, limits and what it does, read
from :mod:`robotd.config.schema` (the ``opt`` metadata and the section docstrings).
``robotd config --reference`` prints it; ``tests/unit/test_config_reference.py`` fails
when the committed page differs from what this module makes.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any, Final

from robotd.config.schema import Config

# A key's unit, from how its name ends (the schema's convention: keys say their unit).
# Longest suffix first: "_m_s2" before "_m_s" before "_s".
UNIT_SUFFIXES: Final[tuple[tuple[str, str], ...]] = (
    ("_rad_s2", "rad/s²"),
    ("_m_s2", "m/s²"),
    ("_sqrt_s", "per √s"),
    ("_rad_s", "rad/s"),
    ("_deg_s", "°/s"),
    ("_m_s", "m/s"),
    ("_1_s", "1/s"),
    ("_dps", "°/s"),
    ("_deg", "°"),
    ("_rad", "rad"),
    ("_hz", "Hz"),
    ("_ms", "ms"),
    ("_px", "px"),
    ("_m", "m"),
    ("_s", "s"),
    ("_g", "g"),
    ("fps", "frames/s"),
)


def unit_of(key: str) -> str:
    """The unit a key's name says (``"-"`` when it says none)."""
    for suffix, unit in UNIT_SUFFIXES:
        if key.endswith(suffix):
            return unit
    return "-"


def _default(f: dataclasses.Field[Any]) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    factory: Any = f.default_factory
    return factory()


def _type_name(hint: Any) -> str:
    name = getattr(hint, "__name__", None)
    if typing.get_origin(hint) is list:
        (item,) = typing.get_args(hint)
        return f"list of {getattr(item, '__name__', item)}"
    return str(name or hint)


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return repr(value)


def _limits(meta: typing.Mapping[str, Any]) -> str:
    if meta.get("choices"):
        return "one of " + ", ".join(_toml(c) for c in meta["choices"])
    lo, hi = meta.get("min"), meta.get("max")
    if lo is not None and hi is not None:
        return f"{lo:g} .. {hi:g}"
    if lo is not None:
        return f">= {lo:g}"
    if hi is not None:
        return f"<= {hi:g}"
    return "-"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def reference_markdown() -> str:
    """The whole reference page (Markdown)."""
    lines = [
        "# Settings reference",
        "",
        "Every key robotd's config accepts: one TOML file (`--config FILE`), overridden by",
        "environment variables `ROBOTD_<SECTION>__<KEY>` and then by `--set section.key=value`.",
        "The defaults are the simulated robot (`robotd sim`); `systemd/robotd.toml` is a real",
        "robot's example. Unknown keys, wrong types and values outside the limits are refused",
        "with the key, the value and what is allowed. Lists take their limits per element.",
        "",
        "Generated from `robotd/config/schema.py` by `robotd config --reference`; a test fails",
        "when this page and the schema differ (regenerate: "
        "`robotd config --reference > docs/SETTINGS.md`).",
        "",
    ]
    section_hints = typing.get_type_hints(Config)
    for section in dataclasses.fields(Config):
        cls = section_hints[section.name]
        paragraphs = [" ".join(p.split()) for p in (cls.__doc__ or "").split("\n\n")]
        lines += [f"## [{section.name}]", ""]
        for paragraph in paragraphs:
            lines += [paragraph, ""]
        lines += [
            "| key | type | default | unit | limits | what it does |",
            "|---|---|---|---|---|---|",
        ]
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            default = _default(f)
            row = (
                f"`{f.name}`",
                _type_name(hints[f.name]),
                f"`{_toml(default)}`",
                unit_of(f.name),
                _limits(f.metadata),
                str(f.metadata.get("doc", "")),
            )
            lines.append("| " + " | ".join(_cell(c) for c in row) + " |")
        lines.append("")
    return "\n".join(lines)
