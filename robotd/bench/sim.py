"""Benchmark stages: the simulator (omni renderer, world step, dataset frame encode).

The target: >= 200 omni frames per second at 640x360 on the 2-core dev machine
(the `sim.omni_render` stage, randomized frames with three robots and the ball).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from robotd.bench.core import Stage
from robotd.config import Config


def _renderer(seed: int = 0) -> Any:
    from robotd.sim.omni import OmniRenderer

    cfg = Config()
    renderer = OmniRenderer(cfg, seed=seed)
    for i in range(cfg.sim.scene_variants + 1):
        renderer.variant(i)  # drawn once on first use: keep that out of the timing
    return renderer


def _poses(seed: int) -> Callable[[], tuple[float, float, float]]:
    rng = np.random.default_rng(seed)
    return lambda: (rng.uniform(0, 6.75), rng.uniform(0, 9.0), rng.uniform(-np.pi, np.pi))


def _render_random() -> Callable[[], Any]:
    renderer, pose = _renderer(), _poses(1)
    robots = [(1.5, 3.0, 0.25), (4.5, 6.0, 0.25), (3.0, 7.5, 0.25)]

    def call() -> Any:
        x, y, th = pose()
        return renderer.render(x, y, th, obstacles=robots, ball=(3.4, 4.2))

    return call


def _render_plain() -> Callable[[], Any]:
    renderer, pose = _renderer(), _poses(2)
    return lambda: renderer.render(*pose(), randomize=False)


def _world_step() -> Callable[[], Any]:
    from robotd.sim.world import World

    world = World(Config(), seed=0)
    wheels = world.drive.wheel_speeds(0.8, 0.3, 1.0, world.pose[2])
    return lambda: world.step(0.01, wheels)


def _encode_jpg() -> Callable[[], Any]:
    import cv2

    img = _renderer().render(2.0, 3.0, 0.5)
    return lambda: cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])


def stages() -> list[Stage]:
    """Omni render (randomized and plain), one world step, one dataset JPEG encode."""
    out = [
        Stage("sim.omni_render", _render_random, n=400, warmup=20),
        Stage("sim.omni_render_plain", _render_plain, n=400, warmup=20),
        Stage("sim.jpeg_encode_640x360", _encode_jpg, n=200, warmup=10),
    ]
    try:
        import robotd.sim.world  # noqa: F401
    except ModuleNotFoundError:
        return out
    out.append(Stage("sim.world_step", _world_step, n=2000, warmup=50))
    return out
