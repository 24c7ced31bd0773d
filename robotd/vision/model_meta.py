"""What a localization model was trained with, stored in its ONNX metadata.

One metadata key, ``robotd``, holds a JSON object (so the ONNX file is self-describing
and the run time can refuse a model that does not match the config):

``format`` (int, this schema's version), ``input_px``, ``ip_px``, ``encoding``
(``linemark`` / ``none`` / ``derotate`` / ``heading``), ``line_mark_width_px`` and
``line_mark_length_px`` (pixels of the ``ip_px`` Ip, the paper's units; the input image
gets them scaled by input_px / ip_px), ``grid`` (cols, rows, cell_m), ``n_classes``,
``cov_floor_m2`` (the position covariance floor fitted on validation frames, or null),
and free-form ``trained`` facts (data seed and size, epochs, accuracy, time).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import Any, Final

from robotd.errors import ModelError
from robotd.field import Grid
from robotd.vision.linemark import Encoding

META_KEY: Final = "robotd"
META_FORMAT: Final = 1
INPUT_IMAGE: Final = "image"  # float32 (N, 3, S, S), BGR in [0, 1]
INPUT_HEADING: Final = "heading"  # float32 (N, 2), (cos θ_f, sin θ_f); "heading" encoding only
OUTPUT_PROBS: Final = "probs"  # float32 (N, n_classes), softmax


@dataclass(frozen=True)
class ModelMeta:
    """The facts a model carries; see the module docstring."""

    input_px: int
    encoding: str = "linemark"
    line_mark_width_px: float = 20.0
    line_mark_length_px: float = 160.0
    ip_px: int = 360
    grid_cols: int = 9
    grid_rows: int = 12
    cell_m: float = 0.75
    cov_floor_m2: float | None = None  # None: cell²/12 (robotd.vision.estimate)
    trained: dict[str, Any] = field(default_factory=dict)

    @property
    def n_classes(self) -> int:
        """Classes = grid cells (108 for the paper's grid)."""
        return self.grid_cols * self.grid_rows

    @property
    def grid(self) -> Grid:
        """The classification grid the model predicts on."""
        return Grid(cols=self.grid_cols, rows=self.grid_rows, cell_m=self.cell_m)

    @property
    def encoding_spec(self) -> Encoding:
        """How to draw (or otherwise feed) the heading, as trained."""
        return Encoding(
            mode=self.encoding,
            width_px=self.line_mark_width_px,
            length_px=self.line_mark_length_px,
            ip_px=self.ip_px,
        )

    def to_json(self) -> str:
        """The metadata value stored under :data:`META_KEY`."""
        d = asdict(self)
        d["format"] = META_FORMAT
        d["n_classes"] = self.n_classes
        d["grid"] = [self.grid_cols, self.grid_rows, self.cell_m]
        enc = self.encoding_spec
        scale = self.input_px / float(self.ip_px)
        d["line_mark_input_px"] = (
            [self.line_mark_width_px * scale, self.line_mark_length_px * scale]
            if enc.mode == "linemark"
            else None
        )
        for k in ("grid_cols", "grid_rows", "cell_m"):
            d.pop(k)
        return json.dumps(d, sort_keys=True)

    @classmethod
    def from_json(cls, text: str, *, where: str = "model") -> ModelMeta:
        """Parse the metadata; ModelError naming ``where`` if it is missing or malformed."""
        try:
            d = json.loads(text)
            if int(d.get("format", 0)) != META_FORMAT:
                raise ModelError(
                    f"{where}: metadata format {d.get('format')!r}, this robotd reads {META_FORMAT}"
                )
            cols, rows, cell_m = d["grid"]
            return cls(
                input_px=int(d["input_px"]),
                encoding=str(d["encoding"]),
                line_mark_width_px=float(d["line_mark_width_px"]),
                line_mark_length_px=float(d["line_mark_length_px"]),
                ip_px=int(d["ip_px"]),
                grid_cols=int(cols),
                grid_rows=int(rows),
                cell_m=float(cell_m),
                cov_floor_m2=None if d.get("cov_floor_m2") is None else float(d["cov_floor_m2"]),
                trained=dict(d.get("trained") or {}),
            )
        except ModelError:
            raise
        except (ValueError, KeyError, TypeError) as err:
            raise ModelError(f"{where}: unreadable '{META_KEY}' metadata ({err!r})") from err
