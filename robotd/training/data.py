"""Labelled frames for training and evaluation, rendered through the omni simulator.

A :class:`FrameSet` holds pre-processed Ip images (section 3.1, at the CNN input size)
with their ground truth (x, y, θ, cell). The heading encoding (line mark, de-rotation) is
*not* baked in: it is applied when a batch is drawn, so one rendered set serves every
ablation variant and the heading can be jittered like a real gyro's.

Scenes: robot position uniform over the 108-cell grid, heading uniform, 0..``max_robots``
other robots (occluders) placed uniformly on the grid at least ``ROBOT_CLEARANCE_M`` from
ours, a ball on the field with probability ``BALL_P``; the renderer adds its own noise,
lighting and surroundings (``randomize=True``). With ``contact_p`` > 0, that fraction of
scenes has one of the other robots touching ours (centre ``CONTACT_RANGE_M`` away, any
bearing): in a match robots push and pin each other at 0.5 m, which uniform placement
hardly shows (the 0.55-0.7 m ring is 1 % of the field per robot). ``contact_p`` 0 draws
nothing extra, so the sets of earlier models are rendered exactly as before. Everything
is drawn from ``numpy.random.default_rng(seed)``, so a seed names a data set exactly.

torch-free: `robotd eval` uses this module at run time.
"""

from __future__ import annotations

import ast
import math
import os
import struct
import time
import zipfile
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from tokenize import TokenError
from typing import Any, Final, Protocol

import cv2
import numpy as np
import numpy.typing as npt

from robotd.config import Config
from robotd.field import Grid
from robotd.vision.preprocess import Preprocessor

ROBOT_RADIUS_M: Final = 0.25  # other robots, as occluders (MSL/KRSBI size class)
ROBOT_CLEARANCE_M: Final = 0.55  # their centre at least this far from ours (two bodies)
CONTACT_RANGE_M: Final = (0.5, 0.7)  # a touching robot's centre distance (two radii, a gap)
BALL_P: Final = 0.5


class RenderFn(Protocol):
    """The renderer's call (robotd.sim.omni.OmniRenderer.render)."""

    def __call__(
        self,
        x: float,
        y: float,
        theta: float,
        *,
        obstacles: Any = (),
        ball: Any = None,
        rng: np.random.Generator | None = None,
        randomize: bool = True,
    ) -> npt.NDArray[np.uint8]: ...


@dataclass(frozen=True)
class Scene:
    """One frame's ground truth: pose (m, rad), occluding robots (x, y, r), ball or None."""

    x: float
    y: float
    theta: float
    obstacles: tuple[tuple[float, float, float], ...]
    ball: tuple[float, float] | None


def sample_scenes(
    rng: np.random.Generator, n: int, grid: Grid, max_robots: int, *, contact_p: float = 0.0
) -> Iterator[Scene]:
    """``n`` random scenes on ``grid`` (see the module docstring)."""
    if not 0.0 <= contact_p <= 1.0:
        raise ValueError(f"contact_p {contact_p}: a probability, 0..1")
    for _ in range(n):
        x = float(rng.uniform(0.0, grid.width_m))
        y = float(rng.uniform(0.0, grid.height_m))
        theta = float(rng.uniform(-math.pi, math.pi))
        obstacles: list[tuple[float, float, float]] = []
        k = int(rng.integers(0, max_robots + 1)) if max_robots > 0 else 0
        if contact_p > 0.0 and max_robots > 0 and rng.random() < contact_p:
            obstacles.append(_touching_robot(rng, x, y, grid))
            k = max(k, 1)
        while len(obstacles) < k:
            ox, oy = rng.uniform(0.0, grid.width_m), rng.uniform(0.0, grid.height_m)
            if math.hypot(ox - x, oy - y) >= ROBOT_CLEARANCE_M:
                obstacles.append((float(ox), float(oy), ROBOT_RADIUS_M))
        ball = None
        if rng.random() < BALL_P:
            ball = (float(rng.uniform(0.0, grid.width_m)), float(rng.uniform(0.0, grid.height_m)))
        yield Scene(x, y, theta, tuple(obstacles), ball)


def _touching_robot(
    rng: np.random.Generator, x: float, y: float, grid: Grid
) -> tuple[float, float, float]:
    """Another robot whose body touches (or nearly) ours at (x, y), its centre on the grid."""
    d = float(rng.uniform(*CONTACT_RANGE_M))
    while True:  # at a corner a quarter of the bearings stay on the grid
        a = float(rng.uniform(-math.pi, math.pi))
        ox, oy = x + d * math.cos(a), y + d * math.sin(a)
        if 0.0 <= ox <= grid.width_m and 0.0 <= oy <= grid.height_m:
            return (ox, oy, ROBOT_RADIUS_M)


@dataclass
class FrameSet:
    """Pre-processed frames and labels. ``images`` (N, S, S, 3) uint8 BGR Ip at input size."""

    images: npt.NDArray[np.uint8]
    x: npt.NDArray[np.float64]
    y: npt.NDArray[np.float64]
    theta: npt.NDArray[np.float64]
    cell: npt.NDArray[np.int64]
    field_fraction: npt.NDArray[np.float64]
    info: dict[str, Any]

    def __len__(self) -> int:
        return int(self.images.shape[0])

    def subset(self, idx: npt.NDArray[np.int64]) -> FrameSet:
        """The frames at ``idx`` (a copy)."""
        return FrameSet(
            self.images[idx],
            self.x[idx],
            self.y[idx],
            self.theta[idx],
            self.cell[idx],
            self.field_fraction[idx],
            dict(self.info),
        )

    def head(self, m: int) -> FrameSet:
        """The first ``m`` frames (self when it has no more)."""
        return self if m >= len(self) else self.subset(np.arange(m))

    def save(self, path: str | Path) -> None:
        """Write an .npz (uncompressed: the images hardly compress, loading stays fast).

        Through a temporary file and a rename, so an interrupted save leaves no half file.
        """
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(f".{p.name}.tmp")
        with open(tmp, "wb") as fh:
            np.savez(
                fh,
                images=self.images,
                x=self.x,
                y=self.y,
                theta=self.theta,
                cell=self.cell,
                field_fraction=self.field_fraction,
                info=np.array(repr(self.info)),
            )
        os.replace(tmp, p)

    @classmethod
    def load(cls, path: str | Path) -> FrameSet:
        """Read a set written by :meth:`save`.

        OSError when the file cannot be read; NpzError (a ValueError) naming the file and
        what is wrong when it is not such a set: not an .npz of plain arrays (pickled
        objects are refused), an array missing, of another type or shape, sizes that do not
        match, a cell off the grid, or an ``info`` that is not a dict literal.
        """
        p = Path(path)
        a = read_npz(p, _FRAMESET_ARRAYS)
        images = a["images"]
        if images.dtype != np.uint8 or images.ndim != 4 or images.shape[3] != 3:
            raise NpzError(f"{p}: images must be uint8 (N, S, S, 3), got {_describe(images)}")
        n = images.shape[0]
        for key in ("x", "y", "theta", "field_fraction", "cell"):
            arr = a[key]
            kind = "iu" if key == "cell" else "f"
            if arr.dtype.kind not in kind or arr.shape != (n,):
                want = "integers" if key == "cell" else "floats"
                raise NpzError(f"{p}: {key} must be {n} {want}, got {_describe(arr)}")
        cell = a["cell"]
        if n and (cell.min() < 0 or cell.max() >= Grid().n_cells):
            raise NpzError(f"{p}: cell numbers must be 0..{Grid().n_cells - 1}")
        return cls(
            images,
            a["x"].astype(np.float64, copy=False),
            a["y"].astype(np.float64, copy=False),
            a["theta"].astype(np.float64, copy=False),
            cell.astype(np.int64, copy=False),
            a["field_fraction"].astype(np.float64, copy=False),
            _info_dict(p, a["info"]),
        )

    @staticmethod
    def count(path: str | Path) -> int:
        """How many frames the set at ``path`` holds, from its headers (no image is read).

        OSError / ValueError as :meth:`load`, for what the headers show.
        """
        p = Path(path)
        headers = read_npz(p, _FRAMESET_ARRAYS, headers_only=True)
        shape = headers["x"][0]
        if len(shape) != 1:
            raise NpzError(f"{p}: x must be one value per frame, got shape {shape}")
        return int(shape[0])

    @classmethod
    def concat(cls, sets: list[FrameSet]) -> FrameSet:
        """One set from several (infos merged into ``info["parts"]``)."""
        return cls(
            np.concatenate([s.images for s in sets]),
            np.concatenate([s.x for s in sets]),
            np.concatenate([s.y for s in sets]),
            np.concatenate([s.theta for s in sets]),
            np.concatenate([s.cell for s in sets]),
            np.concatenate([s.field_fraction for s in sets]),
            {"parts": [s.info for s in sets]},
        )


_FRAMESET_ARRAYS: Final = ("images", "x", "y", "theta", "cell", "field_fraction", "info")
MAX_INFO_CHARS: Final = 1 << 16  # a set's info is a few hundred characters
_MAX_INFLATE: Final = 1100  # deflate's largest expansion is ~1032:1
_READ_CHUNK: Final = 1 << 24


class NpzError(ValueError):
    """An .npz file that is not a frame set; the message names the file and the problem."""


def _describe(arr: npt.NDArray[Any]) -> str:
    return f"{arr.dtype} {arr.shape}"


def read_npz(path: Path, keys: tuple[str, ...], *, headers_only: bool = False) -> dict[str, Any]:
    """The arrays ``keys`` of the .npz at ``path`` (or, ``headers_only``, their (shape, dtype)).

    What ``np.load(allow_pickle=False)`` reads, with every failure a ValueError that names
    the file: not a zip, a member missing, a header that is not .npy, object (pickle)
    arrays, a size the member's bytes do not hold (checked before anything is allocated,
    so a header claiming terabytes is refused, not attempted), corrupt or truncated data.
    OSError only when the file itself cannot be read.
    """
    with open(path, "rb") as fh:  # OSError: missing, unreadable
        size = os.fstat(fh.fileno()).st_size
        try:
            with zipfile.ZipFile(fh) as zf:
                return {k: _read_member(path, zf, k, headers_only, size) for k in keys}
        except NpzError:
            raise
        except (
            zipfile.BadZipFile,
            zlib.error,
            struct.error,
            EOFError,
            OSError,
            ValueError,
            NotImplementedError,
            RuntimeError,
        ) as err:
            # zipfile's own failures: ValueError for a member name that is not UTF-8,
            # OSError for a bad seek, NotImplementedError for an unsupported compression,
            # RuntimeError for an encrypted member
            raise NpzError(f"{path}: not a readable .npz ({type(err).__name__}: {err})") from None


def _read_member(
    path: Path, zf: zipfile.ZipFile, key: str, headers_only: bool, file_bytes: int
) -> Any:
    try:
        info = zf.getinfo(f"{key}.npy")
    except KeyError:
        names = ", ".join(n.removesuffix(".npy") for n in zf.namelist())[:200]
        raise NpzError(f"{path}: no array {key!r} (it has: {names or 'nothing'})") from None
    with zf.open(info) as member:
        try:
            version = np.lib.format.read_magic(member)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(member)
            elif version == (2, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(member)
            else:
                raise NpzError(f"unsupported .npy format version {version}")
        # numpy's header parser tokenizes and literal_evals the header text: an unclosed
        # bracket raises tokenize.TokenError, which is no ValueError
        except (ValueError, SyntaxError, TypeError, TokenError, MemoryError, RecursionError) as err:
            raise NpzError(
                f"{path}: {key} is not a .npy array ({type(err).__name__}: {err})"
            ) from None
        if dtype.hasobject:
            raise NpzError(f"{path}: {key} holds Python objects (pickle), which are refused")
        if headers_only:
            return shape, dtype
        nbytes = math.prod(shape) * dtype.itemsize
        left = info.file_size - member.tell()
        if nbytes != left or dtype.itemsize == 0:
            raise NpzError(
                f"{path}: {key} claims {shape} of {dtype} ({nbytes} bytes) but holds {left}"
            )
        # The zip's sizes are believed only as far as the file's bytes can hold them
        # (deflate expands at most ~1032 times), so no header makes us allocate terabytes.
        if info.compress_size > file_bytes or info.file_size > _MAX_INFLATE * info.compress_size:
            raise NpzError(
                f"{path}: {key} claims {info.file_size} bytes from {info.compress_size} "
                f"compressed in a {file_bytes}-byte file"
            )
        out = np.empty(nbytes, np.uint8)
        view = out.data
        got = 0
        while got < nbytes:
            chunk = member.read(min(_READ_CHUNK, nbytes - got))
            if not chunk:
                raise NpzError(f"{path}: {key} is truncated ({got} of {nbytes} bytes)")
            view[got : got + len(chunk)] = chunk
            got += len(chunk)
    try:
        return out.view(dtype).reshape(shape, order="F" if fortran else "C")
    except (ValueError, TypeError) as err:  # a dtype the bytes cannot be viewed as
        raise NpzError(f"{path}: {key} cannot be read as {dtype} {shape} ({err})") from None


def _info_dict(path: Path, arr: npt.NDArray[Any]) -> dict[str, Any]:
    """The ``info`` member (the repr of a dict, saved as a 0-d string array) read back."""
    if arr.dtype.kind != "U" or arr.shape != ():
        raise NpzError(f"{path}: info must be one string, got {_describe(arr)}")
    text = str(arr)
    if len(text) > MAX_INFO_CHARS:
        raise NpzError(f"{path}: info is {len(text)} characters, over {MAX_INFO_CHARS}")
    try:
        info = ast.literal_eval(text)
    except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError) as err:
        raise NpzError(f"{path}: info is not a Python literal ({type(err).__name__})") from None
    if not isinstance(info, dict):
        raise NpzError(f"{path}: info must be a dict, got {type(info).__name__}")
    return info


def omni_renderer(cfg: Config, seed: int) -> RenderFn:
    """The simulator's omni renderer (robotd.sim.omni), imported only when needed."""
    from robotd.sim.omni import OmniRenderer

    return OmniRenderer(cfg, seed=seed).render


def chunk_seed(seed: int, chunk: int) -> int:
    """The renderer seed of chunk ``chunk`` of data set ``seed`` (32-bit, derived, not reused).

    Each chunk gets its own renderer and so its own surroundings variants: a set of K
    chunks shows K x ``sim.scene_variants`` venues, and an evaluation seed shows others.
    """
    return int(np.random.SeedSequence([int(seed), int(chunk)]).generate_state(1)[0])


def render_frames(
    cfg: Config,
    n: int,
    seed: int,
    *,
    out_px: tuple[int, ...],
    render: RenderFn | None = None,
    rng: np.random.Generator | None = None,
    progress: Callable[[int, int], None] | None = None,
    contact_p: float = 0.0,
) -> dict[int, FrameSet]:
    """Render ``n`` scenes and pre-process each to every size in ``out_px``.

    ``render`` defaults to an OmniRenderer seeded with ``seed``; ``rng`` (scenes and the
    renderer's randomness) to ``default_rng(seed)``. Returns {size: FrameSet}. Every
    size is the same Ip (``cfg.vision.ip_px``) area-resized, as at run time.
    """
    grid = Grid()
    rng = rng if rng is not None else np.random.default_rng(seed)
    render = render or omni_renderer(cfg, seed)
    pre = Preprocessor.from_config(cfg, out_px=cfg.vision.ip_px)
    images = {s: np.empty((n, s, s, 3), np.uint8) for s in out_px}
    xs, ys, ts = np.empty(n), np.empty(n), np.empty(n)
    frac = np.empty(n)
    t0 = time.monotonic()
    scenes = sample_scenes(rng, n, grid, cfg.sim.opponents, contact_p=contact_p)
    for i, sc in enumerate(scenes):
        frame = render(sc.x, sc.y, sc.theta, obstacles=sc.obstacles, ball=sc.ball, rng=rng)
        out = pre.run(frame)
        for s, arr in images.items():
            arr[i] = (
                out.image
                if s == out.image.shape[0]
                else cv2.resize(out.image, (s, s), interpolation=cv2.INTER_AREA)
            )
        frac[i] = out.field_fraction
        xs[i], ys[i], ts[i] = sc.x, sc.y, sc.theta
        if progress is not None and (i + 1) % 500 == 0:
            progress(i + 1, n)
    info = {
        "generator": "robotd.sim.omni.OmniRenderer (randomize=True)",
        "seed": int(seed),
        "n": int(n),
        "ip_px": int(cfg.vision.ip_px),
        "max_robots": int(cfg.sim.opponents),
        "contact_p": float(contact_p),
        "render_s": round(time.monotonic() - t0, 1),
    }
    cells = grid.cells_of(xs, ys)
    return {
        s: FrameSet(arr, xs, ys, ts, cells, frac, {**info, "out_px": s})
        for s, arr in images.items()
    }


def _render_chunk(job: tuple[Config, int, int, int, tuple[int, ...], str, float]) -> str:
    cfg, seed, chunk, n, sizes, directory, contact_p = job
    sets = render_frames(
        cfg,
        n,
        chunk_seed(seed, chunk),
        out_px=sizes,
        rng=np.random.default_rng([seed, chunk]),
        contact_p=contact_p,
    )
    for s, fs in sets.items():
        fs.info.update({"data_seed": seed, "chunk": chunk})
        fs.save(Path(directory) / f"chunk{chunk:03d}_{s}px.npz")
    return directory


def build_dataset(
    cfg: Config,
    n: int,
    seed: int,
    cache_dir: str | Path,
    *,
    out_px: tuple[int, ...],
    chunk_size: int = 2500,
    workers: int = 1,
    log: Callable[[str], None] = print,
    contact_p: float = 0.0,
) -> dict[int, FrameSet]:
    """Data set ``seed`` of ``n`` frames, rendered in chunks into ``cache_dir`` and reused.

    Chunk k holds scenes from ``default_rng([seed, k])`` rendered by a renderer seeded
    :func:`chunk_seed` (seed, k). Chunks already on disk are loaded, so an interrupted
    generation resumes; ``workers`` > 1 renders chunks in parallel processes. A set with
    touching robots (``contact_p`` > 0) is other data and lives in its own directory.
    """
    name = f"seed{seed}" if contact_p == 0.0 else f"seed{seed}_contact{contact_p:g}"
    directory = Path(cache_dir) / name
    directory.mkdir(parents=True, exist_ok=True)
    n_chunks = math.ceil(n / chunk_size)
    sizes = [min(chunk_size, n - k * chunk_size) for k in range(n_chunks)]

    def have(k: int) -> bool:
        # A chunk's first m scenes do not depend on its length (one rng stream per
        # chunk), so a longer chunk on disk serves a shorter request.
        for s in out_px:
            path = directory / f"chunk{k:03d}_{s}px.npz"
            if not path.exists():
                return False
            try:
                if FrameSet.count(path) < sizes[k]:
                    return False
            except ValueError as err:
                log(f"rendering chunk {k} again: {err}")
                return False
        return True

    todo = [
        (cfg, seed, k, sizes[k], tuple(out_px), str(directory), float(contact_p))
        for k in range(n_chunks)
        if not have(k)
    ]
    if todo:
        log(f"rendering {len(todo)} of {n_chunks} chunks into {directory} ({workers} workers)")
        t0 = time.monotonic()
        if workers > 1:
            import multiprocessing as mp

            with mp.get_context("fork").Pool(workers) as pool:
                for i, _ in enumerate(pool.imap_unordered(_render_chunk, todo), 1):
                    log(f"  chunk {i}/{len(todo)} done, {time.monotonic() - t0:.0f}s")
        else:
            for i, job in enumerate(todo, 1):
                _render_chunk(job)
                log(f"  chunk {i}/{len(todo)} done, {time.monotonic() - t0:.0f}s")
    out = {}
    for s in out_px:
        parts = [
            FrameSet.load(directory / f"chunk{k:03d}_{s}px.npz").head(sizes[k])
            for k in range(n_chunks)
        ]
        fs = FrameSet.concat(parts)
        fs.info = {"data_seed": seed, "n": len(fs), "chunks": n_chunks, "out_px": s,
                   "generator": parts[0].info.get("generator"), "ip_px": parts[0].info.get("ip_px"),
                   "max_robots": parts[0].info.get("max_robots"),
                   "contact_p": float(contact_p),
                   "render_s": round(sum(p.info.get("render_s", 0.0) for p in parts), 1)}  # fmt: skip
        out[s] = fs
    return out
