"""Run a group of faults against one daemon once, and let several tests read the result.

Starting the daemon costs seconds; a module's row tests and its xfail tests (the behaviour
the daemon should have but does not yet) all read the same measurements. Each group is
measured the first time a test asks for it, inside that test (so the conftest's thread and
loop checks see a daemon that is fully stopped by the time the test ends); a failure is
kept and re-raised for every test of the group instead of being measured again.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from typing import Any

_CACHE: dict[str, dict[str, Any] | BaseException] = {}


async def observed(group: str, measure: Callable[[], Awaitable[dict[str, Any]]]) -> dict[str, Any]:
    """``measure()``'s result for ``group``, measured once per test session."""
    got = _CACHE.get(group)
    if got is None:
        try:
            got = await measure()
        except Exception as err:
            _CACHE[group] = err
            raise
        _CACHE[group] = got
    if isinstance(got, BaseException):
        raise AssertionError(f"the {group} measurement failed earlier: {got!r}") from got
    return got
