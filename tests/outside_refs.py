"""What neither the docs nor the code may contain, for tests/unit/test_docs_rules.py and
tests/unit/test_no_outside_refs.py.

History (numbers of working sessions, issues or turns: history is git's and
CHANGELOG.md's), files that are not in the repository (the design and style notes, the
source documents' file names: cite the paper or the report by title and section) and
paths of one machine. The patterns are written with character classes and the examples
in the tests are joined from pieces, so that no file here contains what it looks for and
none needs to be exempt from the check.
"""

from __future__ import annotations

import re
from typing import Final

HISTORY: Final = {
    r"\bsess[i]ons? \d": "a session number (history is git's and CHANGELOG.md's)",
    r"\biss[u]es? \d|\biss[u]e #|\(iss[u]e\b": "an issue number (history is git's)",
    r"\bt[u]rns? \d": "a turn number (history is git's)",
}
OUTSIDE_FILES: Final = {
    r"\bDESIG[N]\.md|\bSTYL[E]\.md": "a design or style note that is not in the repository",
    r"\bsee[d]s/|\b00[01]_[0-9a-f]": "a source document's file name (cite its title and section)",
    r"(?-i:\bINTERFACE[S]\b)": "a notes file that does not exist (name the module or test)",
}
MACHINE_PATHS: Final = {
    r"/w[o]rk/|/r[o]ot/|/h[o]me/\w|/tmp/pytes[t]-of": "a path of one machine",
}


def compile_rules(rules: dict[str, str]) -> re.Pattern[str]:
    """One case-insensitive pattern matching any of ``rules``' patterns."""
    return re.compile("|".join(f"(?:{p})" for p in rules), re.IGNORECASE)


def why(rules: dict[str, str], match: str) -> str:
    """The reason of the rule that ``match`` (a hit of :func:`compile_rules`) broke."""
    return next(w for p, w in rules.items() if re.fullmatch(p, match, re.I))
