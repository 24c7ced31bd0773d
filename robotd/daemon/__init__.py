"""The asyncio service (service.py) and its plumbing: supervision, health, sd_notify, logs.

``Daemon`` is imported lazily so that ``robotd.daemon.logs`` or ``.sdnotify`` can be used
without pulling in the whole pipeline.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from robotd.daemon.service import Daemon

__all__ = ["Daemon"]


def __getattr__(name: str) -> Any:
    if name == "Daemon":
        from robotd.daemon.service import Daemon

        return Daemon
    raise AttributeError(f"module 'robotd.daemon' has no attribute {name!r}")
