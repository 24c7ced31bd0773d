"""robotd.untrusted_json: one error type, with a reason, for any input at all."""

from __future__ import annotations

import json
import random

import pytest

from robotd.untrusted_json import MAX_DEPTH, UntrustedJsonError, loads, nesting_depth


def test_plain_json_decodes_as_the_standard_library_does() -> None:
    text = '{"a": [1, 2.5, {"b": null}], "c": "\\u00e9", "d": true}'
    assert loads(text) == json.loads(text)
    assert loads(text.encode()) == json.loads(text)


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        (b"\xff", "label is not UTF-8 JSON: invalid UTF-8 byte 0xff at offset 0"),
        (b"{", "label is not UTF-8 JSON: Expecting property name"),
        (b"NaN", "NaN is not a JSON number"),
        (b"[Infinity]", "Infinity is not a JSON number"),
        (b"1" * 5000, "label is not UTF-8 JSON"),  # past the interpreter's digit limit
        (b"[" * 5000 + b"]" * 5000, "nested too deeply"),
        (b'{"a":' * 40 + b"1" + b"}" * 40, "nested 40 levels deep; the limit is 32"),
    ],
)
def test_malformed_input_raises_one_error_naming_the_problem(data: bytes, needle: str) -> None:
    with pytest.raises(UntrustedJsonError) as info:
        loads(data, what="label")
    assert needle in str(info.value)
    assert isinstance(info.value, ValueError)


def test_the_depth_limit_is_exact_and_brackets_inside_strings_do_not_count() -> None:
    at_limit = "[" * MAX_DEPTH + "]" * MAX_DEPTH
    assert nesting_depth(loads(at_limit)) == MAX_DEPTH
    with pytest.raises(UntrustedJsonError, match="nested 33 levels"):
        loads("[" + at_limit + "]")
    assert loads(json.dumps({"s": "[" * 500})) == {"s": "[" * 500}


def test_nonfinite_tokens_only_when_asked_for() -> None:
    assert loads("[NaN]", allow_nonfinite=True)[0] != loads("[NaN]", allow_nonfinite=True)[0]
    with pytest.raises(UntrustedJsonError):
        loads("[NaN]")


def test_random_bytes_raise_nothing_else() -> None:
    rng = random.Random(7)
    alphabet = b'[]{}":,0123456789.eE+-truefalsn \\u\xff\x00'
    for _ in range(3000):
        data = bytes(rng.choice(alphabet) for _ in range(rng.randrange(60)))
        try:
            loads(data)
        except UntrustedJsonError as err:
            assert str(err)


def test_finite_number_takes_ints_and_floats_and_says_why_not() -> None:
    from robotd.untrusted_json import finite_number

    assert finite_number(3) == 3.0 and finite_number(-0.5) == -0.5
    for value, phrase in (
        (True, "must be a number, got True"),
        ("1", "must be a number, got '1'"),
        (None, "must be a number, got None"),
        (10**400, "is an integer beyond float range"),
        (float("nan"), "must be finite, got nan"),
        (float("-inf"), "must be finite, got -inf"),
    ):
        with pytest.raises(UntrustedJsonError) as info:
            finite_number(value)
        assert str(info.value) == phrase
