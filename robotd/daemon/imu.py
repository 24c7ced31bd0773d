"""The ``imu`` task: gyro samples (any backend) -> EKF, and the heading-offset button.

The IMU source (robotd.sensors.open_imu) calibrates the bias at start-up, integrates the
eq. 7 heading and queues :class:`~robotd.sensors.imu.source.GyroSample` for the loop:
``mpu6050`` and ``sim`` read the chip in their own thread, ``mcu`` is fed by the MCU
bridge from IMU_RAW frames. This task hands each sample to the filter in time order and
tells the safety gate the gyro is fresh; until calibration is done nothing reaches the
filter and the gate sees a stale gyro, so the robot cannot move on an uncalibrated heading.

The source lives as long as the daemon (its heading offset θ_o must survive a task
restart); only a source that could not be opened at all is made again.
"""

from __future__ import annotations

import asyncio
import logging
import math
from typing import TYPE_CHECKING, Any, Final

from robotd.config import Config
from robotd.daemon.supervisor import raise_if_cancelling
from robotd.errors import SensorTimeoutError
from robotd.sensors import open_imu

if TYPE_CHECKING:
    from robotd.daemon.health import Component
    from robotd.daemon.pipeline import Pipeline
    from robotd.daemon.simrobot import SimHardware
    from robotd.sensors.imu.source import ImuSource

log = logging.getLogger(__name__)

BATCH_YIELD: Final = 5  # samples applied between yields to the loop (~1 ms of EKF work)
SAMPLE_TIMEOUT_S: Final = 0.25  # no gyro this long: the IMU is failed
STATES: Final = {"ok": "ok", "degraded": "degraded", "calibrating": "degraded",
                 "starting": "degraded"}  # fmt: skip


class ImuTask:
    """Owns the daemon's IMU source; its samples go to ``pipeline``, its state to ``comp``.

    ``sim``: the simulated robot whose fake chip the ``sim`` backend reads (None on a robot).
    """

    def __init__(
        self, cfg: Config, pipeline: Pipeline, comp: Component, sim: SimHardware | None = None
    ) -> None:
        self.cfg = cfg
        self.pipeline = pipeline
        self.comp = comp
        self.sim = sim
        self.source: ImuSource | None = None
        self.samples = 0
        if cfg.imu.backend == "mcu":  # fed from the MCU link; nothing to open
            self.source = open_imu(cfg.imu)

    def _open(self) -> ImuSource:
        if self.source is None:
            bus: Any = self.sim.imu_bus if self.sim is not None else None
            self.source = open_imu(self.cfg.imu, bus=bus, seed=self.cfg.sim.seed)
        return self.source

    def set_heading(self, theta_f: float = math.pi / 2) -> None:
        """The paper's button: θ_o such that θ_f = ``theta_f`` now."""
        if self.source is not None:
            self.source.heading.set_offset_for(theta_f)

    async def run(self) -> None:
        """The ``imu`` task: every sample to the EKF."""
        comp = self.comp
        source = await asyncio.to_thread(self._open)  # opening /dev/i2c-N may touch the disk
        source.start()
        pipeline = self.pipeline
        while True:
            raise_if_cancelling()
            try:
                sample = await source.get(SAMPLE_TIMEOUT_S)
            except SensorTimeoutError as err:
                if source.state == "calibrating":
                    comp.degraded("calibrating the gyro bias: keep the robot still")
                else:
                    comp.failed(str(err))
                    comp.fault("sample_timeouts")
                continue
            batch = [sample, *source.drain()]
            for i, s in enumerate(batch):
                pipeline.gyro(s)
                if i % BATCH_YIELD == BATCH_YIELD - 1:
                    await asyncio.sleep(0)  # a backlog after a stall must not hog the loop
            pipeline.gyro_seen(batch[-1].t_ns)
            self.samples += len(batch)
            comp.tick("samples", len(batch))
            state = source.state
            if state == "ok":
                comp.ok()
            else:
                comp.set(
                    STATES.get(state, "failed"), f"IMU {state}: {source.last_error or 'see stats'}"
                )

    def close(self) -> None:
        """Close the source (idempotent)."""
        if self.source is not None:
            self.source.close()
