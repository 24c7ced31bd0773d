"""robotd.angles.wrap_angle: (-π, π], exact, the same for floats and arrays."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from robotd.angles import TAU, wrap_angle


def test_the_ends_of_the_range() -> None:
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(-math.pi) == math.pi  # the pose message's theta: (-π, π]
    assert wrap_angle(3 * math.pi) == math.pi
    assert wrap_angle(0.0) == 0.0
    assert wrap_angle(TAU) == 0.0
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(-7.0) == pytest.approx(-7.0 + TAU)
    assert math.isnan(wrap_angle(math.nan))


def test_scalars_give_floats_and_arrays_give_arrays() -> None:
    assert type(wrap_angle(1)) is float
    assert type(wrap_angle(np.float32(4.0))) is float
    assert type(wrap_angle(np.float64(4.0))) is float
    out = wrap_angle(np.array([[math.pi, -math.pi], [3 * math.pi / 2, 7.0]]))
    assert out.dtype == np.float64 and out.shape == (2, 2)
    assert out.tolist() == [
        [math.pi, math.pi],
        [wrap_angle(3 * math.pi / 2), wrap_angle(7.0)],
    ]
    assert wrap_angle([math.pi, -math.pi]).tolist() == [math.pi, math.pi]
    with np.errstate(invalid="ignore"):
        assert np.isnan(wrap_angle(np.array([np.inf, -np.inf, np.nan]))).all()


@given(st.floats(min_value=-1e6, max_value=1e6))
def test_in_range_exact_and_idempotent(a: float) -> None:
    w = wrap_angle(a)
    assert -math.pi < w <= math.pi
    # exact: w + k·2π is a for an integer k (math.remainder is exact too)
    assert abs(math.remainder(a - w, TAU)) < 1e-9 * max(1.0, abs(a))
    assert wrap_angle(w) == w
    assert wrap_angle(np.array([a]))[0] == w  # the same bits as an array
