"""docs/ARCHITECTURE.md's arrows that must never exist, checked against the imports.

Every import (module level or inside a function, TYPE_CHECKING included) is read from the
source with ``ast``. An arrow the page says *holds* must have no import; an arrow it names
under "Known to be not yet right" must be named there with its file and the module it
imports. When you remove one of those imports, take it out of KNOWN and of the page (the
test warns until you do).
"""

from __future__ import annotations

import ast
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DOC = (ROOT / "docs" / "ARCHITECTURE.md").read_text()
KNOWN_SECTION = DOC.split("## Known to be not yet right", 1)[-1]

# (what imports: path prefixes, what it must not import: module prefixes)
NEVER = (
    (("robotd/sensors/", "firmware_iface/"), ("robotd.daemon",)),
    (("robotd/daemon/", "robotd/vision/"), ("torch", "onnx", "robotd.training")),
    (("robotd/fusion/", "robotd/vision/"), ("robotd.sim",)),
    (("robotd/markers/",), ("robotd.sim.equirect", "robotd.sim.omni")),
    (("robotd/monitor/",), ("robotd.daemon",)),
    (("robotd/client/",), ("robotd.daemon", "robotd.monitor")),
    (
        (
            "robotd/field.py",
            "robotd/kinematics.py",
            "robotd/const.py",
            "robotd/angles.py",
            "robotd/cache.py",
        ),
        ("robotd",),
    ),
    (("robotd/sim/",), ("robotd.fusion", "robotd.control", "robotd.vision", "robotd.daemon")),
    (("robotd/sim/", "robotd/daemon/", "robotd/markers/"), ("robotd.evaluation",)),
    (("robotd/sensors/",), ("robotd.sim",)),
    (("robotd/training/", "robotd/bench/"), ("robotd.commands",)),
    (("firmware_iface/",), ("robotd",)),
)

# The imports the page names under "Known to be not yet right": (file, module imported).
KNOWN = {
    ("robotd/sim/omni.py", "robotd.vision.mirror"),
    ("robotd/sensors/__init__.py", "robotd.sim.fake_mpu6050"),
    ("robotd/bench/daemon.py", "robotd.commands.common"),
    ("robotd/bench/flood.py", "robotd.commands.common"),
    ("firmware_iface/errors.py", "robotd.errors"),
    ("firmware_iface/link.py", "robotd.errors"),
    ("firmware_iface/transport.py", "robotd.errors"),
}


def _imports(path: Path) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


def _under(module: str, prefix: str) -> bool:
    return module == prefix or module.startswith(prefix + ".")


def _violations() -> set[tuple[str, str]]:
    found: set[tuple[str, str]] = set()
    files = [*ROOT.glob("robotd/**/*.py"), *ROOT.glob("firmware_iface/**/*.py")]
    for path in files:
        rel = path.relative_to(ROOT).as_posix()
        for sources, targets in NEVER:
            if not rel.startswith(sources):
                continue
            for module in _imports(path):
                if any(_under(module, t) for t in targets):
                    found.add((rel, module))
    return found


def test_every_forbidden_import_is_one_the_page_names():
    found = _violations()
    new = found - KNOWN
    assert not new, (
        f"imports that docs/ARCHITECTURE.md says must never exist: {sorted(new)}; "
        "remove them, or say why under 'Known to be not yet right' and add them to KNOWN"
    )
    gone = KNOWN - found
    if gone:  # a fix landed: not a failure, but the page now says something stale
        warnings.warn(
            f"no longer imported: {sorted(gone)}; take them out of KNOWN and out of "
            "docs/ARCHITECTURE.md's 'Known to be not yet right'",
            stacklevel=1,
        )


def test_the_page_names_each_known_import_with_its_file():
    for path, module in sorted(KNOWN & _violations()):
        assert f"`{path}`" in KNOWN_SECTION, f"ARCHITECTURE.md does not name {path}"
        # the module or its package, as the page writes it (`robotd.fusion`, `robotd.errors`,
        # `robotd.commands.common`)
        names = {module, module.rsplit(".", 1)[0]}
        assert any(f"`{n}" in KNOWN_SECTION for n in names), (
            f"ARCHITECTURE.md names {path} but not what it imports ({module})"
        )
