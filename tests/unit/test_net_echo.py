"""`robotd echo`'s one-line forms and its tally of rates and sequence gaps."""

from __future__ import annotations

import math

from robotd.commands.echo import Tally, format_message
from robotd.net.schema import pose_message


def test_pose_line_has_position_heading_sigma_and_cell() -> None:
    msg = pose_message(
        robot="r", seq=7, t=0.0, x=1.2345, y=2.0, theta=math.pi / 2, vx=0.1, vy=0.0,
        omega=0.0, cov=[0.01, 0, 0, 0, 0.04, 0, 0, 0, math.radians(2) ** 2],
        source="cnn", cell=40, cell_p=0.87,
    )  # fmt: skip
    line = format_message("pose", msg)
    assert line.startswith("pose #7 x=1.234 y=2.000 m theta=90.0°")
    assert "σ=(0.100, 0.200 m, 2.0°)" in line and "src=cnn cell=40 p=0.87" in line


def test_health_and_cnn_lines() -> None:
    health = {
        "seq": 3,
        "status": "degraded - imu degraded: calibrating",
        "motion": {"mode": "idle"},
    }
    assert format_message("health", health) == (
        "health #3 degraded - imu degraded: calibrating (motion idle)"
    )
    cnn = {"seq": 1, "frame_seq": 9, "cell": 12, "p": 0.5, "x": 1.0, "y": 2.0,
           "latency_ms": 12.5, "accepted": False}  # fmt: skip
    assert "frame 9 cell=12" in format_message("cnn", cnn) and "rejected" in format_message(
        "cnn", cnn
    )


def test_tally_counts_rates_and_gaps() -> None:
    tally = Tally()
    for i, seq in enumerate([0, 1, 2, 5, 6]):
        tally.add("pose", {"seq": seq}, i * 10_000_000)  # every 10 ms
    summary = tally.summary()["topics"]["pose"]
    assert summary["messages"] == 5
    assert summary["seq_gaps"] == 2
    assert math.isclose(summary["rate_hz"], 100.0)
