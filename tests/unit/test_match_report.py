"""Match metrics on hand-made traces: the kidnapping window, recovery, RMSE, the plot."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from robotd.evaluation.report import RECOVER_HOLD_S, MatchTrace, recovery, summarize, write_plot


def trace_with(
    err_of_t, duration_s: float = 20.0, kidnap_t_s: float = 10.0, dth: float = 0.0
) -> MatchTrace:
    tr = MatchTrace(duration_s=duration_s, seed=7, kidnap_t_s=kidnap_t_s)
    for t in np.arange(0.0, duration_s, 0.01):
        x, y = 1.0 + 0.1 * t, 2.0
        e = err_of_t(t)
        tr.add(float(t), (x, y, 0.5), (x + e, y, 0.5 + dth), 0.05, (x, y, 0.5))
    tr.fixes = [
        (1.0, True, True, 0.2, 0.9),
        (2.0, False, False, 2.0, 0.4),
        (3.0, None, False, 0.3, 0.1),
    ]
    tr.wall_s = 2.0
    return tr


def test_recovery_is_the_time_until_the_error_stays_small() -> None:
    def err(t: float) -> float:
        if 10.0 <= t < 11.5:
            return 3.0  # kidnapped
        if 11.5 <= t < 11.6:
            return 0.3  # briefly fine...
        if 11.6 <= t < 12.0:
            return 0.8  # ...then not: recovery must wait for the error to stay low
        return 0.05

    tr = trace_with(err)
    t = np.asarray(tr.t_s)
    e = np.array([err(v) for v in t])
    assert recovery(t, e, 10.0) == pytest.approx(2.0, abs=0.011)
    res = summarize(tr)
    assert res["recover_s"] == pytest.approx(2.0, abs=0.011)
    assert res["max_err_m"] == pytest.approx(0.05)  # the window is left out
    assert res["rmse_m"] == pytest.approx(0.05)
    assert res["rmse_all_m"] > 0.5
    assert res["vision_reject_frac"] == pytest.approx(0.5)  # 1 of 2 usable fixes
    assert res["vision_unusable_frac"] == pytest.approx(1 / 3)
    assert res["cnn_cell_accuracy"] == pytest.approx(1 / 3)
    assert res["realtime_factor"] == pytest.approx(10.0)


def test_never_recovering_counts_everything_after_the_jump_as_the_window() -> None:
    tr = trace_with(lambda t: 3.0 if t >= 10.0 else 0.05)
    res = summarize(tr)
    assert res["recover_s"] is None
    assert res["max_err_m"] == pytest.approx(0.05)
    t = np.asarray(tr.t_s)
    assert (
        recovery(t, np.full(t.size, 0.1), float(t[-1]) - RECOVER_HOLD_S / 2) is None
    )  # no time left to hold


def test_heading_error_is_wrapped() -> None:
    res = summarize(trace_with(lambda t: 0.0, dth=2 * math.pi + 0.01))
    assert res["heading_rmse_deg"] == pytest.approx(math.degrees(0.01), rel=1e-3)


def test_plot_is_a_png_of_the_field_and_the_error(tmp_path) -> None:
    tr = trace_with(lambda t: 3.0 if 10.0 <= t < 11.0 else 0.05)
    out = tmp_path / "match.png"
    write_plot(str(out), tr, summarize(tr))
    img = cv2.imread(str(out))
    assert img is not None and img.shape[0] > 600 and img.shape[1] >= 900
    with pytest.raises(OSError, match="plot"):
        write_plot(str(tmp_path / "missing" / "x.png"), tr, summarize(tr))


def test_detections_outside_the_kidnapping_are_false_reinitialisations() -> None:
    tr = trace_with(lambda t: 3.0 if 10.0 <= t < 11.0 else 0.05)
    tr.detections_s = [3.0, 10.6, 15.0]
    tr.ekf_stats = {"kidnaps": 3}
    tr.reinits = [(3.0, 0.1, 3.1), (10.6, 3.0, 0.2), (15.0, 1.2, 0.3)]
    res = summarize(tr)
    assert res["kidnap_detections"] == 3
    assert res["reinits_outside_kidnap"] == 2
    assert res["false_reinits"] == 1  # only the one at 3 s made things worse
    tr.detections_s, tr.ekf_stats, tr.reinits = [], {"kidnaps": 0}, []
    assert summarize(tr)["false_reinits"] == 0


def test_errors_near_contacts_are_reported_apart() -> None:
    tr = trace_with(lambda t: 1.2 if 4.0 <= t < 5.0 else 0.05)  # shoved at 4 s
    tr.contact_t_s = [3.9, 4.0]
    res = summarize(tr)
    assert res["max_err_m"] == pytest.approx(1.2)
    assert res["max_err_away_from_contacts_m"] == pytest.approx(0.05)
    assert 0.1 < res["time_near_contacts_frac"] < 0.25
