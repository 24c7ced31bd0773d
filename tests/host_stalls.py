"""Host stalls: the machine holding our threads off the CPU, told apart from our own code.

On a shared 2-core machine the scheduler (or the VM) can hold any thread of the test
process for a fraction of a second. A timing check that fails inside such a stall
measured the machine, not robotd. One probe serves every check that needs to know:

- tests/conftest.py runs one in a thread of its own for the whole session: its blocked-
  loop guard excuses a slow asyncio callback that a stall of the probe covered for the
  most part (the whole process was held, not the loop blocked by a call on it);
- tests/reliability/rig.py runs one as a task on the daemon's event loop: the watchdog
  check and the fault rows excuse what a stall of the *loop thread* explains.

The probe sleeps ``sample_s`` at a time. A wake-up more than :data:`HOST_STALL_S` after
the one before is a late wake-up. It is the host's doing (kept in ``stalls``) when the
probe's thread spent most of the gap runnable but waiting for a CPU (its run delay in
/proc/self/task/<tid>/schedstat); otherwise it goes to ``unexplained``, with the process
CPU time spent meanwhile (about the gap when a thread of ours held the GIL, e.g. a full
GC pass; about 0 when the whole VM was paused).
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

# The one slack for host stalls: a thread woken this much later than it asked to be was
# held by the host. A stall this long can starve the MCU's 200 ms watchdog (heartbeats
# every 50 ms), and it is COVERED_SHARE of BLOCKING_LIMIT_S: the least stall that can
# excuse a slow callback.
HOST_STALL_S = 0.15
# The blocked-loop limit (asyncio's slow-callback threshold in the tests). asyncio's
# default is 0.1 s; the guard is for blocking calls (sleep, sync I/O, inference on the
# loop), which take far longer, and the scheduler alone can hold a callback 0.1-0.2 s.
BLOCKING_LIMIT_S = 0.25
# A slow callback is the process's stall when late wake-ups of the probe cover this share
# of it, counted over the callback's span widened by PAD_S each side (the probe's stamps
# and asyncio's are taken at different moments).
COVERED_SHARE = 0.6
PAD_S = 0.05


def run_delay_s(tid: int) -> float:
    """Seconds thread ``tid`` of this process has spent runnable but waiting for a CPU."""
    try:
        with open(f"/proc/self/task/{tid}/schedstat") as f:
            return int(f.read().split()[1]) / 1e9
    except (OSError, ValueError, IndexError):
        return 0.0


@dataclass
class HostStalls:
    """Late wake-ups of a probe; see the module docstring.

    ``keep``: how many of each kind to keep (None: all, for a run that reports them).
    """

    sample_s: float = 0.02
    keep: int | None = None
    stalls: deque[tuple[float, float, float]] = field(init=False)  # (t, gap, waited)
    # (t, gap, waited, process CPU s meanwhile)
    unexplained: deque[tuple[float, float, float, float]] = field(init=False)

    def __post_init__(self) -> None:
        self.stalls = deque(maxlen=self.keep)
        self.unexplained = deque(maxlen=self.keep)

    def note(self, t: float, gap: float, waited: float, cpu: float) -> None:
        """One wake-up at monotonic ``t``, ``gap`` s after the one before, during which the
        probe's thread waited ``waited`` s for a CPU and the process used ``cpu`` s."""
        if gap <= HOST_STALL_S:
            return
        if waited > 0.5 * (gap - self.sample_s):
            self.stalls.append((t, gap, waited))
        else:
            self.unexplained.append((t, gap, waited, cpu))

    def _sampler(self) -> Callable[[], None]:
        """A function to call at each wake-up of the calling thread: notes the gap since
        the call before (the first gap runs from now)."""
        tid = threading.get_native_id()
        last = (time.monotonic(), run_delay_s(tid), time.process_time())

        def sample() -> None:
            nonlocal last
            now = (time.monotonic(), run_delay_s(tid), time.process_time())
            self.note(now[0], now[0] - last[0], now[1] - last[1], now[2] - last[2])
            last = now

        return sample

    async def run(self) -> None:
        """Probe the running event loop's thread until cancelled."""
        sample = self._sampler()
        while True:
            await asyncio.sleep(self.sample_s)
            sample()

    def start_thread(self, name: str) -> threading.Thread:
        """Probe from a daemon thread of its own, for the life of the process."""

        def probe() -> None:
            sample = self._sampler()
            while True:
                time.sleep(self.sample_s)
                sample()

        thread = threading.Thread(target=probe, name=name, daemon=True)
        thread.start()
        return thread

    def longest_s(self, since: float = 0.0) -> float:
        """The longest host stall after ``since`` (monotonic s), 0 if none."""
        return max((g for t, g, _w in list(self.stalls) if t >= since), default=0.0)

    def held_s(self, start: float, end: float) -> float:
        """Seconds of [start, end] (monotonic) the probe spent in late wake-ups, whatever
        held it (a late wake-up ending at t spans [t - gap, t])."""
        gaps = [(t, g) for t, g, _w in list(self.stalls)]
        gaps += [(t, g) for t, g, _w, _c in list(self.unexplained)]
        return sum(max(0.0, min(t, end) - max(t - g, start)) for t, g in gaps)

    def covered(self, end: float, took_s: float) -> bool:
        """Whether late wake-ups held the probe for most of a ``took_s`` s span that ended
        at monotonic ``end`` (the whole process was held, not just one thread)."""
        return self.held_s(end - took_s - PAD_S, end + PAD_S) >= COVERED_SHARE * took_s
