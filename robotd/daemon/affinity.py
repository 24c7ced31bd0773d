"""A CPU of its own for the event-loop thread, where the control loop runs (``control.pin_loop``).

The 100 Hz control loop's jitter budget (2 ms) is smaller than what the kernel's fair
scheduler may make a waking thread wait for a CPU when every core is busy: EEVDF lets
the running thread finish its slice (~1.5 ms on 2 CPUs) before a woken one takes over.
On the robot the frame's inference, the camera's decode and the IMU thread keep the
cores busy in bursts, so under normal scheduling the loop is sometimes late by that much.
The unit's SCHED_FIFO fixes it (systemd/robotd.service); where real-time scheduling is
not available, keeping the loop thread alone on one CPU and every other thread of the
daemon off it does the same for contention from our own threads — the standard
"isolate the control thread" practice, without privileges.

:class:`LoopCpuPinning` pins the calling (loop) thread to ``control.loop_cpu`` (-1: the
last CPU the process may use) and moves the daemon's other threads to the remaining
CPUs. Threads started later inherit the loop thread's mask, so
:meth:`LoopCpuPinning.sweep` (the health task calls it every tick) moves new ones off;
:meth:`LoopCpuPinning.undo` gives every thread it moved its mask back. Other processes
are not touched (the simulated robot's process resets its own mask). Measured on the
2-core VM: control jitter p99 0.96-1.90 ms pinned vs 1.46-2.19 ms not, in 6 + 6
alternating runs (benchmarks/RESULTS.md).
"""

from __future__ import annotations

import contextlib
import logging
import os
import threading

log = logging.getLogger(__name__)

TASK_DIR = "/proc/self/task"


class LoopCpuPinning:
    """Loop thread on ``cpu``, the daemon's other threads on the other allowed CPUs.

    Args:
        cpu: the CPU number for the loop thread, -1 for the last one allowed; it must be
            in the process's affinity mask and leave at least one CPU for the rest (else
            :meth:`apply` refuses, logging why, and nothing changes).
    """

    def __init__(self, cpu: int) -> None:
        self.cpu = cpu
        self.active = False
        self.moved = 0  # threads moved off the loop CPU, all sweeps
        self._loop_tid: int | None = None
        self._others: set[int] = set()
        self._original: set[int] = set()
        self._seen: set[int] = set()
        self._moved_from: dict[int, set[int]] = {}  # tid -> its mask before we moved it

    def apply(self) -> bool:
        """Pin the calling thread; move every other thread of the process. True if done."""
        try:
            allowed = os.sched_getaffinity(0)
        except (AttributeError, OSError) as err:  # not Linux
            log.warning("control.loop_cpu %d ignored: no CPU affinity here (%s)", self.cpu, err)
            return False
        if self.cpu < 0:
            self.cpu = max(allowed)
        if self.cpu not in allowed or len(allowed) < 2:
            log.warning(
                "control.loop_cpu %d ignored: the daemon may run on CPUs %s; it needs one of "
                "them and at least one more for its other threads (set -1 to turn this off)",
                self.cpu, sorted(allowed),
            )  # fmt: skip
            return False
        self._original = set(allowed)
        self._others = allowed - {self.cpu}
        self._loop_tid = threading.get_native_id()
        os.sched_setaffinity(0, {self.cpu})
        self.active = True
        self.sweep()
        log.info(
            "event loop pinned to CPU %d; the daemon's other threads on %s",
            self.cpu, sorted(self._others),
        )  # fmt: skip
        return True

    def sweep(self) -> int:
        """Move threads not seen before off the loop CPU; returns how many were moved."""
        if not self.active:
            return 0
        moved = 0
        try:
            tids = {int(name) for name in os.listdir(TASK_DIR)}
        except OSError:
            return 0
        for tid in tids - self._seen - {self._loop_tid}:
            try:
                before = os.sched_getaffinity(tid)
                os.sched_setaffinity(tid, self._others)
            except OSError:  # the thread ended meanwhile
                continue
            # Born under our pin (inherited the loop's mask): its own mask is the process's.
            self._moved_from[tid] = self._original if before == {self.cpu} else before
            moved += 1
        self._seen = tids
        self.moved += moved
        return moved

    def undo(self) -> None:
        """Give the loop thread and every thread moved (still alive) their masks back."""
        if not self.active:
            return
        os.sched_setaffinity(0, self._original)
        for tid, mask in self._moved_from.items():
            with contextlib.suppress(OSError):  # ended meanwhile
                os.sched_setaffinity(tid, mask)
        self._moved_from.clear()
        self._seen.clear()
        self.active = False
