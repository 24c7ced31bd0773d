"""The CNN self-localizer at run time (Dikairono et al. 2020, sections 3.1-3.5) on onnxruntime.

Per frame: pre-processing (3.1) -> the heading encoding the model was trained with
(the line mark of 3.2-3.3, or our de-rotation / heading input) -> onnxruntime -> the 108
class probabilities -> arg-max cell and a sub-cell position with covariance (3.5 and
:mod:`robotd.vision.estimate`).

The daemon calls :meth:`CnnLocalizer.infer` from an executor thread (onnxruntime releases
the GIL); it never runs on the asyncio loop. No torch here.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import numpy.typing as npt

from robotd.config import Config
from robotd.errors import ModelError
from robotd.vision.estimate import ProbabilityToPosition
from robotd.vision.linemark import heading_features
from robotd.vision.model_meta import INPUT_HEADING, INPUT_IMAGE, META_KEY, ModelMeta
from robotd.vision.ort_session import open_cpu_session
from robotd.vision.preprocess import Preprocessor, U8Image

FloatArray = npt.NDArray[np.float64]
REPO_ROOT = Path(__file__).resolve().parents[2]


def resolve_model_path(path: str | Path) -> Path:
    """An absolute path as is; a relative one against the repo root, then the cwd."""
    p = Path(path).expanduser()
    if p.is_absolute():
        return p
    in_repo = REPO_ROOT / p
    return in_repo if in_repo.exists() or not p.exists() else p.resolve()


@dataclass(frozen=True)
class CnnResult:
    """One frame's localization.

    ``probs`` (n_classes,) float32; ``cell`` arg-max class; ``p`` its probability;
    ``xy`` (2,) m in frame F; ``cov`` (2, 2) m²; ``field_fraction`` share of the working
    ring the field mask covered (low: the frame shows little field and ``usable`` is
    False); ``infer_s`` wall time of the onnxruntime call.
    """

    probs: npt.NDArray[np.float32]
    cell: int
    p: float
    xy: FloatArray
    cov: FloatArray
    field_fraction: float
    usable: bool
    infer_s: float


def read_model_meta(path: Path) -> ModelMeta:
    """The :class:`ModelMeta` of an ONNX file (ModelError if it is missing or unreadable)."""
    session = _open_session(path, threads=1)
    return _meta_of(session, path)


def _open_session(path: Path, threads: int, spin: bool = False) -> object:
    if not path.is_file():
        raise ModelError(
            f"CNN model {path} not found; set vision.model to an ONNX file "
            f"(the shipped one is models/robotd-cnn.onnx; `robotd train` makes a new one)"
        )
    try:
        # spin: after a frame's idle gap a non-spinning 2-thread pool ran ~2x slower on the
        # dev VM (models/README.md); with one thread it changes nothing.
        return open_cpu_session(path, threads=threads, spin=spin)
    except Exception as err:  # onnxruntime raises its own untyped errors
        raise ModelError(f"onnxruntime cannot load {path}: {err}") from err


def _meta_of(session: object, path: Path) -> ModelMeta:
    custom = session.get_modelmeta().custom_metadata_map  # type: ignore[attr-defined]
    if META_KEY not in custom:
        raise ModelError(
            f"{path} has no '{META_KEY}' metadata: it was not made by `robotd train`, "
            f"so its input size and line mark are unknown"
        )
    return ModelMeta.from_json(custom[META_KEY], where=str(path))


class CnnLocalizer:
    """Omni frame + heading -> :class:`CnnResult`. Construct with :meth:`from_config`."""

    def __init__(
        self, session: object, meta: ModelMeta, preprocessor: Preprocessor, *, min_field: float
    ) -> None:
        self._session = session
        self.meta = meta
        self.preprocessor = preprocessor
        self.encoding = meta.encoding_spec
        self.to_position = ProbabilityToPosition(meta.grid, meta.cov_floor_m2)
        self.min_field_fraction = float(min_field)
        inputs = {i.name: i for i in session.get_inputs()}  # type: ignore[attr-defined]
        if INPUT_IMAGE not in inputs:
            raise ModelError(f"model has inputs {sorted(inputs)}, expected '{INPUT_IMAGE}'")
        shape = list(inputs[INPUT_IMAGE].shape)
        if len(shape) != 4 or shape[1:] != [3, meta.input_px, meta.input_px]:
            raise ModelError(
                f"model input '{INPUT_IMAGE}' has shape {shape}, but its metadata says "
                f"3x{meta.input_px}x{meta.input_px}"
            )
        if self.encoding.takes_heading_input != (INPUT_HEADING in inputs):
            raise ModelError(
                f"model encoding {meta.encoding!r} and its inputs {sorted(inputs)} disagree"
            )

    @classmethod
    def from_config(
        cls, cfg: Config, *, model_path: str | Path | None = None, adopt_model: bool = False
    ) -> CnnLocalizer:
        """Load ``cfg.vision.model`` (or ``model_path``) and check it against the config.

        With ``adopt_model`` (evaluation tools) the model's own input size and line mark
        replace the config's; otherwise a mismatch raises ModelError naming both values,
        since a line mark drawn at the wrong size silently ruins the accuracy.
        """
        path = resolve_model_path(model_path if model_path is not None else cfg.vision.model)
        session = _open_session(
            path, cfg.vision.intra_op_threads, spin=cfg.vision.intra_op_spinning
        )
        meta = _meta_of(session, path)
        v = cfg.vision
        if adopt_model:
            cfg = replace(cfg, vision=replace(v, input_px=meta.input_px, ip_px=meta.ip_px))
        else:
            problems = []
            if meta.input_px != v.input_px:
                problems.append(f"input {meta.input_px} px (vision.input_px = {v.input_px})")
            if meta.ip_px != v.ip_px:
                problems.append(f"Ip {meta.ip_px} px (vision.ip_px = {v.ip_px})")
            if meta.encoding == "linemark" and (
                meta.line_mark_width_px != v.line_mark_width_px
                or meta.line_mark_length_px != v.line_mark_length_px
            ):
                problems.append(
                    f"line mark {meta.line_mark_width_px:g}x{meta.line_mark_length_px:g} px "
                    f"(vision.line_mark_width_px x length_px = "
                    f"{v.line_mark_width_px}x{v.line_mark_length_px})"
                )
            if problems:
                raise ModelError(
                    f"{path} was trained with " + "; ".join(problems) + ": change the config "
                    "to match or pick a model trained for it"
                )
        pre = Preprocessor.from_config(cfg, out_px=meta.input_px)
        return cls(session, meta, pre, min_field=cfg.vision.min_field_fraction)

    def prepare(self, image_bgr: U8Image, theta_f: float) -> tuple[U8Image, float]:
        """Pre-processing + heading encoding: (the image the CNN sees, field fraction)."""
        pre = self.preprocessor.run(image_bgr)
        return self.encoding.apply(pre.image, float(theta_f)), pre.field_fraction

    def run_prepared(
        self, images: Sequence[U8Image] | npt.NDArray[np.uint8], thetas_f: npt.ArrayLike
    ) -> npt.NDArray[np.float32]:
        """onnxruntime on a batch of prepared uint8 images (N, S, S, 3) -> probs (N, n)."""
        x = np.ascontiguousarray(np.asarray(images).transpose(0, 3, 1, 2), dtype=np.float32)
        x *= 1.0 / 255.0
        feed = {INPUT_IMAGE: x}
        if self.encoding.takes_heading_input:
            feed[INPUT_HEADING] = heading_features(thetas_f)
        try:
            (probs,) = self._session.run(None, feed)  # type: ignore[attr-defined]
        except Exception as err:
            raise ModelError(f"onnxruntime failed on a {x.shape} batch: {err}") from err
        return np.asarray(probs, dtype=np.float32)

    def infer(self, image_bgr: U8Image, theta_f: float) -> CnnResult:
        """Localize one omni frame Io (uint8 BGR) given the gyro heading θ_f (rad, frame F).

        Raises ValueError for a malformed image and ModelError if onnxruntime fails.
        """
        img, fraction = self.prepare(image_bgr, theta_f)
        t0 = time.perf_counter()
        probs = self.run_prepared(img[None], [theta_f])[0]
        infer_s = time.perf_counter() - t0
        est = self.to_position(probs)
        return CnnResult(
            probs=probs,
            cell=est.cell,
            p=est.p,
            xy=est.xy,
            cov=est.cov,
            field_fraction=fraction,
            usable=fraction >= self.min_field_fraction,
            infer_s=infer_s,
        )
