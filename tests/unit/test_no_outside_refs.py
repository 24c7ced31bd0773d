"""The code stands alone: no file from outside the repository, no session or issue history.

Checked over the code, tests, scripts, config examples and build files (the docs have
their own check, tests/unit/test_docs_rules.py): no "session N", "issue N" or "turn N"
(history is git's), no design or style note that is not in the repository, no source
document's file name (cite the paper or the report by title and section), no notes file
that does not exist (point at the module or test that defines the convention). The
rules are in tests/outside_refs.py.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from tests.outside_refs import HISTORY, OUTSIDE_FILES, compile_rules, why

ROOT = Path(__file__).resolve().parents[2]
SCANNED = (
    "robotd",
    "firmware_iface",
    "tests",
    "systemd",
    "scripts",
    "models",
    ".ci",
    "pyproject.toml",
    "Makefile",
)
SKIP_DIRS = frozenset(
    {"__pycache__", ".mypy_cache", ".pytest_cache", ".ruff_cache", ".hypothesis", "build"}
)
FORBIDDEN = {**HISTORY, **OUTSIDE_FILES}
PATTERN = compile_rules(FORBIDDEN)
# Being edited elsewhere right now; their owners drop each entry once its file is clean
# (test_pending_files_still_have_hits says when).
PENDING: frozenset[str] = frozenset()


def _files() -> Iterator[Path]:
    for name in SCANNED:
        top = ROOT / name
        if top.is_file():
            yield top
        elif top.is_dir():
            for path in sorted(top.rglob("*")):
                dirs = path.relative_to(ROOT).parts[:-1]
                skipped = SKIP_DIRS.intersection(dirs) or any(d.endswith(".egg-info") for d in dirs)
                if path.is_file() and not skipped:
                    yield path


def _text(path: Path) -> str | None:
    """The file as text, or None for a binary file (a NUL byte in its first 8 KiB)."""
    data = path.read_bytes()
    if b"\0" in data[:8192]:
        return None
    return data.decode("utf-8", errors="replace")


def _hits() -> dict[str, list[str]]:
    """Repository path -> its offending lines as ``path:line: match: why``."""
    found: dict[str, list[str]] = {}
    for path in _files():
        rel = path.relative_to(ROOT).as_posix()
        text = _text(path)
        if text is None:
            continue
        for number, line in enumerate(text.splitlines(), start=1):
            for m in PATTERN.finditer(line):
                reason = why(FORBIDDEN, m.group(0))
                found.setdefault(rel, []).append(f"{rel}:{number}: {m.group(0)!r}: {reason}")
    return found


def test_no_history_and_no_files_from_outside_the_repository() -> None:
    bad = [line for rel, lines in sorted(_hits().items()) if rel not in PENDING for line in lines]
    assert not bad, "\n".join(bad)


def test_pending_files_still_have_hits() -> None:
    clean = sorted(PENDING - set(_hits()))
    assert not clean, f"clean now, drop them from PENDING: {clean}"


def test_the_patterns_catch_what_they_should_and_not_return_0() -> None:
    # joined from pieces: this file must not contain what the check looks for
    caught = [
        "(iss" + "ue 7)",
        "Iss" + "ue 5's target",
        "sess" + "ion 8",
        "see DES" + "IGN.md section 4",
        "STY" + "LE.md point 2",
        "see" + "ds/000 eq. 7",
        "00" + "0_168e4e65d4fb2901.txt",
        "docs/INTER" + "FACES",
        "tu" + "rn 3",
    ]
    for text in caught:
        assert PATTERN.search(text), text
    for text in ("return 0", "return 1.5 * x", "python-can's interfaces", "seeds 9001-9016"):
        assert not PATTERN.search(text), text
