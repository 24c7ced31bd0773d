"""Context-manager mixins for resources with an idempotent ``close()``.

Every resource of the daemon (sockets, device sources, the sd_notify socket) is a
context manager whose exit closes it. These mixins hold that boilerplate once:

- :class:`ClosingContext`: ``with res:`` returns ``res`` and calls ``close()`` on exit;
- :class:`StartedContext`: ``with`` / ``async with`` call ``start()`` on entry and
  ``close()`` on exit. The async exit runs ``close()`` in a worker thread, because
  closing a threaded source joins its thread, and a join must not block the loop.

The class that mixes one in provides ``close()`` (and ``start()``); both must be
idempotent, since an exit may follow an explicit close. Depends on nothing above the
standard library, so hardware-facing modules may use it.
"""

from __future__ import annotations

import asyncio
from typing import Self


class ClosingContext:
    """``with res: ...`` closes ``res`` on exit, whatever happened inside."""

    def close(self) -> None:
        """Release the resource; idempotent. Subclasses provide it."""
        raise NotImplementedError(f"{type(self).__name__} must define close()")

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class StartedContext(ClosingContext):
    """``with`` / ``async with`` start the resource on entry and close it on exit."""

    def start(self) -> None:
        """Start the resource (idempotent). Subclasses provide it."""
        raise NotImplementedError(f"{type(self).__name__} must define start()")

    def __enter__(self) -> Self:
        self.start()
        return self

    async def __aenter__(self) -> Self:
        self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await asyncio.to_thread(self.close)  # close() may join a thread: keep the loop free
