"""Writing datasets to disk in the paper's layout: resumable, atomic, checkpointed.

See :mod:`robotd.sim.dataset` for the layout. Every image is written to a temporary name
and renamed, so a file that exists is complete; ``labels.csv`` is rewritten atomically
from the plan (the ground truth is a pure function of the plan), listing exactly the
frames whose image exists. Resuming therefore only has to skip existing files.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from robotd import untrusted_json
from robotd.config import Config, dump_toml
from robotd.errors import ConfigError, RobotdError
from robotd.sim.dataset import PLAN_VERSION, FramePlan, plan_frames, render_plan, scene_for

LAYOUT = "robotd-dataset/1"
CSV_NAME = "labels.csv"
META_NAME = "meta.json"
CSV_FIELDS = (
    "frame", "cell", "x", "y", "theta", "render_seed", "source", "obstacles", "ball", "file",
)  # fmt: skip
CHECKPOINT_FRAMES = 250  # rewrite labels.csv this often, so a crash loses little
CHUNK_FRAMES = 32  # frames per worker task


@dataclass(frozen=True)
class WriteStats:
    """What one :func:`write_dataset` call did."""

    n: int
    written: int
    skipped: int
    seconds: float
    bytes_written: int

    @property
    def frames_per_s(self) -> float:
        """Frames rendered and written per second (skipped ones not counted)."""
        return self.written / self.seconds if self.seconds > 0 else 0.0


def encode_image(image: np.ndarray, fmt: str, quality: int = 90) -> bytes:
    """JPEG (``quality`` 1-100) or PNG bytes of a BGR image; RobotdError if OpenCV refuses."""
    params = (
        [cv2.IMWRITE_JPEG_QUALITY, quality] if fmt == "jpg" else [cv2.IMWRITE_PNG_COMPRESSION, 3]
    )
    ok, buf = cv2.imencode(f".{fmt}", image, params)
    if not ok:
        raise RobotdError(f"OpenCV could not encode a {image.shape} image as {fmt}")
    return bytes(buf.tobytes())


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as fh:
        fh.write(data)
    os.replace(tmp, path)


def config_digest(cfg: Config) -> str:
    """A short hash of the config sections that change what a frame looks like."""
    text = dump_toml(cfg)
    keep, on = [], False
    for line in text.splitlines():
        if line.startswith("["):
            on = line.strip("[] ") in ("camera", "omni", "sim", "field")
        if on:
            keep.append(line.split("#", 1)[0].rstrip())
    return hashlib.sha256("\n".join(keep).encode()).hexdigest()[:16]


def _format_scene(plan: FramePlan, cfg: Config) -> tuple[str, str]:
    _, robots, ball = scene_for(plan, cfg)
    obstacles = ";".join(f"{x:.3f}:{y:.3f}:{r:.3f}" for x, y, r in robots)
    return obstacles, "" if ball is None else f"{ball[0]:.3f}:{ball[1]:.3f}"


def write_labels(out: Path, plans: Iterable[FramePlan], cfg: Config, ext: str) -> int:
    """Rewrite labels.csv (atomically) with the planned frames whose image exists."""
    tmp = out / f".{CSV_NAME}.tmp"
    rows = 0
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(CSV_FIELDS)
        for p in plans:
            rel = p.rel_path(ext)
            if not (out / rel).exists():
                continue
            obstacles, ball = _format_scene(p, cfg)
            writer.writerow(
                [p.frame, p.cell, f"{p.x:.3f}", f"{p.y:.3f}", f"{p.theta:.3f}", p.render_seed,
                 p.source, obstacles, ball, rel]
            )  # fmt: skip
            rows += 1
    os.replace(tmp, out / CSV_NAME)
    return rows


def read_labels(out: str | os.PathLike[str]) -> list[dict[str, str]]:
    """The rows of a dataset's (or recording's) labels.csv as dicts (all values strings).

    Raises ConfigError naming the file (and the line) when it is not UTF-8 CSV whose header
    has every column of CSV_FIELDS, once each, and whose rows have as many fields as the
    header; OSError when it cannot be read.
    """
    path = Path(out) / CSV_NAME
    with open(path, "rb") as fh:
        data = fh.read()
    return parse_labels(data, str(path))


def parse_labels(data: bytes, source: str = CSV_NAME) -> list[dict[str, str]]:
    """:func:`read_labels` on the bytes of a labels.csv; ``source`` names it in errors."""
    return list(iter_labels(data, source))


def iter_labels(
    data: bytes, source: str = CSV_NAME, *, columns: Sequence[str] = CSV_FIELDS, exact: bool = False
) -> Iterator[dict[str, str]]:
    """The rows of a labels.csv's bytes one by one, checked as :func:`read_labels` says.

    The header must have every one of ``columns``; with ``exact``, those and no others, in
    that order (for a file the recorder appends rows to). ConfigError names ``source``.
    """
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(
            f"{source} is not UTF-8 text (byte 0x{err.object[err.start]:02x} at offset "
            f"{err.start}); it is not a labels file this robotd wrote"
        ) from None
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = next(reader, None)
        if header is None:
            raise ConfigError(f"{source} is empty; a labels file starts with its header row")
        if exact and header != list(columns):
            raise ConfigError(
                f"{source}: the header is {', '.join(header)[:200]}; expected exactly "
                f"{', '.join(columns)}"
            )
        missing = [f for f in columns if f not in header]
        if missing:
            raise ConfigError(
                f"{source}: the header lacks column(s) {', '.join(missing)}; "
                f"got {', '.join(header)[:200]}"
            )
        twice = sorted(f for f, n in Counter(header).items() if n > 1)
        if twice:
            raise ConfigError(f"{source}: column(s) {', '.join(twice)[:200]} appear twice")
        for fields in reader:
            if len(fields) != len(header):
                raise ConfigError(
                    f"{source} line {reader.line_num}: {len(fields)} fields, the header has "
                    f"{len(header)}"
                )
            yield dict(zip(header, fields, strict=True))
    except csv.Error as err:
        raise ConfigError(f"{source} line {reader.line_num}: not CSV ({err})") from None


def read_meta(path: Path) -> dict[str, Any]:
    """A dataset's or recording's meta.json as a dict; ConfigError naming the file otherwise.

    Refused: bytes that are not UTF-8 JSON (robotd.untrusted_json: too deep, NaN, overlong
    integers) and JSON that is not an object. OSError when the file cannot be read.
    """
    try:
        meta = untrusted_json.loads(path.read_bytes(), what=str(path))
    except untrusted_json.UntrustedJsonError as err:
        raise ConfigError(f"{err}; remove it or use another --out") from None
    if not isinstance(meta, dict):
        raise ConfigError(
            f"{path} holds a JSON {type(meta).__name__}, not an object; it is not a "
            "meta.json this robotd wrote: remove it or use another --out"
        )
    return meta


def _check_meta(out: Path, meta: dict[str, Any]) -> None:
    path = out / META_NAME
    if path.exists():
        try:
            old = read_meta(path)
        except OSError as err:
            raise ConfigError(
                f"{path} is unreadable ({err}); remove it or use another --out"
            ) from err
        differs = [k for k in meta if old.get(k) != meta[k]]
        if differs:
            what = ", ".join(f"{k} {old.get(k)!r:.60} != {meta[k]!r}" for k in differs)
            raise ConfigError(
                f"{out} holds another dataset ({what}); resume with the same arguments "
                "and config, or choose an empty --out"
            )
    else:
        write_atomic(path, (json.dumps(meta, indent=2, sort_keys=True) + "\n").encode())


# --- rendering, in this process or in worker processes ----------------------------------

_worker: dict[str, Any] = {}


def _init_worker(
    cfg: Config, seed: int, out: str, fmt: str, quality: int, pooled: bool = True
) -> None:
    from robotd.sim.omni import OmniRenderer

    if pooled:
        cv2.setNumThreads(1)  # the processes are the parallelism
    _worker.update(renderer=OmniRenderer(cfg, seed=seed), out=Path(out), fmt=fmt, quality=quality)


def _render_chunk(plans: Sequence[FramePlan]) -> list[tuple[int, int]]:
    """Render and write ``plans``; returns (frame, bytes) for each."""
    out, fmt = _worker["out"], _worker["fmt"]
    done = []
    for p in plans:
        data = encode_image(render_plan(_worker["renderer"], p), fmt, _worker["quality"])
        write_atomic(out / p.rel_path(fmt), data)
        done.append((p.frame, len(data)))
    return done


def write_dataset(
    cfg: Config,
    out_dir: str | os.PathLike[str],
    n: int,
    seed: int,
    *,
    fmt: str = "jpg",
    quality: int = 90,
    lawnmower_frac: float = 0.5,
    workers: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> WriteStats:
    """Render frames ``0 .. n-1`` of dataset ``(n, seed)`` into ``out_dir``, skipping existing ones.

    ``progress(done, total)`` is called as frames complete (skipped ones count as done).
    Raises ConfigError when ``out_dir`` holds a dataset made with other arguments or config.
    """
    if fmt not in ("jpg", "png"):
        raise ConfigError(f"image format {fmt!r}: use 'jpg' or 'png'")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plans = plan_frames(n, seed, lawnmower_frac=lawnmower_frac)
    meta = {
        "layout": LAYOUT, "plan_version": PLAN_VERSION, "seed": seed, "n": n,
        "image_format": fmt, "lawnmower_frac": lawnmower_frac, "config": config_digest(cfg),
        "width": cfg.camera.width, "height": cfg.camera.height,
    }  # fmt: skip
    _check_meta(out, meta)
    for cell in sorted({p.cell for p in plans}):
        (out / f"{cell:03d}").mkdir(exist_ok=True)
    todo = [p for p in plans if not (out / p.rel_path(fmt)).exists()]
    skipped = n - len(todo)
    done, written, nbytes = skipped, 0, 0
    if progress:
        progress(done, n)
    t0 = time.perf_counter()
    chunks = [todo[i : i + CHUNK_FRAMES] for i in range(0, len(todo), CHUNK_FRAMES)]
    since_checkpoint = 0

    def account(results: list[tuple[int, int]]) -> None:
        nonlocal done, written, nbytes, since_checkpoint
        done += len(results)
        written += len(results)
        nbytes += sum(b for _, b in results)
        since_checkpoint += len(results)
        if since_checkpoint >= CHECKPOINT_FRAMES:
            write_labels(out, plans, cfg, fmt)
            since_checkpoint = 0
        if progress:
            progress(done, n)

    args = (cfg, seed, str(out), fmt, quality)
    if workers <= 1:
        _init_worker(*args, pooled=False)
        try:
            for chunk in chunks:
                account(_render_chunk(chunk))
        finally:
            _worker.clear()
    else:
        with ProcessPoolExecutor(workers, initializer=_init_worker, initargs=args) as pool:
            for results in pool.map(_render_chunk, chunks):
                account(results)
    seconds = time.perf_counter() - t0
    write_labels(out, plans, cfg, fmt)
    return WriteStats(n=n, written=written, skipped=skipped, seconds=seconds, bytes_written=nbytes)


def stats_dict(stats: WriteStats) -> dict[str, Any]:
    """JSON-ready form of :class:`WriteStats` with the derived rate."""
    return {**asdict(stats), "frames_per_s": stats.frames_per_s}
