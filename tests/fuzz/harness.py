"""Run one fuzz target under atheris (libFuzzer)::

    .venv/bin/python -m tests.fuzz.harness TARGET [libFuzzer args...] [CORPUS_DIR...]

TARGET is a name in :data:`tests.fuzz.targets.TARGETS`. The arguments after it go to
libFuzzer unchanged (``-max_total_time=30``, ``-runs=1000000``, ``-artifact_prefix=DIR/``,
corpus directories; ``-help=1`` lists them; :data:`DEFAULTS` adds a few per target).
Point it at a COPY of ``tests/fuzz/corpus/TARGET``: libFuzzer writes the new inputs it
finds into the first corpus directory. A crash prints the Python traceback and saves the
input as ``<artifact_prefix>crash-<sha1>``; replay it with the same command and that file
instead of the corpus directory.

Instrumented for coverage: every module of the ``robotd`` and ``firmware_iface`` packages
that the targets import (the parsers and what they call). The standard library and the
C-coded parts (json's scanner, cobs) are not: their branches would swamp the parsers'.
"""

from __future__ import annotations

import sys

import atheris

INSTRUMENTED = ("robotd", "firmware_iface")
# libFuzzer options a target gets unless the command line gives them. The serial target
# feeds its input to the streaming decoder in chunks of 1-64 bytes: 512 bytes hold a dozen
# frames (40 bytes at most each) with garbage between, and keep the rate up (at 4096 bytes
# most of the time goes to feeding long inputs a byte at a time).
DEFAULTS: dict[str, tuple[str, ...]] = {"serial": ("-max_len=512",)}


def main(argv: list[str] | None = None) -> None:
    """Fuzz ``argv[0]`` (a target name) with libFuzzer's options ``argv[1:]``."""
    args = sys.argv[1:] if argv is None else argv
    with atheris.instrument_imports(include=list(INSTRUMENTED)):
        from tests.fuzz.targets import TARGETS
    if not args or args[0] not in TARGETS:
        sys.exit(f"usage: python -m tests.fuzz.harness {{{','.join(TARGETS)}}} [libFuzzer args]")
    target = TARGETS[args[0]]
    given = {a.split("=", 1)[0] for a in args[1:] if a.startswith("-")}
    extra = [opt for opt in DEFAULTS.get(args[0], ()) if opt.split("=", 1)[0] not in given]
    atheris.Setup([sys.argv[0], *extra, *args[1:]], target)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
