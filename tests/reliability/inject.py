"""Inject one fault into the running daemon and measure what it did.

:func:`measure_fault` is the procedure behind every runtime row of the fault table:

1. baseline: the published health is all ``ok`` and the robot turns in place under ONE
   velocity command (10 s timeout, never renewed: "resumed by itself" means without a
   new command);
2. inject, hold for ``hold_s`` while sampling every 20 ms: the newest published health of
   the component, the actual motor speeds of the simulated MCU, the safety gate's reason,
   the motion mode;
3. clear, then wait (at most ``resume_wait_s``) until the component is published ``ok``
   again and, if the motors had stopped, until they turn again;
4. throughout: the daemon task is alive and systemd's WATCHDOG=1 never went missing for
   longer than WATCHDOG_USEC.
"""

from __future__ import annotations

import asyncio
import inspect
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field

from tests.host_stalls import HOST_STALL_S
from tests.reliability.rig import DaemonRig, until
from tests.reliability.rows import EXPECTED

SAMPLE_S = 0.02
BASELINE_WAIT_S = 20.0
COMMAND_TIMEOUT_S = 10.0
STRAY_STOPS = 0.1  # share of stopped samples a "keep turning" row tolerates (see motors())
KEEP_TURNING = 0.8

Action = Callable[[], object] | Callable[[], Awaitable[object]]


@dataclass
class Observed:
    component: str
    detect_s: float | None = None  # injection -> component published not ok
    said_by_state: dict[str, str] = field(default_factory=dict)  # first reason per state
    stop_s: float | None = None  # injection -> first sample with every wheel stopped
    states: set[str] = field(default_factory=set)
    overall: set[str] = field(default_factory=set)  # the daemon's published state
    # each component seen in a state other than ok: its first "state: reason"
    not_ok: dict[str, str] = field(default_factory=dict)
    wall_t: list[float] = field(default_factory=list)  # published health "t" (unix s)
    gate_reasons: set[str] = field(default_factory=set)
    gate_counts: dict[str, int] = field(default_factory=dict)  # stopped samples per reason
    hold_counts: dict[str, int] = field(default_factory=dict)  # stopped while a task failed
    samples: int = 0
    moving_samples: int = 0
    stopped_samples: int = 0
    went_idle: bool = False
    stop_reason: str | None = None
    resume_s: float | None = None  # clear -> component ok (and turning, if it had stopped)
    resumed: bool = False
    watchdog_gap_s: float = 0.0
    health_after: str = ""
    faults_after: dict[str, int] = field(default_factory=dict)
    attempts: int = 1
    host_stall_s: float = 0.0  # the longest stall the host caused during the measurement

    @property
    def stopped(self) -> bool:
        return self.stopped_samples > 0

    def motors(self) -> str:
        """The ``motors`` cell of the fault table, from the samples.

        On a loaded machine a starved thread can make the gate hold the motors for a tick
        or two on its own; so "keep turning" allows a few stopped samples, and a stop is
        named after the reason that held the motors for most of the stopped samples.
        """
        if (
            self.stopped_samples <= STRAY_STOPS * self.samples
            and self.moving_samples >= KEEP_TURNING * self.samples
        ):
            return "keep turning"
        if self.went_idle:
            return f"stopped (command dropped: {self.stop_reason})"
        if self.hold_counts and sum(self.hold_counts.values()) >= sum(self.gate_counts.values()):
            reason = max(self.hold_counts, key=lambda r: self.hold_counts[r])
            return f"stopped (held: {reason})"
        if self.gate_counts:
            reason = max(self.gate_counts, key=lambda r: self.gate_counts[r])
            return f"stopped (gate: {reason})"
        return "stopped" if self.stopped else "slowed"

    @property
    def said(self) -> str:
        """The reason health published with the worst state seen (first time seen)."""
        for state in ("failed", "degraded"):
            if state in self.said_by_state:
                return self.said_by_state[state]
        return ""

    def health_cell(self) -> str:
        """The ``health`` cell: the worst state the component was published in."""
        for state in ("failed", "degraded"):
            if state in self.states:
                return f"{self.component} {state}"
        return f"{self.component} ok"


async def _call(action: Action | None) -> None:
    if action is None:
        return
    result = action()
    if inspect.isawaitable(result):
        await result


async def baseline(rig: DaemonRig) -> None:
    """Everything published ok and the robot turning under one fresh command."""
    await until(lambda: rig.health()["state"] == "ok", BASELINE_WAIT_S, "all components ok")
    if not rig.daemon.motion.gate.started:
        await rig.drive()  # placed on the field and started once per daemon
    reply = await rig.spin()
    assert reply["ok"], reply
    await until(rig.moving, BASELINE_WAIT_S, "the robot turning")


async def measure_fault(
    rig: DaemonRig,
    component: str,
    inject: Action,
    clear: Action | None,
    *,
    hold_s: float,
    resume_wait_s: float = 8.0,
    expect_resume: bool = True,
    hold_until: Callable[[], bool] | None = None,
) -> Observed:
    """See the module docstring. Returns what was observed (asserting nothing but liveness).

    ``hold_until``: end the hold early once it returns true (a fault that is a finite
    job, such as a burst of requests, lasts as long as the job).
    """
    await baseline(rig)
    obs = Observed(component)
    n_health = rig.healths_received
    t_inj = time.monotonic()
    await _call(inject)
    loop_end = t_inj + hold_s
    while time.monotonic() < loop_end and not (hold_until is not None and hold_until()):
        _sample(rig, obs, t_inj, n_health)
        await asyncio.sleep(SAMPLE_S)
    t_clear = time.monotonic()
    await _call(clear)
    deadline = t_clear + resume_wait_s
    n_clear = rig.healths_received
    while time.monotonic() < deadline:
        fresh = rig.healths_since(n_clear)  # only health published after the clear counts
        ok = bool(fresh) and fresh[-1]["components"].get(component, {}).get("state") == "ok"
        if ok and (not obs.stopped or rig.moving()):
            obs.resume_s = time.monotonic() - t_clear
            obs.resumed = True
            break
        if not expect_resume and time.monotonic() - t_clear > 1.0:
            break
        await asyncio.sleep(SAMPLE_S)
    assert not rig.daemon_task_done(), "the daemon stopped"
    obs.watchdog_gap_s = rig.check_watchdog(since=t_inj - 1.0)
    obs.health_after = rig.health()["status"]
    obs.faults_after = dict(rig.component(component).get("faults", {}))
    return obs


def _sample(rig: DaemonRig, obs: Observed, t_inj: float, n_health: int) -> None:
    obs.samples += 1
    obs.moving_samples += rig.moving()
    obs.stopped_samples += rig.stopped()
    if obs.stop_s is None and rig.stopped():
        obs.stop_s = time.monotonic() - t_inj
    reason = rig.gate_reason()
    if reason is not None:
        obs.gate_reasons.add(reason)
        if rig.stopped():
            obs.gate_counts[reason] = obs.gate_counts.get(reason, 0) + 1
    holds = getattr(rig.daemon.motion, "holds", {})
    if holds and rig.stopped():
        for name in holds:
            key = f"task {name} failed"
            obs.hold_counts[key] = obs.hold_counts.get(key, 0) + 1
    if rig.daemon.motion.mode == "idle":
        obs.went_idle = True
        if obs.stop_reason is None and rig.daemon.motion.stop_reason:
            obs.stop_reason = rig.daemon.motion.stop_reason.split(":")[0]
    fresh = rig.healths_since(n_health)
    if fresh:
        obs.overall.add(fresh[-1]["state"])
        for name, c in fresh[-1]["components"].items():
            if c.get("state", "ok") != "ok" and name not in obs.not_ok:
                obs.not_ok[name] = f"{c.get('state')}: {c.get('reason') or ''}"
        if not obs.wall_t or obs.wall_t[-1] != fresh[-1]["t"]:
            obs.wall_t.append(fresh[-1]["t"])
        comp = fresh[-1]["components"].get(obs.component, {})
        state = comp.get("state", "absent")
        obs.states.add(state)
        if state != "ok" and obs.detect_s is None:
            obs.detect_s = time.monotonic() - t_inj
        if state != "ok" and state not in obs.said_by_state:
            obs.said_by_state[state] = str(comp.get("reason") or "")


Cells = Callable[[Observed], tuple[str, str, str]]


def default_cells(obs: Observed) -> tuple[str, str, str]:
    """(health, motors, resumed) cells of the fault table from an observation."""
    return obs.health_cell(), obs.motors(), "yes" if obs.resumed else "no"


async def measure_row(
    rig: DaemonRig,
    row_id: str,
    component: str,
    inject: Action,
    clear: Action | None,
    *,
    cells: Cells = default_cells,
    tries: int = 3,
    **kw: float,
) -> tuple[Observed, tuple[str, str, str]]:
    """:func:`measure_fault` for one row, measured again (at most ``tries`` times) only when
    the cells differ from the table AND the host stalled the daemon meanwhile.

    On a shared, oversubscribed machine the OS can keep the daemon off the CPU for longer
    than its own timeouts (MCU watchdog 200 ms, sensor timeouts 250 ms), which makes it
    stop the motors for a reason that is not the fault. A difference without such a stall
    is never retried: that is the daemon's behaviour, and the row test fails on it.
    """
    exp = EXPECTED[row_id]
    want = (exp.health, exp.motors, exp.resumed)
    for attempt in range(1, tries + 1):
        t0 = time.monotonic()
        obs = await measure_fault(rig, component, inject, clear, **kw)  # type: ignore[arg-type]
        obs.attempts = attempt
        obs.host_stall_s = rig.host.longest_s(t0)
        got = cells(obs)
        if got == want or obs.host_stall_s < HOST_STALL_S:
            return obs, got
    return obs, got
