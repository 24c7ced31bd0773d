"""Data sets and the evaluation: scenes, chunk cache, scores, mirror confusion, heat map."""

from __future__ import annotations

import io
import math
import struct
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest

from robotd.config import Config
from robotd.field import Grid
from robotd.training.data import (
    FrameSet,
    NpzError,
    build_dataset,
    chunk_seed,
    render_frames,
    sample_scenes,
)
from robotd.training.evaluate import heatmap_png, score

G = Grid()


class FakeRender:
    """A scriptable stand-in for OmniRenderer.render that records its calls.

    Draws a green disc with one white line whose angle follows the heading, so the
    pre-processing finds a field. Only for exercising the data plumbing.
    """

    def __init__(self) -> None:
        self.calls: list[tuple[float, float, float, int, bool]] = []

    def __call__(self, x, y, theta, *, obstacles=(), ball=None, rng=None, randomize=True):
        self.calls.append((x, y, theta, len(tuple(obstacles)), ball is not None))
        img = np.zeros((360, 640, 3), np.uint8)
        cv2.circle(img, (320, 180), 170, (40, 160, 40), -1)
        u, v = 320 + 150 * math.cos(theta), 180 - 150 * math.sin(theta)
        cv2.line(img, (320, 180), (round(u), round(v)), (255, 255, 255), 5)
        return img


def test_scenes_cover_the_grid_and_keep_robots_apart() -> None:
    scenes = list(sample_scenes(np.random.default_rng(0), 400, G, max_robots=3))
    xs = np.array([s.x for s in scenes])
    ys = np.array([s.y for s in scenes])
    assert xs.min() >= 0 and xs.max() <= G.width_m and ys.max() <= G.height_m
    assert len(set(G.cells_of(xs, ys).tolist())) > 90  # nearly every cell of 108
    counts = {len(s.obstacles) for s in scenes}
    assert counts == {0, 1, 2, 3}
    for s in scenes:
        for ox, oy, r in s.obstacles:
            assert math.hypot(ox - s.x, oy - s.y) >= 0.55 and r == 0.25
    assert 0.3 < np.mean([s.ball is not None for s in scenes]) < 0.7
    again = list(sample_scenes(np.random.default_rng(0), 5, G, max_robots=3))
    assert again == scenes[:5]  # a seed names a data set


def nearest_robot_m(scene) -> float:
    return min(
        (math.hypot(ox - scene.x, oy - scene.y) for ox, oy, _ in scene.obstacles), default=math.inf
    )


def test_contact_scenes_put_a_touching_robot_on_the_grid() -> None:
    rng = np.random.default_rng(4)
    scenes = list(sample_scenes(rng, 600, G, max_robots=3, contact_p=0.3))
    touching = [s for s in scenes if nearest_robot_m(s) <= 0.7]
    assert 0.22 < len(touching) / len(scenes) < 0.4  # 0.3, and a few placed there by chance
    for s in touching:
        assert nearest_robot_m(s) >= 0.5
        assert sum(math.hypot(ox - s.x, oy - s.y) < 0.55 for ox, oy, _ in s.obstacles) <= 1
    for s in scenes:
        for ox, oy, r in s.obstacles:
            assert 0 <= ox <= G.width_m and 0 <= oy <= G.height_m and r == 0.25
    # every scene a contact scene, even at the grid's corners
    corner = list(sample_scenes(np.random.default_rng(5), 200, G, max_robots=1, contact_p=1.0))
    assert all(0.5 <= nearest_robot_m(s) <= 0.7 for s in corner)


def test_contact_p_zero_renders_the_earlier_sets_exactly() -> None:
    before = list(sample_scenes(np.random.default_rng(9), 50, G, max_robots=3))
    assert list(sample_scenes(np.random.default_rng(9), 50, G, 3, contact_p=0.0)) == before
    with pytest.raises(ValueError, match="contact_p"):
        next(sample_scenes(np.random.default_rng(9), 1, G, 3, contact_p=1.5))


def test_render_frames_labels_and_sizes() -> None:
    fake = FakeRender()
    sets = render_frames(Config(), 12, 3, out_px=(64, 96), render=fake)
    assert set(sets) == {64, 96} and len(fake.calls) == 12
    fs = sets[64]
    assert fs.images.shape == (12, 64, 64, 3)
    assert np.array_equal(fs.cell, G.cells_of(fs.x, fs.y))
    assert [c[:3] for c in fake.calls] == list(zip(fs.x, fs.y, fs.theta, strict=True))
    assert np.all(fs.field_fraction > 0.5)


def test_chunk_cache_is_reused_and_prefix_stable(tmp_path: Path, monkeypatch) -> None:
    fake = FakeRender()
    monkeypatch.setattr("robotd.training.data.omni_renderer", lambda cfg, seed: fake)
    a = build_dataset(Config(), 30, 7, tmp_path, out_px=(64,), chunk_size=20, log=lambda m: None)
    assert len(fake.calls) == 30 and len(a[64]) == 30
    b = build_dataset(Config(), 25, 7, tmp_path, out_px=(64,), chunk_size=20, log=lambda m: None)
    assert len(fake.calls) == 30  # nothing re-rendered: 25 frames are a prefix of the chunks
    assert np.array_equal(b[64].x, np.concatenate([a[64].x[:20], a[64].x[20:25]]))
    assert chunk_seed(7, 0) != chunk_seed(7, 1) and chunk_seed(7, 0) == chunk_seed(7, 0)
    path = tmp_path / "set.npz"
    a[64].save(path)
    back = FrameSet.load(path)
    assert np.array_equal(back.images, a[64].images) and back.info == a[64].info
    c = build_dataset(
        Config(), 20, 7, tmp_path, out_px=(64,), chunk_size=20, log=lambda m: None, contact_p=0.5
    )
    assert len(fake.calls) == 50  # other data: its own directory, rendered anew
    assert (tmp_path / "seed7_contact0.5").is_dir() and c[64].info["contact_p"] == 0.5


def one_hot(cells: np.ndarray) -> np.ndarray:
    p = np.full((len(cells), G.n_cells), 1e-6, np.float32)
    p[np.arange(len(cells)), cells] = 1.0
    return p / p.sum(axis=1, keepdims=True)


def test_score_perfect_and_mirrored() -> None:
    rng = np.random.default_rng(1)
    xy = np.stack([rng.uniform(0, G.width_m, 300), rng.uniform(0, G.height_m, 300)], axis=1)
    true = G.cells_of(xy[:, 0], xy[:, 1])
    good = score(one_hot(true), xy, G)
    assert good.accuracy == 1.0 and good.mirror_confusion["any"] == 0.0
    assert good.mean_error_m < 0.4 and good.neighbour_accuracy == 1.0
    assert 0.5 < good.nees_mean < 3.0  # uniform in the cell vs cell²/12: ≈ 2
    mirrored = np.array([G.mirror_cells(int(c))["xy"] for c in true])
    bad = score(one_hot(mirrored), xy, G)
    off_centre = mirrored != true
    tr, tc = np.divmod(true, G.cols)
    mr, mc = np.divmod(mirrored, G.cols)
    far = (np.abs(tr - mr) > 1) | (np.abs(tc - mc) > 1)  # next-door mirrors are border misses
    assert 0 < (off_centre & ~far).sum() < 20
    assert bad.accuracy == pytest.approx(1 - off_centre.mean())
    assert bad.mirror_confusion["xy"] == pytest.approx(far.mean())
    assert bad.mean_error_m > 2.0
    s = bad.summary()
    assert {"accuracy", "mean_error_m", "n"} <= set(s) and s["n"] == 300
    assert np.nanmin(bad.per_cell_accuracy) == 0.0 and bad.per_cell_count.sum() == 300


def test_heatmap_png(tmp_path: Path) -> None:
    acc = np.linspace(0, 1, G.n_cells)
    acc[5] = np.nan
    path = heatmap_png(acc, G, tmp_path / "h.png", title="t", px_per_cell=80)
    img = cv2.imread(str(path))
    assert img.shape == (12 * 80 + 30, 9 * 80, 3)
    # Cell 0 (bottom-left, accuracy 0) is red, cell 107 (top-right, 1.0) green; the
    # sampled pixels avoid the text and the drawn field lines.
    b0 = img[30 + 11 * 80 + 40, 60]
    b107 = img[30 + 40, 8 * 80 + 60]
    assert b0[2] > 200 and b0[1] < 50 and b107[1] > 200 and b107[2] < 50


def _small_set() -> FrameSet:
    return FrameSet(
        np.zeros((2, 4, 4, 3), np.uint8),
        np.array([1.0, 2.0]),
        np.array([3.0, 4.0]),
        np.array([0.1, -0.2]),
        np.array([5, 6], np.int64),
        np.array([0.9, 0.8]),
        {"seed": 1},
    )


def _npz(**arrays: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _fields(fs: FrameSet) -> dict[str, np.ndarray]:
    return {
        "images": fs.images, "x": fs.x, "y": fs.y, "theta": fs.theta, "cell": fs.cell,
        "field_fraction": fs.field_fraction, "info": np.array(repr(fs.info)),
    }  # fmt: skip


# Inputs of the fuzz target "dataset" (tests/fuzz) that escaped FrameSet.load as another
# exception type, or as a ValueError that did not name the file, before.
@pytest.mark.parametrize(
    ("data", "match"),
    [
        pytest.param(b"PK\x03\x04 not a zip", "not a readable .npz", id="BadZipFile"),
        pytest.param(_npz(images=np.zeros(3), info=np.array("{}")), "no array 'x'", id="KeyError"),
        pytest.param(
            _npz(**{**_fields(_small_set()), "info": np.array("[" * 200)}),
            "info is not a Python literal",
            id="SyntaxError-info",
        ),
        pytest.param(
            _npz(**{**_fields(_small_set()), "x": np.zeros(3)}), "x must be 2 floats", id="length"
        ),
        pytest.param(
            _npz(**{**_fields(_small_set()), "cell": np.array([0, 999])}),
            "cell numbers",
            id="cell",
        ),
    ],
)
def test_a_file_that_is_not_a_frame_set_is_an_error_naming_it(
    tmp_path: Path, data: bytes, match: str
) -> None:
    path = tmp_path / "set.npz"
    path.write_bytes(data)
    with pytest.raises(NpzError, match=match) as info:
        FrameSet.load(path)
    assert str(path) in str(info.value)


def test_a_header_claiming_terabytes_is_refused_before_allocating(tmp_path: Path) -> None:
    # MemoryError before: np.load allocated what the header said.
    header = io.BytesIO()
    shape = (2**40, 4, 4, 3)
    np.lib.format.write_array_header_1_0(
        header, {"descr": "|u1", "fortran_order": False, "shape": shape}
    )
    path = tmp_path / "set.npz"
    with zipfile.ZipFile(path, "w") as zf:
        for key, arr in _fields(_small_set()).items():
            zf.writestr(f"{key}.npy", _npy(arr) if key != "images" else header.getvalue() + b"x")
    with pytest.raises(NpzError, match=r"images claims \(1099511627776, 4, 4, 3\)") as info:
        FrameSet.load(path)
    assert str(path) in str(info.value)


def test_an_npy_header_with_an_unclosed_bracket_names_the_file(tmp_path: Path) -> None:
    # tokenize.TokenError (not a ValueError) escaped from numpy's header parser before:
    # found by the fuzz target "dataset" in its long run.
    text = b"{'descr': '<f8', 'fortran_order': False, 'shape': (2, }"
    header = text + b" " * (117 - len(text)) + b"\n"
    npy = b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header + bytes(16)
    path = tmp_path / "set.npz"
    with zipfile.ZipFile(path, "w") as zf:
        for key, arr in _fields(_small_set()).items():
            zf.writestr(f"{key}.npy", npy if key == "x" else _npy(arr))
    for read in (FrameSet.load, FrameSet.count):
        with pytest.raises(NpzError, match=r"x is not a \.npy array \(TokenError") as info:
            read(path)
        assert str(path) in str(info.value)


def _npy(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr)
    return buf.getvalue()


def test_a_member_name_that_is_not_utf8_names_the_file(tmp_path: Path) -> None:
    # UnicodeDecodeError from zipfile before (the fuzzer's first find in this target).
    good = bytearray(_npz(**_fields(_small_set())))
    at = good.index(b"images.npy", good.index(b"PK\x01\x02"))  # its central directory entry
    good[at - 46 + 9] |= 0x08  # general-purpose flag bit 11: the name is UTF-8
    good[at] = 0xFF
    path = tmp_path / "set.npz"
    path.write_bytes(bytes(good))
    with pytest.raises(NpzError, match=r"not a readable \.npz \(UnicodeDecodeError") as info:
        FrameSet.load(path)
    assert str(path) in str(info.value)


def test_save_load_count_round_trip_and_a_damaged_chunk_is_rendered_again(
    tmp_path: Path, monkeypatch
) -> None:
    fs = _small_set()
    fs.save(tmp_path / "s.npz")
    back = FrameSet.load(tmp_path / "s.npz")
    assert FrameSet.count(tmp_path / "s.npz") == 2 and back.info == fs.info
    assert np.array_equal(back.images, fs.images) and back.images.flags.writeable
    assert [p.name for p in tmp_path.iterdir()] == ["s.npz"]  # no temporary left
    fake = FakeRender()
    monkeypatch.setattr("robotd.training.data.omni_renderer", lambda cfg, seed: fake)
    logs: list[str] = []
    build_dataset(Config(), 4, 7, tmp_path, out_px=(64,), chunk_size=4, log=logs.append)
    chunk = tmp_path / "seed7" / "chunk000_64px.npz"
    chunk.write_bytes(chunk.read_bytes()[:100])  # a chunk cut short
    again = build_dataset(Config(), 4, 7, tmp_path, out_px=(64,), chunk_size=4, log=logs.append)
    assert len(fake.calls) == 8 and len(again[64]) == 4
    assert any("rendering chunk 0 again" in line and str(chunk) in line for line in logs)
