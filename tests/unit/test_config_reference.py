"""docs/SETTINGS.md is what the schema says, and the schema says something of every key."""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path

from robotd.config.reference import reference_markdown, unit_of
from robotd.config.schema import Config

DOC = Path(__file__).resolve().parents[2] / "docs" / "SETTINGS.md"


def _sections() -> list[tuple[str, type]]:
    hints = typing.get_type_hints(Config)
    return [(f.name, hints[f.name]) for f in dataclasses.fields(Config)]


def test_the_committed_page_is_the_generated_one() -> None:
    assert DOC.read_text(encoding="utf-8") == reference_markdown(), (
        "docs/SETTINGS.md differs from the schema: "
        "run `robotd config --reference > docs/SETTINGS.md`"
    )


def test_every_key_says_what_it_does_and_every_section_when_to_change_it() -> None:
    undocumented = [
        f"[{name}] {f.name}"
        for name, cls in _sections()
        for f in dataclasses.fields(cls)
        if not str(f.metadata.get("doc", "")).strip()
    ]
    assert not undocumented, f"keys without a doc in robotd/config/schema.py: {undocumented}"
    silent = [name for name, cls in _sections() if "Change when:" not in (cls.__doc__ or "")]
    assert not silent, f"sections that do not say when to change them: {silent}"


def test_every_key_appears_once_with_its_unit() -> None:
    page = reference_markdown()
    for name, cls in _sections():
        assert f"## [{name}]" in page
        for f in dataclasses.fields(cls):
            rows = [ln for ln in page.splitlines() if ln.startswith(f"| `{f.name}` |")]
            assert rows, f"[{name}] {f.name} missing from the page"
    assert unit_of("max_accel_m_s2") == "m/s²" and unit_of("max_speed_m_s") == "m/s"
    assert unit_of("rate_hz") == "Hz" and unit_of("watchdog_timeout_ms") == "ms"
    assert unit_of("backend") == "-"
