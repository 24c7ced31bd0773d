"""Supervised asyncio tasks: a failure is logged, reported, stops the motors, and restarts.

Every task of the daemon runs under :class:`Supervisor`. When its
coroutine raises, the supervisor logs the error with its traceback, marks the task's
health component failed with the reason, calls ``on_failure`` (the daemon stops the
motors there), waits, and starts a fresh coroutine. The wait doubles from
TASK_RESTART_BACKOFF_MIN_S up to TASK_RESTART_BACKOFF_MAX_S and falls back to the minimum
once a run has lasted HEALTHY_RUN_S, so a flapping device backs off and a rare crash
recovers fast. A coroutine that *returns* is finished and is not restarted.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Final

from robotd import const
from robotd.daemon.health import Health

log = logging.getLogger(__name__)

HEALTHY_RUN_S: Final = 30.0  # a run this long resets the backoff
STOP_RECANCEL_S: Final = 0.5

TaskFactory = Callable[[], Awaitable[None]]


@dataclass
class SupervisedTask:
    """Book-keeping of one supervised task."""

    name: str
    component: str
    factory: TaskFactory
    task: asyncio.Task[None] | None = None
    runs: int = 0
    failures: int = 0
    last_error: str | None = None
    backoff_s: float = const.TASK_RESTART_BACKOFF_MIN_S
    finished: bool = False
    history: list[str] = field(default_factory=list)  # "start", "fail: ...", "done"


class Supervisor:
    """Starts, watches and restarts named tasks; :meth:`stop` cancels them all.

    ``on_failure(name, error)`` runs synchronously on the loop after each failure and
    must not raise (a raise is logged and ignored).
    """

    def __init__(
        self,
        health: Health,
        *,
        on_failure: Callable[[str, BaseException], None] | None = None,
        backoff_min_s: float = const.TASK_RESTART_BACKOFF_MIN_S,
        backoff_max_s: float = const.TASK_RESTART_BACKOFF_MAX_S,
    ) -> None:
        self.health = health
        self._on_failure = on_failure
        self.backoff_min_s = backoff_min_s
        self.backoff_max_s = backoff_max_s
        self.tasks: dict[str, SupervisedTask] = {}

    def start(self, name: str, factory: TaskFactory, *, component: str | None = None) -> None:
        """Run ``factory()`` under supervision; ``component`` is its health entry (default name)."""
        if name in self.tasks and not self.tasks[name].finished:
            raise ValueError(f"task {name!r} is already supervised")
        entry = SupervisedTask(name, component or name, factory, backoff_s=self.backoff_min_s)
        self.tasks[name] = entry
        entry.task = asyncio.get_running_loop().create_task(self._run(entry), name=f"robotd:{name}")

    def alive(self, name: str) -> bool:
        """Whether the task exists and has not finished (it may be in a backoff wait)."""
        entry = self.tasks.get(name)
        return entry is not None and entry.task is not None and not entry.task.done()

    async def _run(self, entry: SupervisedTask) -> None:
        comp = self.health.component(entry.component)
        while True:
            entry.runs += 1
            entry.history.append("start")
            started = time.monotonic()
            try:
                await entry.factory()
            except asyncio.CancelledError:
                raise
            except Exception as err:
                entry.failures += 1
                entry.last_error = f"{type(err).__name__}: {err}"
                entry.history.append(f"fail: {entry.last_error}")
                comp.failed(str(err) or type(err).__name__)
                comp.restarts += 1
                comp.fault("task_crash")
                log.error(
                    "task %s failed, restarting in %.1f s: %s",
                    entry.name,
                    entry.backoff_s
                    if time.monotonic() - started < HEALTHY_RUN_S
                    else self.backoff_min_s,
                    entry.last_error,
                    exc_info=not _is_expected(err),
                    extra={"fields": {"task": entry.name, "restarts": comp.restarts}},
                )
                self._notify_failure(entry.name, err)
            else:
                entry.finished = True
                entry.history.append("done")
                return
            if time.monotonic() - started >= HEALTHY_RUN_S:
                entry.backoff_s = self.backoff_min_s
            await asyncio.sleep(entry.backoff_s)
            entry.backoff_s = min(entry.backoff_s * 2.0, self.backoff_max_s)

    def _notify_failure(self, name: str, err: BaseException) -> None:
        if self._on_failure is None:
            return
        try:
            self._on_failure(name, err)
        except Exception:
            log.exception("on_failure handler raised for task %s", name)

    async def stop(self) -> None:
        """Cancel every task and wait for them to end (idempotent).

        Cancels again until each task ends: Python 3.11's ``asyncio.wait_for`` can swallow
        a cancellation that lands as its inner future completes (fixed in 3.12), and a
        task that lost one would otherwise keep the daemon from ever stopping.
        """
        pending = {e.task for e in self.tasks.values() if e.task is not None and not e.task.done()}
        while pending:
            for task in pending:
                task.cancel()
            _done, pending = await asyncio.wait(pending, timeout=STOP_RECANCEL_S)
            if pending:
                log.warning("tasks still running after cancel: %s", [t.get_name() for t in pending])


def raise_if_cancelling() -> None:
    """Raise CancelledError if the current task was asked to stop (see :meth:`Supervisor.stop`).

    Loops that await ``wait_for``-based calls call this each turn, so a swallowed
    cancellation still ends them.
    """
    task = asyncio.current_task()
    if task is not None and task.cancelling():
        raise asyncio.CancelledError


def _is_expected(err: BaseException) -> bool:
    """Faults we raise on purpose carry their own message; no traceback needed for them."""
    from robotd.errors import RobotdError  # local: keep this module light to import

    return isinstance(err, RobotdError | ConnectionError | TimeoutError)
