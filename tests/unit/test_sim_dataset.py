"""Datasets in the paper's layout: the plan, the files, the CSV, resuming, the CLI."""

from __future__ import annotations

import argparse
import json
import re

import cv2
import numpy as np
import pytest

from robotd.commands import dataset as dataset_cmd
from robotd.config import load_config
from robotd.errors import ConfigError
from robotd.field import Grid
from robotd.sim.dataset import balance, iter_samples, plan_frames
from robotd.sim.dataset_io import CSV_FIELDS, read_labels, write_dataset

NAME = re.compile(r"^f(\d{6})_x(-?\d+\.\d{3})_y(-?\d+\.\d{3})_t(-?\d+\.\d{3})\.(jpg|png)$")


@pytest.fixture(scope="module")
def cfg():
    return load_config(env={})


def test_plan_is_deterministic_and_balanced():
    a, b = plan_frames(2160, 7), plan_frames(2160, 7)
    assert a == b and len(a) == 2160
    assert plan_frames(2160, 8) != a
    bal = balance(a)
    assert bal["cell_min"] >= 16 and bal["cell_max"] <= 24  # 20 per cell on average
    assert bal["sector_min"] >= 0.85 * 2160 / 8
    assert {p.source for p in a} == {"lawnmower", "walk"}
    grid = Grid()
    for p in a:
        assert grid.cell_of(p.x, p.y) == p.cell
        assert -np.pi < p.theta <= np.pi + 1e-3


def test_file_names_carry_the_pose():
    for p in plan_frames(300, 2)[::17]:
        m = NAME.match(p.file_name("jpg"))
        assert m, p.file_name("jpg")
        assert int(m[1]) == p.frame
        assert (float(m[2]), float(m[3]), float(m[4])) == (p.x, p.y, p.theta)
        assert p.rel_path("jpg").startswith(f"{p.cell:03d}/")


def test_write_resume_and_csv_consistency(tmp_path, cfg):
    out = tmp_path / "set"
    seen: list[tuple[int, int]] = []
    stats = write_dataset(cfg, out, 16, 5, fmt="png", progress=lambda d, t: seen.append((d, t)))
    assert stats.written == 16 and stats.skipped == 0
    assert seen[0] == (0, 16) and seen[-1] == (16, 16)
    rows = read_labels(out)
    assert [int(r["frame"]) for r in rows] == list(range(16))
    assert tuple(rows[0].keys()) == CSV_FIELDS
    for r in rows:
        m = NAME.match(r["file"].split("/")[1])
        assert m and r["file"].startswith(f"{int(r['cell']):03d}/")
        assert (m[2], m[3], m[4]) == (r["x"], r["y"], r["theta"])
        assert (out / r["file"]).is_file()
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == sorted(
        {r["file"][:3] for r in rows}
    )
    # Lose some frames and the CSV's tail, as an interrupted run would.
    lost = [rows[i]["file"] for i in (3, 9, 15)]
    before = {f: (out / f).read_bytes() for f in lost}
    for f in lost:
        (out / f).unlink()
    (out / "labels.csv").write_text("frame,cell\n0,0\n", encoding="utf-8")
    again = write_dataset(cfg, out, 16, 5, fmt="png")
    assert again.written == 3 and again.skipped == 13
    assert {f: (out / f).read_bytes() for f in lost} == before  # same bytes: deterministic
    assert read_labels(out) == rows
    with pytest.raises(ConfigError, match="another dataset"):
        write_dataset(cfg, out, 17, 5, fmt="png")


def test_iter_samples_gives_the_written_images(tmp_path, cfg):
    write_dataset(cfg, tmp_path, 6, 9, fmt="png")
    rows = read_labels(tmp_path)
    for row, sample in zip(rows, iter_samples(cfg, 6, 9), strict=True):
        image, x, y, theta = sample
        assert (f"{x:.3f}", f"{y:.3f}", f"{theta:.3f}") == (row["x"], row["y"], row["theta"])
        assert np.array_equal(cv2.imread(str(tmp_path / row["file"])), image)
        assert image.shape == (cfg.camera.height, cfg.camera.width, 3)


def test_cli_writes_a_set_with_progress_and_json(tmp_path, capsys):
    # The command module itself: robotd.cli builds every subcommand's parser, which imports
    # other areas' heavy modules (seconds on a busy machine).
    parser = argparse.ArgumentParser()
    dataset_cmd.add_arguments(parser)
    rc = dataset_cmd.run(
        parser.parse_args(["--n", "6", "--seed", "1", "--out", str(tmp_path), "--json"])
    )
    assert rc == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out.strip().splitlines()[-1])
    assert summary["written"] == 6 and summary["n"] == 6
    assert "6/6" in captured.err  # the progress bar
    assert len(read_labels(tmp_path)) == 6
    assert json.loads((tmp_path / "meta.json").read_text())["seed"] == 1


# Inputs of the fuzz target "dataset" (tests/fuzz) that escaped as another exception
# type, or gave rows with None in them, before.
_HEADER = ",".join(CSV_FIELDS).encode()


@pytest.mark.parametrize(
    ("data", "match"),
    [
        pytest.param(_HEADER + b"\n0,\xff,1\n", "not UTF-8 text", id="UnicodeDecodeError"),
        pytest.param(_HEADER + b"\n0,17,1.0\n", "line 2: 3 fields, the header has 10", id="short"),
        pytest.param(_HEADER + b"\n" + b"0," * 11 + b"x\n", "12 fields", id="long"),
        pytest.param(b"", "is empty", id="empty"),
        pytest.param(b"a,b\n1,2\n", "lacks column", id="not-labels"),
        pytest.param(_HEADER + b",frame\n", "frame appear twice", id="twice"),
        pytest.param(_HEADER + b'\n"' + b"x" * 200_000 + b'"\n', "not CSV", id="csv.Error"),
    ],
)
def test_malformed_labels_are_config_errors_naming_the_file(tmp_path, data, match):
    (tmp_path / "labels.csv").write_bytes(data)
    with pytest.raises(ConfigError, match=match) as info:
        read_labels(tmp_path)
    assert str(tmp_path / "labels.csv") in str(info.value)


@pytest.mark.parametrize(
    ("data", "match"),
    [
        pytest.param(b"[1, 2]", "not an object", id="AttributeError"),
        pytest.param(b"[" * 1200, "nested", id="RecursionError"),
        pytest.param(b'{"layout": "\xff"}', "not UTF-8", id="UnicodeDecodeError"),
        pytest.param(b'{"seed": ' + b"9" * 4400 + b"}", "not UTF-8 JSON", id="ValueError-digits"),
        pytest.param(b'{"seed": NaN}', "NaN", id="nan"),
    ],
)
def test_malformed_meta_is_a_config_error_naming_the_file(tmp_path, cfg, data, match):
    (tmp_path / "meta.json").write_bytes(data)
    with pytest.raises(ConfigError, match=match) as info:
        write_dataset(cfg, tmp_path, 2, 1, fmt="png")
    assert str(tmp_path / "meta.json") in str(info.value)
    assert not (tmp_path / "labels.csv").exists()  # refused before anything was written
