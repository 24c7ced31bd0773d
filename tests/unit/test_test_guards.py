"""The suite's own guards: a test that blocks the loop or leaks a thread must fail."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.host_stalls import HOST_STALL_S, HostStalls

ROOT = Path(__file__).resolve().parents[2]
CONFTEST = ROOT / "tests" / "conftest.py"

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
        env={**os.environ, "PYTHONPATH": str(ROOT)},  # the copy imports tests.host_stalls
        check=False,
        timeout=60,
    )
    out = proc.stdout
    assert "ERROR test_inner.py::test_blocks_the_loop - Failed: event loop was blocked" in out, out
    assert "ERROR test_inner.py::test_leaks_a_thread - Failed: test leaked threads" in out, out
    assert "test_awaits_politely" not in out.split("short test summary")[-1], out
    assert proc.returncode == 1


def test_a_whole_process_stall_is_told_apart_from_a_blocked_loop() -> None:
    # A 0.3 s callback that ended at t = 100 s: the probe held 0.28 s of it -> a stall,
    # whether the probe waited for a CPU (the host) or not (a paused VM).
    for waited in (0.27, 0.0):
        probe = HostStalls(sample_s=0.01)
        probe.note(99.99, 0.28, waited, 0.0)
        assert probe.covered(100.0, 0.3)
    # The probe on time (its only late wake-up long before): the loop itself blocked.
    probe = HostStalls(sample_s=0.01)
    probe.note(50.0, 0.3, 0.3, 0.0)
    assert not probe.covered(100.0, 0.3)
    # A short probe delay inside a long callback is not enough.
    probe.note(99.9, 0.16, 0.16, 0.0)
    assert not probe.covered(100.0, 0.5)


def test_host_stalls_are_the_late_wake_ups_spent_waiting_for_a_cpu() -> None:
    probe = HostStalls(sample_s=0.02)
    probe.note(10.0, HOST_STALL_S, HOST_STALL_S, 0.0)  # not late enough: nothing
    probe.note(20.0, 0.4, 0.35, 0.01)  # on the run queue most of the time: the host
    probe.note(30.0, 0.5, 0.01, 0.48)  # running (a GIL holder of ours): unexplained
    assert list(probe.stalls) == [(20.0, 0.4, 0.35)]
    assert list(probe.unexplained) == [(30.0, 0.5, 0.01, 0.48)]
    assert probe.longest_s() == 0.4 and probe.longest_s(since=25.0) == 0.0
    assert probe.held_s(29.6, 30.0) == pytest.approx(0.4)  # both kinds count as held
