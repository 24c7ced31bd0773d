"""The suite's own guards: a test that blocks the loop or leaks a thread must fail."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

CONFTEST = Path(__file__).resolve().parents[1] / "conftest.py"

INNER = """
import asyncio, threading, time

async def test_blocks_the_loop():
    time.sleep(0.5)

async def test_awaits_politely():
    await asyncio.sleep(0.01)

def test_leaks_a_thread():
    threading.Thread(target=time.sleep, args=(5,), name="leaky", daemon=True).start()
"""


def test_guards_fail_blocking_and_leaking_tests(tmp_path: Path) -> None:
    shutil.copy(CONFTEST, tmp_path / "conftest.py")
    (tmp_path / "test_inner.py").write_text(INNER)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "-o",
            "asyncio_mode=auto",
            "-o",
            "asyncio_debug=true",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        check=False,
        timeout=60,
    )
    out = proc.stdout
    assert "ERROR test_inner.py::test_blocks_the_loop - Failed: event loop was blocked" in out, out
    assert "ERROR test_inner.py::test_leaks_a_thread - Failed: test leaked threads" in out, out
    assert "test_awaits_politely" not in out.split("short test summary")[-1], out
    assert proc.returncode == 1


def test_a_whole_process_stall_is_told_apart_from_a_blocked_loop() -> None:
    from tests import conftest

    saved = list(conftest._stalls)
    conftest._stalls.clear()
    try:
        # A 0.3 s callback that ended at t = 100 s: the probe held 0.28 s of it -> a stall.
        conftest._stalls.append((99.99, 0.28))
        assert conftest._process_stalled(100.0, 0.3)
        # The probe on time (its only late wake-up long before): the loop itself blocked.
        conftest._stalls.clear()
        conftest._stalls.append((50.0, 0.3))
        assert not conftest._process_stalled(100.0, 0.3)
        # A short probe delay inside a long callback is not enough.
        conftest._stalls.append((99.9, 0.12))
        assert not conftest._process_stalled(100.0, 0.5)
    finally:
        conftest._stalls.clear()
        conftest._stalls.extend(saved)
