"""Ratios measured within one run, so that they survive a noisy, shared machine (issue 11)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from robotd.bench.core import Timing


def compute_ratios(stages: Mapping[str, Timing]) -> dict[str, dict[str, Any]]:
    """Each ratio whose stages were measured in this run: {name: {"value", "meaning"}}."""
    out: dict[str, dict[str, Any]] = {}

    def ratio(name: str, num: str, den: str, meaning: str, field: str = "p50_ms") -> None:
        if num in stages and den in stages:
            a, b = getattr(stages[num], field), getattr(stages[den], field)
            if b:
                out[name] = {"value": a / b, "meaning": meaning}

    ratio(
        "kinematics_inverse_over_forward",
        "kinematics.body_velocity",
        "kinematics.wheel_speeds",
        "odometry inverse cost / forward eq. 3-5 cost",
    )
    return out
