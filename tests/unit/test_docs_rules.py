"""The project's docs say what is true now, stand alone, and name only files that exist.

Checked here for the docs listed in DOCS: no diary (session or issue numbers), no files
from outside the repository (design notes, the source documents' file names), no path
of one machine, every repository path they mention exists, and the README's table of
where things are names every package and top-level directory.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.outside_refs import HISTORY, MACHINE_PATHS, OUTSIDE_FILES

ROOT = Path(__file__).resolve().parents[2]
DOCS = (
    "README.md",
    "CHANGELOG.md",
    "docs/ARCHITECTURE.md",
    "docs/STATUS.md",
    "docs/FUSION.md",
    "docs/DIFFERENCES.md",
    "docs/SIMULATOR.md",
    "docs/MARKERS.md",
    "docs/MONITOR.md",
    "docs/LIBRARIES.md",
    "models/README.md",
    "systemd/INSTALL.md",
    "firmware_iface/PROTOCOL.md",
    "benchmarks/RESULTS.md",
    "docs/FAULTS.md",
    "docs/SECURITY.md",
    "docs/SETTINGS.md",
)
FORBIDDEN = {**HISTORY, **OUTSIDE_FILES, **MACHINE_PATHS}
# A repository path as the docs write it: robotd/fusion/ekf.py, docs/img/omni_*.png, ...
TOP = "robotd|docs|tests|scripts|firmware_iface|models|systemd|benchmarks|notes"
PATH = re.compile(rf"(?<![\w/.~-])((?:{TOP})/[\w./*-]*[\w*/])")


def _text(name: str) -> str:
    return (ROOT / name).read_text()


@pytest.mark.parametrize("name", DOCS)
def test_no_diary_no_outside_files_no_machine_paths(name: str) -> None:
    text = _text(name)
    bad = []
    for pattern, why in FORBIDDEN.items():
        for m in re.finditer(pattern, text, re.I):
            line = text.count("\n", 0, m.start()) + 1
            bad.append(f"{name}:{line}: {m.group(0)!r}: {why}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("name", DOCS)
def test_every_repository_path_named_exists(name: str) -> None:
    missing = []
    for m in PATH.finditer(_text(name)):
        ref = m.group(1).rstrip(".").split("::")[0]
        if not any(ROOT.glob(ref.rstrip("/"))):
            missing.append(ref)
    assert not missing, f"{name} names paths that do not exist: {sorted(set(missing))}"


def test_the_readme_table_names_every_package_and_top_level_directory() -> None:
    readme = _text("README.md")
    table = readme.split("## Where things are", 1)[1].split("\n## ", 1)[0]
    named = set(re.findall(r"^\| `([^`]+)`", table, re.M)) | set(
        re.findall(r"^\| `[^`]+`, `([^`]+)`", table, re.M)
    )
    packages = {f"robotd/{p.parent.name}/" for p in ROOT.glob("robotd/*/__init__.py")} | {
        "robotd/cli.py",
        "robotd/field.py",
        "robotd/kinematics.py",
    }
    ignored = {"build", "dist", "data", "runs", "tmp"}
    tops = {
        f"{p.name}/"
        for p in ROOT.iterdir()
        if p.is_dir()
        and p.name not in ignored
        and not p.name.endswith(".egg-info")
        and (not p.name.startswith(".") or p.name == ".ci")
        and p.name != "robotd"
    }
    missing = sorted((packages | tops) - named)
    assert not missing, f"README.md's 'Where things are' does not name {missing}"
