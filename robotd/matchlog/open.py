"""The daemon's match log from its config (``[log] dir`` and sizes), or None without one."""

from __future__ import annotations

from collections.abc import Sequence

from robotd.config import Config
from robotd.errors import ConfigError
from robotd.matchlog.channels import daemon_channels
from robotd.matchlog.writer import Channel, LogWriter

MIB = 1 << 20


def open_match_log(cfg: Config, extra: Sequence[Channel] = ()) -> LogWriter | None:
    """A :class:`LogWriter` on ``cfg.log.dir`` (None when it is empty), with the daemon's
    channels and ``extra``.

    Raises ConfigError naming the key when the folder cannot be made or the sizes do not
    fit together (``max_total_mb`` below ``rotate_mb``).
    """
    c = cfg.log
    if not c.dir:
        return None
    from robotd.net.schema import load_schema

    if c.max_total_mb < c.rotate_mb:
        raise ConfigError(
            f"[log] max_total_mb = {c.max_total_mb:g} is below rotate_mb = {c.rotate_mb:g}: "
            "the folder's cap must hold at least one whole file"
        )
    try:
        return LogWriter(
            c.dir, [*daemon_channels(load_schema()), *extra], rotate_bytes=int(c.rotate_mb * MIB),
            rotate_s=c.rotate_s, max_total_bytes=int(c.max_total_mb * MIB),
            min_free_bytes=int(c.min_free_mb * MIB),
        )  # fmt: skip
    except OSError as err:
        raise ConfigError(
            f"[log] dir = {c.dir!r}: cannot make the match log's folder "
            f"({err.strerror or err}); point --log or log.dir somewhere writable"
        ) from None
