"""docs/FAULTS.md says exactly what the fault tests assert, and every row has a test."""

from __future__ import annotations

import ast
from dataclasses import asdict
from pathlib import Path

from tests.reliability.render_faults import DOC, parse_doc
from tests.reliability.rows import EXPECTED

HERE = Path(__file__).parent


def test_every_row_in_the_doc_is_the_asserted_one() -> None:
    doc = parse_doc(DOC)
    assert list(doc) == list(EXPECTED), "the doc's rows are not the tests' rows (re-render)"
    for row_id, exp in EXPECTED.items():
        cells = {k: v for k, v in asdict(exp).items()}
        got = {k: doc[row_id][k] for k in cells}
        assert got == cells, f"{row_id}: doc says {got}, the tests assert {cells}"


def test_every_row_is_recorded_by_a_test() -> None:
    """Each id is passed to record() by some test module (found in the source, not run)."""
    recorded: set[str] = set()
    for path in HERE.glob("test_faults_*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                recorded.add(node.value)
    missing = [row_id for row_id in EXPECTED if row_id not in recorded]
    assert not missing, f"rows without a test: {missing}"
