"""Angle wrapping, the one helper every module uses (it imports nothing of robotd).

Angles are radians. :func:`wrap_angle` maps any angle to (-π, π]: π stays π and -π
becomes π, the convention of the pose message's ``theta`` (robotd/net/messages.schema.json)
and of every heading robotd keeps.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, overload

import numpy as np
import numpy.typing as npt

TAU = 2.0 * math.pi
_SCALARS = (float, int, np.floating, np.integer)


@overload
def wrap_angle(a: float) -> float: ...


@overload
def wrap_angle(a: npt.NDArray[Any] | Sequence[float]) -> npt.NDArray[np.float64]: ...


def wrap_angle(a: Any) -> Any:
    """``a`` (rad) wrapped to (-π, π] (rad).

    A scalar (a Python or numpy number) gives a float, anything else (an array, a list)
    a float64 array of its shape, element by element. Exact: the result is ``a - k·2π``
    for the integer k that lands in (-π, π], with no rounding (``math.fmod`` is exact, and
    so is the one subtraction of 2π after it), so a wrapped angle wraps to itself and
    float and array inputs give the same bits. NaN gives NaN; ±inf gives NaN in an array
    and raises ValueError as a scalar (``math.fmod``'s domain error).
    """
    if type(a) is float or isinstance(a, _SCALARS):
        w = math.fmod(a, TAU)
        if w > math.pi:
            return w - TAU
        if w <= -math.pi:
            return w + TAU
        return w
    w_arr = np.fmod(np.asarray(a, dtype=np.float64), TAU)
    w_arr = np.where(w_arr > math.pi, w_arr - TAU, w_arr)
    return np.where(w_arr <= -math.pi, w_arr + TAU, w_arr)
