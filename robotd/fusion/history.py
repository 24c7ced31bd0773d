"""Time-ordered measurement history with state snapshots, for delayed measurements.

The CNN's answer for a frame arrives one inference after the frame was captured, while
gyro and odometry samples keep arriving on time. To apply a late measurement at its
capture time the filter keeps, for the last ``history_s`` seconds, every event it
applied and the state right after each one. A late event is inserted in time order,
the state is restored from the snapshot just before it, and the events after it are
applied again ("history + replay"). Events older than the window are refused.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

from robotd.fusion.measurements import Measurement
from robotd.fusion.state import Snapshot

PRUNE_BATCH = 32  # drop expired events in batches: del lst[:k] is O(n)


@dataclass(slots=True)
class Event:
    """One measurement or command applied to the filter, at its capture time ``t_ns``.

    ``seq`` orders events of the same time (arrival order). ``shift`` records a kidnap
    re-initialisation decided when a position fix was first applied, so a replay
    repeats the decision instead of re-running the detector; ``accepted`` is what the
    first application said.
    """

    t_ns: int
    seq: int
    measurement: Measurement
    shift: tuple[float, float] | None = None
    accepted: bool = True


class History:
    """Events sorted by (t_ns, seq) with the snapshot after each, bounded in time.

    Args:
        window_ns: how far behind the newest event a late event may still land.
        base: the state before the first event.
    """

    def __init__(self, window_ns: int, base: Snapshot) -> None:
        self.window_ns = window_ns
        self.base = base
        self.events: list[Event] = []
        self.snaps: list[Snapshot] = []
        self._keys: list[tuple[int, int]] = []
        self._seq = 0

    def __len__(self) -> int:
        return len(self.events)

    def next_seq(self) -> int:
        """Tie-breaker for events with the same time: arrival order."""
        self._seq += 1
        return self._seq

    @property
    def newest_t_ns(self) -> int:
        """Time of the newest event (the base time when empty)."""
        return self.events[-1].t_ns if self.events else self.base.t_ns

    def too_old(self, t_ns: int) -> bool:
        """True when ``t_ns`` falls before the oldest state kept."""
        return t_ns < self.base.t_ns

    def insert(self, event: Event) -> int:
        """Insert in time order; returns the index (events from there on need applying)."""
        key = (event.t_ns, event.seq)
        i = bisect.bisect_right(self._keys, key)
        self._keys.insert(i, key)
        self.events.insert(i, event)
        # Snapshots from i on are invalid until the caller rewrites them.
        del self.snaps[i:]
        return i

    def snapshot_before(self, index: int) -> Snapshot:
        """The state just before event ``index``."""
        return self.snaps[index - 1] if index > 0 else self.base

    def snapshot_at_or_before(self, t_ns: int) -> Snapshot:
        """The newest snapshot not after ``t_ns`` (the base if none)."""
        i = bisect.bisect_right(self._keys, (t_ns, 1 << 62))
        return self.snaps[i - 1] if i > 0 else self.base

    def record(self, snap: Snapshot) -> None:
        """Store the snapshot of the next event whose snapshot is missing."""
        self.snaps.append(snap)

    def prune(self) -> None:
        """Forget events older than the window (their last snapshot becomes the base)."""
        cutoff = self.newest_t_ns - self.window_ns
        k = bisect.bisect_left(self._keys, (cutoff, -1))
        k = min(k, len(self.snaps))
        if k >= PRUNE_BATCH:
            self.base = self.snaps[k - 1]
            del self.events[:k], self.snaps[:k], self._keys[:k]

    def reset(self, base: Snapshot) -> None:
        """Drop everything; ``base`` is the new starting state."""
        self.base = base
        self.events.clear()
        self.snaps.clear()
        self._keys.clear()
