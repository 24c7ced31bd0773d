"""The fuzz targets: one function per parser that reads input from outside the process.

Each target takes the fuzzer's bytes, feeds them to the parser and returns normally when
the parser accepted them or raised its documented error. Anything else escapes and is a
crash: another exception type, a failed assertion on what the parser returned (where a
target checks an invariant, its docstring says which), or a hang (the harness's
``-timeout``). :data:`TARGETS` maps the names used by the harness, the seed corpus
folders (``tests/fuzz/corpus/<name>/``) and the CI tests to the functions.
"""

from __future__ import annotations

import atexit
import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

from firmware_iface import codec
from firmware_iface import messages as m
from firmware_iface.errors import ProtocolError
from robotd.client.messages import (
    BadMessageError,
    check_command,
    check_health,
    check_pose,
    check_reply,
    check_truth,
    decode_json,
)
from robotd.config.loader import config_from_toml
from robotd.errors import CommandError, ConfigError
from robotd.markers.map import marker_map_from_toml
from robotd.matchlog.reader import LogReadError, read_log
from robotd.net.schema import CommandLimits, command_table, parse_command
from robotd.sim import dataset_io, recording
from robotd.sim.recording import Recorder, parse_label
from robotd.training.data import FrameSet

_LIMITS = CommandLimits()
_TABLE = command_table(_LIMITS)


def command(data: bytes) -> None:
    """The daemon's command socket: ``parse_command(data, CommandLimits())``.

    Documented error: CommandError. Also a crash: an accepted command whose arguments are
    not floats inside the bounds of its command table entry.
    """
    try:
        cmd = parse_command(data, _LIMITS)
    except CommandError:
        return
    spec = _TABLE[cmd.name]
    for key, value in cmd.args.items():
        assert type(value) is float, (key, value)
        assert spec[key].min <= value <= spec[key].max, (key, value)


def serial(data: bytes) -> None:
    """The MCU serial link: the strict frame decoder, then the streaming decoder.

    ``codec.decode_frame(data)``: documented error ProtocolError; a frame it accepts must
    re-encode to a frame that decodes to the same packet. ``codec.FrameDecoder`` as the link
    configures it, fed ``data`` in chunks of 1-64 bytes (the first byte picks the size):
    documented error none (it must never raise); its buffer must stay within
    MAX_ENCODED_BYTES and every rejected frame must be counted.
    """
    try:
        pkt = codec.decode_frame(data)
    except ProtocolError:
        pass
    else:
        again = codec.decode_frame(codec.encode(pkt.msg, pkt.seq, version=pkt.version))
        assert again == pkt, (again, pkt)
    chunk = 1 + data[0] % 64 if data else 1
    seen: list[ProtocolError] = []
    dec = codec.FrameDecoder(on_error=seen.append)
    for i in range(0, len(data), chunk):
        for msg in dec.feed(data[i : i + chunk]):
            assert isinstance(msg, m.Message), msg
        assert dec.pending_bytes <= m.MAX_ENCODED_BYTES, dec.pending_bytes
    assert dec.errors == len(seen), (dec.errors, seen)


def config(data: bytes) -> None:
    """A TOML config file: ``config_from_toml(data)`` (what ``load_config(path)`` runs).

    Documented error: ConfigError.
    """
    try:
        config_from_toml(data, "<fuzz>")
    except ConfigError:
        return


def marker_map(data: bytes) -> None:
    """A marker map file: ``marker_map_from_toml(data)`` (what ``load_marker_map`` runs).

    Documented error: ConfigError. Also a crash: an accepted map whose vectors are not unit
    length or whose ``up`` is not perpendicular to the normal.
    """
    try:
        mmap = marker_map_from_toml(data, "<fuzz>")
    except ConfigError:
        return
    for marker in mmap.markers:
        for vec in (marker.normal, marker.up):
            assert abs(math.hypot(*vec) - 1.0) < 1e-6, (marker.id, vec)
        assert abs(float(marker.up @ marker.normal)) < 1e-6, marker.id


def _must_name(err: Exception, what: object) -> None:
    """A documented error must say which file it is about."""
    if str(what) not in str(err):
        raise AssertionError(f"the error does not name {what}: {err!r}") from err


_scratch: Path | None = None
_SCRATCH_PREFIX = "robotd-fuzz-"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def _scratch_dir() -> Path:
    """This process's directory for the dataset target's files, in memory where the system
    has a tmpfs. libFuzzer ends the process without Python's atexit, so each run first
    removes the directories of runs that are gone (named by their process id)."""
    global _scratch
    if _scratch is None:
        shm = "/dev/shm"
        base = Path(
            shm if os.path.isdir(shm) and os.access(shm, os.W_OK) else tempfile.gettempdir()
        )
        for old in base.glob(f"{_SCRATCH_PREFIX}*"):
            pid = old.name.removeprefix(_SCRATCH_PREFIX)
            if pid.isdigit() and not _alive(int(pid)):
                shutil.rmtree(old, ignore_errors=True)
        _scratch = base / f"{_SCRATCH_PREFIX}{os.getpid()}"
        _scratch.mkdir(exist_ok=True)
        atexit.register(shutil.rmtree, _scratch, True)
    return _scratch


def _fresh_dir() -> Path:
    out = _scratch_dir() / "set"
    if out.exists():
        shutil.rmtree(out)
    out.mkdir()
    return out


# What write_dataset(n=10, seed=1) of the default config records; a meta.json that differs
# must be refused by name.
_DATASET_META = {
    "layout": dataset_io.LAYOUT,
    "plan_version": 1,
    "seed": 1,
    "n": 10,
    "image_format": "jpg",
    "lawnmower_frac": 0.5,
    "config": "0123456789abcdef",
    "width": 640,
    "height": 480,
}
RECORDING_SEPARATOR = b"\n===\n"


def dataset(data: bytes) -> None:
    """The files of a dataset or recording on disk; the first byte picks which reader.

    ``L`` + labels.csv: ``dataset_io.read_labels``; ``M`` + meta.json: the check a resumed
    ``write_dataset`` makes; ``R`` + meta.json + ``\\n===\\n`` + labels.csv: a ``Recorder``
    continuing an earlier recording; ``N`` + an .npz: ``FrameSet.load`` and
    ``FrameSet.count`` (what ``build_dataset`` reads of its cached chunks). Other first
    bytes pick by their value modulo 4. The bytes are written to a scratch directory
    (tmpfs where there is one) first. Documented errors: ConfigError for the first three,
    ValueError for the .npz, and the message must name the file. Also a crash: rows whose
    keys and values are not all strings, a recording that does not continue after the
    highest frame number, a loaded set whose arrays disagree in length.
    """
    if not data:
        return
    kind = {ord("L"): 0, ord("M"): 1, ord("R"): 2, ord("N"): 3}.get(data[0], data[0] % 4)
    body = data[1:]
    out = _fresh_dir()
    if kind == 0:
        (out / dataset_io.CSV_NAME).write_bytes(body)
        try:
            rows = dataset_io.read_labels(out)
        except ConfigError as err:
            _must_name(err, out / dataset_io.CSV_NAME)
            return
        for row in rows:
            assert all(isinstance(k, str) and isinstance(v, str) for k, v in row.items()), row
    elif kind == 1:
        (out / dataset_io.META_NAME).write_bytes(body)
        try:
            dataset_io._check_meta(out, dict(_DATASET_META))
        except ConfigError as err:
            _must_name(err, out)
    elif kind == 2:
        meta, _, labels = body.partition(RECORDING_SEPARATOR)
        (out / dataset_io.META_NAME).write_bytes(meta)
        (out / dataset_io.CSV_NAME).write_bytes(labels)
        try:
            last = recording.last_frame(labels, str(out / dataset_io.CSV_NAME))
            with Recorder(out, fmt="png") as rec:
                assert rec.stats.first_frame == last + 1, (rec.stats.first_frame, last)
        except ConfigError as err:
            _must_name(err, out)
    else:
        path = out / "set.npz"
        path.write_bytes(body)
        try:
            n = FrameSet.count(path)
            fs = FrameSet.load(path)
        except ValueError as err:
            _must_name(err, path)
            return
        assert len(fs) == n == len(fs.x) == len(fs.cell), (n, len(fs))


def monitor(data: bytes) -> None:
    """What the base-station monitor reads from robots and pages: ``decode_json`` and then
    each of ``check_pose``, ``check_health``, ``check_truth``, ``check_reply``,
    ``check_command``.

    Documented error: BadMessageError. Also a crash: a pose, health, truth or reply the checks
    pass that the page's JSON encoder (``allow_nan=False``) cannot send.
    """
    try:
        value = decode_json(data, "fuzz")
    except BadMessageError:
        return
    for check in (check_pose, check_health, check_truth, check_reply):
        try:
            out = check(value)
        except BadMessageError:
            continue
        json.dumps(out, allow_nan=False)
    try:
        check_command(value)
    except BadMessageError:
        return


def matchlog(data: bytes) -> None:
    """A match log's bytes, as a file, through ``robotd.matchlog.reader.read_log`` (what a
    replay reads). Documented error: LogReadError (a file cut off by a kill is not an
    error: it reads up to its last chunk)."""
    path = _scratch_dir() / "log.mcap"
    path.write_bytes(data)
    try:
        for msg in read_log(path):
            assert isinstance(msg.topic, str) and isinstance(msg.data, bytes)
    except LogReadError:
        return


def label(data: bytes) -> None:
    """A base-station pose label for the recorder: ``robotd.sim.recording.parse_label``.

    Documented error: ValueError. Also a crash: a label with a non-finite x, y or theta, a
    theta outside [-pi, pi] or a time that is not an integer.
    """
    try:
        lb = parse_label(
            data, robot="r1", wall_to_mono_ns=1_700_000_000 * 10**9, latency_ns=0, now_ns=10**9
        )
    except ValueError:
        return
    if lb is None:
        return
    assert all(math.isfinite(v) for v in (lb.x, lb.y, lb.theta)), lb
    assert -math.pi <= lb.theta <= math.pi, lb
    assert type(lb.t_ns) is int, lb


# Crashes in parsers outside this suite's fixes, reported and not yet fixed: (target, seed
# file) -> what the traceback says. tests/fuzz/test_fuzz_targets.py replays each as a
# strict xfail (a failure once the parser is fixed: delete the entry then); the fuzz runs
# leave these seeds out of their corpus copy and call a crash showing one of these an xfail.
KNOWN_CRASHES: dict[tuple[str, str], str] = {}


TARGETS: dict[str, Callable[[bytes], None]] = {
    "command": command,
    "serial": serial,
    "config": config,
    "marker_map": marker_map,
    "dataset": dataset,
    "monitor": monitor,
    "label": label,
    "matchlog": matchlog,
}
