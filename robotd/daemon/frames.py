"""What the CNN and the markers tasks do alike with their cameras' frames."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from robotd.errors import HardwareError, SensorTimeoutError

if TYPE_CHECKING:
    from robotd.daemon.health import Component
    from robotd.sensors.camera.base import Frame, FrameSource


def same_image(prev: np.ndarray | None, image: np.ndarray, stride: int) -> bool:
    """Whether ``image`` repeats ``prev`` exactly (sensor noise never does; a wedged
    driver hands out the same buffer again). A sparse grid every ``stride`` px is
    compared first: a moving image differs there at once."""
    return bool(
        prev is not None
        and prev.shape == image.shape
        and np.array_equal(prev[::stride, ::stride], image[::stride, ::stride])
        and np.array_equal(prev, image)
    )


async def next_frame(
    camera: FrameSource, comp: Component, timeout_s: float, name: str
) -> Frame | None:
    """The camera's next frame; None after a timeout (``comp`` failed, counted).

    Raises the source's HardwareError when it gave up, after marking ``comp`` failed
    ("``name`` lost"): the supervisor restarts the task.
    """
    try:
        frame = await camera.next_frame(timeout_s=timeout_s)
    except SensorTimeoutError as err:
        comp.failed(str(err))
        comp.fault("frame_timeouts")
        return None
    except HardwareError as err:
        comp.failed(f"{name} lost: {err}")
        comp.fault("camera_lost")
        raise
    comp.tick("frames")
    return frame
