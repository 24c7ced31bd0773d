"""control.pin_loop: the loop thread alone on its CPU, the other threads off it, undone at stop."""

from __future__ import annotations

import os
import threading

import pytest

from robotd.daemon.affinity import LoopCpuPinning

ALLOWED = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else set()
needs_two = pytest.mark.skipif(len(ALLOWED) < 2, reason="needs at least 2 CPUs")


def _in_thread(fn):
    """Run ``fn`` on a fresh thread (the pinned "loop thread": never pytest's own)."""
    out: dict[str, object] = {}

    def body() -> None:
        try:
            out["value"] = fn()
        except BaseException as err:  # re-raised on the test's thread
            out["error"] = err

    t = threading.Thread(target=body)
    t.start()
    t.join()
    if "error" in out:
        raise out["error"]  # type: ignore[misc]
    return out["value"]


@needs_two
def test_loop_thread_alone_on_its_cpu_others_off_it_and_undo_restores() -> None:
    stop = threading.Event()
    helper = threading.Thread(target=stop.wait, name="helper")
    helper.start()
    try:

        def scenario() -> tuple[set[int], set[int], set[int], set[int], set[int], int]:
            pin = LoopCpuPinning(-1)
            assert pin.apply() and pin.cpu == max(ALLOWED)
            loop_mask = os.sched_getaffinity(0)
            helper_mask = os.sched_getaffinity(helper.native_id)
            # A thread started now inherits the loop's mask until the next sweep.
            seen: dict[str, set[int]] = {}
            late_started = threading.Event()
            late_stop = threading.Event()

            def late_body() -> None:
                seen["born"] = os.sched_getaffinity(0)
                late_started.set()
                late_stop.wait()
                seen["swept"] = os.sched_getaffinity(0)

            late = threading.Thread(target=late_body)
            late.start()
            late_started.wait()
            moved = pin.sweep()
            late_stop.set()
            late.join()
            pin.undo()
            return (loop_mask, helper_mask, seen["born"], seen["swept"],
                    os.sched_getaffinity(helper.native_id), moved)  # fmt: skip

        loop_mask, helper_mask, born, swept, helper_after, moved = _in_thread(scenario)
    finally:
        stop.set()
        helper.join()
    cpu = max(ALLOWED)
    assert loop_mask == {cpu}
    assert helper_mask == ALLOWED - {cpu}
    assert born == {cpu} and swept == ALLOWED - {cpu} and moved >= 1
    assert helper_after == ALLOWED  # undo gave it back


def test_a_cpu_the_process_may_not_use_is_refused_and_changes_nothing(caplog) -> None:
    pin = LoopCpuPinning(1023)

    def scenario() -> tuple[bool, set[int]]:
        return pin.apply(), os.sched_getaffinity(0)

    ok, mask = _in_thread(scenario)
    assert not ok and not pin.active and mask == ALLOWED
    assert "control.loop_cpu 1023 ignored" in caplog.text and "-1" in caplog.text
    assert pin.sweep() == 0


@needs_two
def test_a_thread_born_under_the_pin_gets_the_whole_mask_back() -> None:
    def scenario() -> set[int]:
        pin = LoopCpuPinning(-1)
        assert pin.apply()
        stop = threading.Event()
        child = threading.Thread(target=stop.wait)
        child.start()  # inherits the loop's one CPU
        pin.sweep()
        pin.undo()
        mask = os.sched_getaffinity(child.native_id)
        stop.set()
        child.join()
        return mask

    assert _in_thread(scenario) == ALLOWED
