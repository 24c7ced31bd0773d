"""Build the C firmware and run it in simavr with UART0 on a pty (hardware-in-the-loop).

:func:`missing_packages` names the Debian packages a step lacks (tests skip with that
list); :func:`build` runs the firmware Makefile into a build folder; :class:`SimavrMcu`
starts ``simavr-harness`` on the simulator build of the firmware (``robotd-fw-sim.elf``,
motors replaced by a first-order plant) and offers the harness's stdin commands:
heading-offset button, ball-sensor and battery voltages.
"""

from __future__ import annotations

import contextlib
import ctypes.util
import os
import select
import shutil
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from firmware_iface.errors import LinkError

FIRMWARE_DIR = Path(__file__).parent / "firmware"
VECTORS = Path(__file__).parent / "vectors" / "protocol_v1.json"
HARNESS_START_S = 5.0  # loading the ELF and opening the pty takes ~10 ms; be generous

# step -> [(Debian package, how to tell it is there)]
_NEEDS: dict[str, list[tuple[str, str]]] = {
    "host_test": [
        ("make", "bin:make"),
        ("gcc", "bin:gcc"),
        ("libcjson-dev", "file:/usr/include/cjson/cJSON.h"),
    ],
    "firmware": [
        ("make", "bin:make"),
        ("gcc-avr", "bin:avr-gcc"),
        ("avr-libc", "file:/usr/lib/avr/include/avr/io.h"),
    ],
    "harness": [
        ("make", "bin:make"),
        ("gcc", "bin:gcc"),
        ("libsimavr-dev", "file:/usr/include/simavr/sim_avr.h"),
        ("libsimavrparts1", "lib:simavrparts"),
        ("libelf-dev", "file:/usr/include/libelf.h"),
    ],
}


def _present(check: str) -> bool:
    kind, what = check.split(":", 1)
    if kind == "bin":
        return shutil.which(what) is not None
    if kind == "lib":
        return ctypes.util.find_library(what) is not None
    return Path(what).exists()


def missing_packages(*steps: str) -> list[str]:
    """Debian packages needed for ``steps`` ("host_test", "firmware", "harness") not installed."""
    out: list[str] = []
    for step in steps:
        for pkg, check in _NEEDS[step]:
            if not _present(check) and pkg not in out:
                out.append(pkg)
    return out


@dataclass(frozen=True)
class Built:
    """Paths of what :func:`build` made."""

    firmware_elf: Path
    sim_elf: Path
    harness: Path
    test_codec: Path


def build(build_dir: Path, *targets: str) -> Built:
    """Run ``make TARGETS BUILD=build_dir`` in firmware/; raises RuntimeError with make's output."""
    build_dir = Path(build_dir).resolve()
    cmd = ["make", "-s", "-C", str(FIRMWARE_DIR), f"BUILD={build_dir}", *targets]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stdout}\n{proc.stderr}")
    return Built(
        firmware_elf=build_dir / "robotd-fw.elf",
        sim_elf=build_dir / "robotd-fw-sim.elf",
        harness=build_dir / "simavr-harness",
        test_codec=build_dir / "test_codec",
    )


class SimavrMcu:
    """The firmware running in simavr; ``port_path`` is the pty of its UART0.

    A context manager; :meth:`close` is idempotent and waits for the harness to exit.
    Raises LinkError when the harness does not come up.
    """

    def __init__(self, harness: Path, elf: Path) -> None:
        self._proc = subprocess.Popen(
            [str(harness), str(elf)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            bufsize=0,  # select() below must see what readline() would have buffered
        )
        self.port_path = self._read_pty_line()

    def _read_pty_line(self) -> str:
        assert self._proc.stdout is not None
        fd = self._proc.stdout.fileno()
        seen = b""
        deadline = time.monotonic() + HARNESS_START_S
        while time.monotonic() < deadline:
            ready, _, _ = select.select([fd], [], [], 0.1)
            if not ready:
                if self._proc.poll() is not None:
                    break
                continue
            chunk = os.read(fd, 4096)
            if not chunk:
                break
            seen += chunk
            for line in seen.decode(errors="replace").splitlines():
                if line.startswith("PTY ") and seen.endswith(b"\n"):
                    return line.split()[1]
        err = self._stop()
        raise LinkError(f"simavr harness did not open its pty: {err.strip()}")

    def command(self, line: str) -> None:
        """Send one harness command (see firmware/sim/harness.c)."""
        assert self._proc.stdin is not None
        self._proc.stdin.write(line.encode() + b"\n")

    def press_heading_button(self, pressed: bool = True) -> None:
        """Drive the button pin (active low, as the board's pull-up wiring)."""
        self.command(f"button {int(pressed)}")

    def set_ball_mv(self, mv: int) -> None:
        """Ball-sensor voltage on ADC0 (above ~2.5 V means a ball)."""
        self.command(f"ball {mv}")

    def set_battery_mv(self, mv: int) -> None:
        """Battery voltage before the 1:4 divider."""
        self.command(f"battery {mv}")

    def _stop(self) -> str:
        if self._proc.poll() is None:
            with contextlib.suppress(BrokenPipeError, OSError):
                self.command("quit")
            try:
                self._proc.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        err = self._proc.stderr.read().decode(errors="replace") if self._proc.stderr else ""
        for f in (self._proc.stdin, self._proc.stdout, self._proc.stderr):
            if f is not None:
                with contextlib.suppress(OSError):
                    f.close()
        return err or ""

    def close(self) -> str:
        """Stop the harness; returns what it printed on stderr (idempotent)."""
        if getattr(self, "_closed", False):
            return ""
        self._closed = True
        return self._stop()

    def __enter__(self) -> SimavrMcu:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def default_build_dir() -> Path:
    """Where builds go when the caller has no tmp folder: $ROBOTD_FW_BUILD or ./build."""
    return Path(os.environ.get("ROBOTD_FW_BUILD", FIRMWARE_DIR / "build"))
