"""The fuzz targets in CI: the seed corpus replayed in-process, then each target fuzzed.

- :func:`test_corpus_replays_through_every_target`: every committed seed file through every
  target (a few hundred calls, well under a second or two): the corpus itself must hold no
  crash, and a parser change that breaks on a known-nasty input fails here first.
- :func:`test_fuzz_target` (slow): the harness (atheris + libFuzzer) in a subprocess for
  ``ROBOTD_FUZZ_S`` seconds per target (default 30) on a copy of the corpus in
  ``build/fuzz/<target>/corpus`` (the committed corpus is never written to). A crash fails
  the test with the saved input's path (``build/fuzz/<target>/crash-*``) and the
  traceback; replay it with ``python -m tests.fuzz.harness <target> <that file>``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.fuzz.targets import KNOWN_CRASHES, TARGETS

REPO = Path(__file__).resolve().parents[2]
CORPUS = REPO / "tests" / "fuzz" / "corpus"
BUILD = REPO / "build" / "fuzz"
FUZZ_S = int(os.environ.get("ROBOTD_FUZZ_S", "30"))
HANG_S = 10  # one input running this long is a hang (libFuzzer -timeout)
STARTUP_S = 120  # imports and instrumentation, on a loaded machine; beyond FUZZ_S


def _seed_files() -> list[Path]:
    return sorted(p for p in CORPUS.rglob("*") if p.is_file())


def test_every_target_has_a_seed_corpus() -> None:
    for name in TARGETS:
        seeds = list((CORPUS / name).iterdir())
        assert len(seeds) >= 5, f"{name}: only {len(seeds)} seed files"
        total = sum(p.stat().st_size for p in seeds)
        assert total < 32_000, f"{name}: seed corpus is {total} bytes; keep it small"


@pytest.mark.parametrize("name", sorted(TARGETS))
def test_corpus_replays_through_every_target(name: str) -> None:
    target = TARGETS[name]
    for path in _seed_files():
        if (name, path.name) in KNOWN_CRASHES and path.parent.name == name:
            continue  # test_known_crash_is_still_there
        target(path.read_bytes())  # must not raise: a crash is a test error here


@pytest.mark.parametrize(("name", "seed"), sorted(KNOWN_CRASHES))
def test_known_crash_is_still_there(name: str, seed: str) -> None:
    """Strict: once the parser is fixed this fails, and the entry must go."""
    path = CORPUS / name / seed
    try:
        TARGETS[name](path.read_bytes())
    except Exception:
        pytest.xfail(f"known crash, reported: {KNOWN_CRASHES[(name, seed)]}")
    pytest.fail(f"{path} no longer crashes {name}: remove it from KNOWN_CRASHES")


def _artifacts(folder: Path) -> list[Path]:
    kinds = ("crash-", "timeout-", "oom-", "leak-", "slow-unit-")
    return sorted(p for p in folder.iterdir() if p.name.startswith(kinds))


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(TARGETS))
def test_fuzz_target(name: str) -> None:
    out = BUILD / name
    shutil.rmtree(out, ignore_errors=True)
    corpus = out / "corpus"
    # Without the known crashes (the fuzzer would stop on the first while loading them);
    # if it finds one of them again, that is the xfail below.
    known_seeds = [seed for (t, seed) in KNOWN_CRASHES if t == name]
    shutil.copytree(CORPUS / name, corpus, ignore=lambda _d, _names: known_seeds)
    cmd = [
        sys.executable,
        "-m",
        "tests.fuzz.harness",
        name,
        f"-max_total_time={FUZZ_S}",
        f"-timeout={HANG_S}",
        "-rss_limit_mb=2048",
        "-print_final_stats=1",
        f"-artifact_prefix={out}/",
        str(corpus),
    ]
    proc = subprocess.run(
        cmd,
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        timeout=FUZZ_S + STARTUP_S,
        check=False,
    )
    (out / "fuzz.log").write_text(proc.stdout)
    found = _artifacts(out)
    if proc.returncode == 0 and not found:
        assert "stat::number_of_executed_units" in proc.stdout, proc.stdout[-2000:]
        return
    traceback = _python_traceback(proc.stdout)
    # A known crash found again (KNOWN_CRASHES in targets.py) is an xfail; any other fails.
    known = {r for (t, _), r in KNOWN_CRASHES.items() if t == name}
    if found and any(reason in traceback for reason in known):
        pytest.xfail(f"a known, reported crash ({found[0]}): {sorted(known)}")
    where = ", ".join(str(p) for p in found) or "no input saved"
    pytest.fail(
        f"fuzzing {name} failed (exit {proc.returncode}); input: {where}\n"
        f"replay: {sys.executable} -m tests.fuzz.harness {name} {found[0] if found else ''}\n"
        f"{traceback or proc.stdout[-3000:]}"
    )


def _python_traceback(log: str) -> str:
    """The Python exception atheris printed for the crash ('' for a hang or none)."""
    start = log.find("=== Uncaught Python exception: ===")
    if start < 0:
        return ""
    end = log.find("ERROR: libFuzzer", start)
    return log[start : end if end > 0 else start + 4000][-4000:]
