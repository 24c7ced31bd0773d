"""JSON from outside the process, decoded so that no input can raise anything unexpected.

Every byte string a peer, a file or a recording hands us goes through :func:`loads`:
the command socket, the monitor's subscriber and browser messages, the recorder's labels,
a dataset's metadata. The standard library's decoder is fast and correct, but it raises
``RecursionError`` for deeply nested input (2000 ``[`` fit in a 4 KiB command), accepts
``NaN`` and ``Infinity`` (not JSON), and its error types differ by cause. Here every
malformed input raises :class:`UntrustedJsonError` (a ValueError) whose message says what
was wrong, and a decoded value is never nested deeper than ``max_depth``.
"""

from __future__ import annotations

import json
import math
from typing import Any, Final

# Nothing robotd reads is nested more than a few levels (a command is flat, a health
# message three deep); 32 leaves room for any honest producer.
MAX_DEPTH: Final = 32


class UntrustedJsonError(ValueError):
    """Input that is not JSON robotd accepts; the message names the problem."""


def _reject_constant(token: str) -> float:
    # json.loads accepts NaN/Infinity by default; they are not JSON.
    raise ValueError(f"{token} is not a JSON number")


def finite_number(value: Any) -> float:
    """A decoded JSON number as a finite float; UntrustedJsonError saying why not.

    Refused: anything but an int or float (booleans are not numbers), an integer beyond
    float range (a JSON integer may have thousands of digits), NaN and infinity. The
    message is a phrase to follow the value's name: "must be a number, got 'x'".
    """
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise UntrustedJsonError(f"must be a number, got {value!r:.40}")
    try:
        number = float(value)
    except OverflowError:
        raise UntrustedJsonError("is an integer beyond float range") from None
    if not math.isfinite(number):
        raise UntrustedJsonError(f"must be finite, got {value!r}")
    return number


def nesting_depth(value: Any) -> int:
    """How deeply arrays and objects nest in a decoded value (a scalar is 0).

    Iterative, so a value nested past the interpreter's recursion limit is measured too.
    """
    deepest = 0
    stack: list[tuple[Any, int]] = [(value, 0)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, dict):
            children: Any = item.values()
        elif isinstance(item, list):
            children = item
        else:
            continue
        depth += 1
        deepest = max(deepest, depth)
        stack.extend((child, depth) for child in children)
    return deepest


def _max_bracket_depth(text: str) -> int:
    """An upper bound of the nesting depth: brackets counted, strings not skipped.

    Cheap (C-speed counts) and exact enough to decide whether the full check is needed.
    """
    return text.count("[") + text.count("{")


def loads(
    data: bytes | str,
    *,
    what: str = "message",
    max_depth: int = MAX_DEPTH,
    allow_nonfinite: bool = False,
) -> Any:
    """Decode ``data`` (UTF-8 bytes or text) as strict JSON; raises UntrustedJsonError.

    ``what`` names the input in the message ("command", "label", ...). Refused: bytes
    that are not UTF-8, text that is not JSON (the decoder's position is given), the
    tokens NaN / Infinity, integers longer than the interpreter converts (4300 digits),
    and arrays or objects nested deeper than ``max_depth``. ``allow_nonfinite``: take
    NaN / Infinity as floats (for a reader that checks every number itself).
    """
    if isinstance(data, bytes | bytearray | memoryview):
        try:
            text = bytes(data).decode("utf-8")
        except UnicodeDecodeError as err:
            raise UntrustedJsonError(
                f"{what} is not UTF-8 JSON: invalid UTF-8 byte 0x{err.object[err.start]:02x} "
                f"at offset {err.start}"
            ) from None
    elif isinstance(data, str):
        text = data
    else:
        raise UntrustedJsonError(f"{what} must be bytes or text, got {type(data).__name__}")
    try:
        value = json.loads(text, parse_constant=None if allow_nonfinite else _reject_constant)
    except RecursionError:
        raise UntrustedJsonError(
            f"{what} is nested too deeply (more than {max_depth} levels of arrays/objects)"
        ) from None
    except ValueError as err:  # JSONDecodeError, our constants, int digit limit
        raise UntrustedJsonError(f"{what} is not UTF-8 JSON: {err}") from None
    if _max_bracket_depth(text) > max_depth:
        depth = nesting_depth(value)
        if depth > max_depth:
            raise UntrustedJsonError(
                f"{what} is nested {depth} levels deep; the limit is {max_depth}"
            )
    return value
