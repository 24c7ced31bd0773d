"""Camera frame sources behind one interface (:class:`FrameSource`): ``v4l2``, ``file``, ``sim``.

Backends are imported lazily (``robotd.sensors.camera.V4l2FrameSource`` imports OpenCV on
first use); build one from config with :func:`robotd.sensors.open_camera`.
"""

from __future__ import annotations

import importlib
from typing import Any

from robotd.sensors.camera.base import (
    CameraFormatError,
    DeviceGoneError,
    EndOfStream,
    Frame,
    FrameSource,
)

_LAZY = {
    "V4l2FrameSource": "robotd.sensors.camera.v4l2",
    "FileFrameSource": "robotd.sensors.camera.file",
    "SimFrameSource": "robotd.sensors.camera.sim",
}

__all__ = [
    "CameraFormatError",
    "DeviceGoneError",
    "EndOfStream",
    "FileFrameSource",
    "Frame",
    "FrameSource",
    "SimFrameSource",
    "V4l2FrameSource",
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
