"""The C codec (firmware/src/proto.c) against the shared vectors, built and run on the host."""

from __future__ import annotations

import subprocess

import pytest

from firmware_iface import simavr


def test_c_codec_passes_the_shared_vectors(tmp_path):
    missing = simavr.missing_packages("host_test")
    if missing:
        pytest.skip(f"C host test needs Debian packages: apt-get install {' '.join(missing)}")
    built = simavr.build(tmp_path, f"{tmp_path}/test_codec")
    proc = subprocess.run(
        [str(built.test_codec), str(simavr.VECTORS)], capture_output=True, text=True, timeout=30
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    last = proc.stdout.strip().splitlines()[-1]
    passed, failed = (int(w) for w in last.replace(",", "").split()[::2])
    assert failed == 0 and passed > 100, last


def test_firmware_builds_for_the_atmega2560(tmp_path):
    missing = simavr.missing_packages("firmware")
    if missing:
        pytest.skip(
            f"AVR firmware build needs Debian packages: apt-get install {' '.join(missing)}"
        )
    built = simavr.build(tmp_path, "firmware")
    size = (
        subprocess.run(
            ["avr-size", str(built.firmware_elf)], capture_output=True, text=True, check=True
        )
        .stdout.splitlines()[-1]
        .split()
    )
    text, data, bss = (int(x) for x in size[:3])
    assert text < 256 * 1024 and data + bss < 8 * 1024  # ATmega2560: 256 KiB flash, 8 KiB SRAM
    assert built.sim_elf.exists()
