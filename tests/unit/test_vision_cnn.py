"""CnnLocalizer on real exported ONNX files: shapes, metadata checks, clear errors."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from robotd.config import Config
from robotd.errors import ModelError
from robotd.vision.cnn import CnnLocalizer, read_model_meta, resolve_model_path
from robotd.vision.model_meta import ModelMeta

torch = pytest.importorskip("torch", reason="needs the train extra (torch) to export a model")
pytest.importorskip("onnx", reason="needs the train extra (onnx)")

from robotd.training.export import check_export, export_onnx  # noqa: E402
from robotd.training.model import ArchSpec, PaperCnn  # noqa: E402

PX = 64


def make_model(tmp_path: Path, encoding: str = "linemark", px: int = PX) -> Path:
    torch.manual_seed(0)
    net = PaperCnn(ArchSpec(input_px=px, heading_input=encoding == "heading")).eval()
    meta = ModelMeta(input_px=px, encoding=encoding, trained={"data": {"data_seed": 5}})
    return export_onnx(net, meta, tmp_path / f"{encoding}{px}.onnx")


def cfg_for(px: int = PX) -> Config:
    cfg = Config()
    return replace(cfg, vision=replace(cfg.vision, input_px=px))


def omni_like_frame(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = np.zeros((360, 640, 3), np.uint8)
    import cv2

    cv2.circle(img, (320, 180), 170, (40, 160, 40), -1)
    for _ in range(5):
        p0, p1 = rng.integers(150, 500, 2), rng.integers(30, 330, 2)
        cv2.line(img, (int(p0[0]), int(p1[0])), (int(p0[1]), int(p1[1])), (255, 255, 255), 4)
    return img


def test_infer_gives_probabilities_cell_and_covariance(tmp_path: Path) -> None:
    path = make_model(tmp_path)
    loc = CnnLocalizer.from_config(cfg_for(), model_path=path)
    res = loc.infer(omni_like_frame(), math.pi / 3)
    assert res.probs.shape == (108,) and res.probs.dtype == np.float32
    assert res.probs.sum() == pytest.approx(1.0, abs=1e-5)
    assert res.cell == int(np.argmax(res.probs)) and res.p == pytest.approx(res.probs.max())
    assert res.xy.shape == (2,) and res.cov.shape == (2, 2)
    assert np.all(np.linalg.eigvalsh(res.cov) > 0)
    assert res.usable and 0.5 < res.field_fraction <= 1.0
    # The heading is part of the input: another heading, other probabilities.
    other = loc.infer(omni_like_frame(), -math.pi / 3)
    assert not np.allclose(other.probs, res.probs)


def test_batch_axis_is_dynamic_and_matches_torch(tmp_path: Path) -> None:
    torch.manual_seed(1)
    net = PaperCnn(ArchSpec(input_px=PX)).eval()
    path = export_onnx(net, ModelMeta(input_px=PX), tmp_path / "m.onnx")
    assert check_export(net, path, n=3) < 1e-5


def test_heading_input_model(tmp_path: Path) -> None:
    path = make_model(tmp_path, "heading")
    loc = CnnLocalizer.from_config(cfg_for(), model_path=path)
    a = loc.infer(omni_like_frame(), 0.0).probs
    b = loc.infer(omni_like_frame(), 2.0).probs
    assert a.shape == (108,) and not np.allclose(a, b)


def test_metadata_round_trip(tmp_path: Path) -> None:
    meta = read_model_meta(make_model(tmp_path, "derotate"))
    assert meta.input_px == PX and meta.encoding == "derotate" and meta.n_classes == 108
    assert meta.grid.cols == 9 and meta.trained["data"]["data_seed"] == 5


def test_metadata_covariance_floor_is_used(tmp_path: Path) -> None:
    from robotd.training.export import write_meta

    path = make_model(tmp_path)
    base = CnnLocalizer.from_config(cfg_for(), model_path=path)
    assert base.to_position.floor_m2 == pytest.approx(0.75**2 / 12)
    write_meta(path, replace(read_model_meta(path), cov_floor_m2=0.004))
    loc = CnnLocalizer.from_config(cfg_for(), model_path=path)
    assert loc.meta.cov_floor_m2 == 0.004 and loc.to_position.floor_m2 == 0.004
    a = base.infer(omni_like_frame(), 0.5)
    b = loc.infer(omni_like_frame(), 0.5)
    assert np.allclose(a.probs, b.probs)
    assert b.cov == pytest.approx(a.cov - (0.75**2 / 12 - 0.004) * np.eye(2))


def test_config_mismatch_is_a_clear_model_error(tmp_path: Path) -> None:
    path = make_model(tmp_path)
    with pytest.raises(ModelError, match="input 64 px"):
        CnnLocalizer.from_config(cfg_for(96), model_path=path)
    cfg = cfg_for()
    lm = replace(cfg, vision=replace(cfg.vision, line_mark_width_px=5))
    with pytest.raises(ModelError, match="line mark 20x160"):
        CnnLocalizer.from_config(lm, model_path=path)
    # Tools that evaluate any model adopt its own sizes instead.
    loc = CnnLocalizer.from_config(cfg_for(96), model_path=path, adopt_model=True)
    assert loc.preprocessor.out_px == PX


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # the legacy exporter, on purpose
def test_missing_and_foreign_models(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="not found"):
        CnnLocalizer.from_config(cfg_for(), model_path=tmp_path / "nope.onnx")
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not a model")
    with pytest.raises(ModelError, match="cannot load"):
        CnnLocalizer.from_config(cfg_for(), model_path=junk)
    plain = tmp_path / "plain.onnx"
    net = PaperCnn(ArchSpec(input_px=PX)).eval()
    torch.onnx.export(
        net, (torch.zeros(1, 3, PX, PX),), str(plain), input_names=["image"], dynamo=False
    )
    with pytest.raises(ModelError, match="no 'robotd' metadata"):
        CnnLocalizer.from_config(cfg_for(), model_path=plain)


def test_relative_model_paths_resolve_against_the_repo() -> None:
    p = resolve_model_path("models/robotd-cnn.onnx")
    assert p.is_absolute() and p.parts[-2:] == ("models", "robotd-cnn.onnx")
    assert resolve_model_path("/abs/x.onnx") == Path("/abs/x.onnx")


def test_calibrate_covariance_writes_the_floor(tmp_path: Path) -> None:
    from robotd.field import Grid
    from robotd.training.data import FrameSet
    from robotd.training.export import calibrate_covariance

    path = make_model(tmp_path)
    rng = np.random.default_rng(0)
    n = 40
    x, y = rng.uniform(0, 6.75, n), rng.uniform(0, 9.0, n)
    images = rng.integers(0, 255, (n, PX, PX, 3), dtype=np.uint8)
    frames = FrameSet(images, x, y, rng.uniform(-3, 3, n), Grid().cells_of(x, y), np.ones(n), {})
    floor = calibrate_covariance(path, frames)
    meta = read_model_meta(path)
    assert meta.cov_floor_m2 == pytest.approx(floor, rel=1e-3) and floor > 0
