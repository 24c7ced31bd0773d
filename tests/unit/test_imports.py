"""Every module of robotd and firmware_iface imports alone, in a fresh interpreter.

A module that imports only because another one happened to be imported first (an import
cycle that works in one order only, a name a package's ``__init__`` provides by chance, a
missing import) fails here, named, with its traceback. One ``python -c "import X"`` per
module, a few at a time: every module pays its own interpreter and its own numpy, scipy
and OpenCV, about a minute in all on a loaded 2-core machine.
"""

from __future__ import annotations

import concurrent.futures
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("robotd", "firmware_iface")
# Extras a module may need that a plain `pip install -e .` does not bring (pyproject's
# `train`): without them, those modules are skipped, not failed.
OPTIONAL = ("torch", "onnx")
WORKERS = 2  # the machine is shared: a couple of interpreters at a time
MODULE_TIMEOUT_S = 120.0

pytestmark = pytest.mark.slow


def all_modules() -> list[str]:
    """Dotted names of every module in PACKAGES (packages included), sorted."""
    names = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            folders = [ROOT.joinpath(*parts[:i]) for i in range(1, len(parts))]
            if not all((f / "__init__.py").is_file() for f in folders):
                continue  # not inside a package (a tool's script, the C firmware's tree)
            names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return sorted(names)


def import_alone(module: str) -> tuple[str, int, str]:
    """(module, exit status, stderr) of ``python -c "import module"`` in a new process."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, "-c", f"import {module}"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=MODULE_TIMEOUT_S,
        check=False,
    )
    return module, proc.returncode, proc.stderr


def missing_extra(stderr: str) -> str | None:
    """The optional package whose absence made the import fail, if that was the cause."""
    last = stderr.strip().splitlines()[-1] if stderr.strip() else ""
    for name in OPTIONAL:
        if last == f"ModuleNotFoundError: No module named '{name}'":
            return name if importlib.util.find_spec(name) is None else None
    return None


def test_the_module_list_covers_both_packages() -> None:
    names = all_modules()
    assert {"robotd", "robotd.angles", "robotd.fusion.ekf", "firmware_iface.link"} <= set(names)
    assert len(names) == len(set(names))


def test_every_module_imports_alone_in_a_fresh_interpreter() -> None:
    modules = all_modules()
    with concurrent.futures.ThreadPoolExecutor(WORKERS) as pool:
        results = list(pool.map(import_alone, modules))
    failed = [(m, rc, err) for m, rc, err in results if rc != 0 and missing_extra(err) is None]
    report = "\n\n".join(f"--- import {m} (exit {rc}):\n{err.strip()}" for m, rc, err in failed)
    assert not failed, (
        f"{len(failed)} of {len(modules)} modules do not import alone: "
        f"{', '.join(m for m, _rc, _err in failed)}\n\n{report}"
    )
