"""Read a match log (robotd.matchlog.writer), finished or cut off.

A file whose writer was killed has no summary or footer; it is read as a stream up to its
last complete chunk, and :attr:`LogContents.truncated` says so. A file that is not MCAP,
or whose records are corrupt before the end, is a :class:`LogReadError` naming the file
and what is wrong; reading never writes into the file.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

from mcap.exceptions import EndOfFile
from mcap.records import Channel, Header, Message, Schema
from mcap.stream_reader import StreamReader

from robotd.errors import RobotdError

MAGIC: Final = b"\x89MCAP0\r\n"


class LogReadError(RobotdError):
    """A match log cannot be read: names the file and what is wrong."""


@dataclass(frozen=True)
class LoggedMessage:
    """One message: its ``topic``, schema name, the two times (ns) and the payload bytes."""

    topic: str
    schema_name: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes


@dataclass
class LogContents:
    """What :func:`read_log` found besides the messages."""

    path: Path
    truncated: bool = False  # the file ends before its footer (a writer that was killed)
    channels: dict[str, str] = field(default_factory=dict)  # topic -> schema name
    profile: str = ""


def read_log(path: str | Path, contents: LogContents | None = None) -> Iterator[LoggedMessage]:
    """The messages of ``path`` in file order; ``contents`` (optional) is filled in as the
    file is read. Raises LogReadError (see the module docstring)."""
    p = Path(path)
    info = contents if contents is not None else LogContents(p)
    try:
        f = p.open("rb")
    except OSError as err:
        raise LogReadError(f"cannot open match log {p}: {err.strerror or err}") from None
    with f:
        if f.read(len(MAGIC)) != MAGIC:
            raise LogReadError(f"{p} is not an MCAP file (its first bytes are not MCAP's magic)")
        f.seek(0)
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        reader = StreamReader(f, validate_crcs=True)
        records = iter(reader.records)
        while True:
            try:
                rec = next(records)
            except StopIteration:
                return
            except EndOfFile:
                info.truncated = True
                return
            except Exception as err:  # McapError, zstd's, struct's: what a bad record raises
                if f.tell() >= p.stat().st_size:  # it ran into the end of the file
                    info.truncated = True  # the last chunk was cut short
                    return
                raise LogReadError(f"{p} is corrupt at byte {f.tell()}: {err}") from None
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
                schema = schemas.get(rec.schema_id)
                info.channels[rec.topic] = schema.name if schema is not None else ""
            elif isinstance(rec, Message):
                ch = channels.get(rec.channel_id)
                if ch is None:
                    raise LogReadError(f"{p}: a message on channel {rec.channel_id} comes "
                                       "before that channel is defined")  # fmt: skip
                yield LoggedMessage(
                    ch.topic, info.channels.get(ch.topic, ""), rec.log_time,
                    rec.publish_time, rec.data,
                )  # fmt: skip
            elif isinstance(rec, Header):
                info.profile = rec.profile
