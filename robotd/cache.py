"""Where robotd keeps files it can make again: the XDG Base Directory cache.

``$XDG_CACHE_HOME/robotd``, or ``~/.cache/robotd`` where that variable is unset, empty or
not an absolute path (the XDG spec says to ignore a relative one). Nothing here creates
the directory; whoever writes into it does. Depends on the standard library only.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

APP = "robotd"


def cache_dir(*parts: str, env: Mapping[str, str] | None = None) -> Path:
    """robotd's cache directory (or ``parts`` under it), from ``env`` (default os.environ)."""
    env = os.environ if env is None else env
    base = env.get("XDG_CACHE_HOME", "")
    root = Path(base) if os.path.isabs(base) else Path.home() / ".cache"
    return root.joinpath(APP, *parts)
