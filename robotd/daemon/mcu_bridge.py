"""The microcontroller side of the daemon: odometry and relayed gyro in, wheel commands out.

:class:`McuBridge.run` (the supervised ``mcu`` task) owns a
:class:`firmware_iface.link.McuLink`, which connects, handshakes, heartbeats and reconnects
by itself; this task turns what arrives into measurements:

- ODOMETRY (cumulative ticks) -> wheel angular speeds over the MCU's own clock ->
  ``PoseEkf.update_wheels`` at the sample's host time;
- IMU_RAW (with ``[imu] backend = "mcu"``) -> the McuImuSource the imu task reads;
- BUTTONS -> a new heading-offset press is the paper's button;
- STATUS -> health (watchdog trips, faults, battery); IDENTITY with nonce 0 -> an MCU
  reset mid-run: the odometry baseline restarts, the motors were zeroed by the reset.

The link being down is not a task failure (the link retries on its own): health says
``mcu: failed``, the safety gate holds the motors, and the task keeps waiting.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from typing import TYPE_CHECKING, Final

import numpy as np

from firmware_iface import messages as m
from firmware_iface.errors import LinkDownError
from firmware_iface.link import McuLink
from robotd.config import Config
from robotd.daemon.health import Component

if TYPE_CHECKING:
    from collections.abc import Callable

    from robotd.daemon.imu import ImuTask
    from robotd.daemon.pipeline import Pipeline
    from robotd.daemon.simrobot import SimHardware
    from robotd.sensors.clock import Clock

log = logging.getLogger(__name__)

WATCH_HZ: Final = 20.0  # how often the link's state is judged (connect, loss, health)
BATCH_YIELD: Final = 5  # messages handled between yields to the loop (~1 ms of work)
IMU_RELAY_PERIOD_MS: Final = 5  # 200 Hz, const.IMU_RATE_HZ


class McuBridge:
    """Translates between the MCU link and the daemon's pipeline and health.

    ``imu``: the IMU task whose source IMU_RAW frames feed (``[imu] backend = "mcu"``);
    ``heading_button()``: called when the robot's heading button is pressed; ``sim``: the
    simulated robot whose pty stands in for ``[mcu] port``.
    """

    def __init__(
        self,
        cfg: Config,
        pipeline: Pipeline,
        clock: Clock,
        comp: Component,
        *,
        imu: ImuTask,
        heading_button: Callable[[], object],
        sim: SimHardware | None = None,
    ) -> None:
        self.cfg = cfg
        self.pipeline = pipeline
        self.clock = clock
        self.comp = comp
        self.imu = imu
        self.heading_button = heading_button
        self.sim = sim
        self.link: McuLink | None = None
        self.relay_imu = cfg.imu.backend == "mcu"
        self._odometry_gaps = 0  # the decoder's gap count already reported on health
        self._presses: int | None = None
        self.resets_seen = 0
        self.last_status: m.Status | None = None
        self.tx_while_down = 0

    @property
    def port(self) -> str:
        """The serial port: the simulated MCU's pty in ``robotd sim``, else ``[mcu] port``."""
        sim = self.sim
        return sim.mcu_port if sim is not None else self.cfg.mcu.port

    def _set_config(self) -> m.SetConfig:
        return m.SetConfig(
            watchdog_timeout_ms=self.cfg.mcu.watchdog_timeout_ms,
            imu_period_ms=IMU_RELAY_PERIOD_MS if self.relay_imu else 0,
        )

    async def run(self) -> None:
        """The ``mcu`` task: every MCU message, in order, as fast as they come."""
        gate = self.pipeline.gate
        async with McuLink(self.port, baud=self.cfg.mcu.baud, config=self._set_config()) as link:
            self.link = link
            watch = asyncio.get_running_loop().create_task(self._watch(link), name="mcu-watch")
            try:
                n = 0
                # recv() without a timeout: no wait_for and no Task per message (300/s);
                # the watcher judges the link when nothing arrives.
                async for msg in link:
                    now = self.clock.now_ns()
                    self.pipeline.mcu_seen(now)
                    self._handle(link, msg, now)
                    n += 1
                    if n % BATCH_YIELD == 0:
                        await asyncio.sleep(0)  # a backlog must not hog the loop
            finally:
                watch.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await watch
                self.link = None
                gate.mcu_lost(self.clock.now_ns())

    async def _watch(self, link: McuLink) -> None:
        """Judge the link WATCH_HZ times a second: connects, losses, health."""
        comp = self.comp
        gate = self.pipeline.gate
        was_up = False
        while True:
            if link.connected and not was_up:
                self._on_connect(link)
            elif was_up and not link.connected:
                gate.mcu_lost(self.clock.now_ns())
                log.warning("MCU link lost: %s", link.stats.last_error or "silent")
            was_up = link.connected
            self._judge(comp, link)
            await asyncio.sleep(1.0 / WATCH_HZ)

    def _on_connect(self, link: McuLink) -> None:
        ident = link.identity
        self.pipeline.odometry_reset()
        if ident is not None:
            if ident.ticks_per_rev != self.cfg.drive.ticks_per_rev:
                log.warning(
                    "MCU reports %d ticks/rev but [drive] ticks_per_rev = %d; using the MCU's",
                    ident.ticks_per_rev,
                    self.cfg.drive.ticks_per_rev,
                )
            log.info(
                "MCU connected",
                extra={"fields": {
                    "port": self.port, "fw": f"{ident.fw_major}.{ident.fw_minor}.{ident.fw_patch}",
                    "board": ident.board, "reset_cause": ident.reset_cause,
                }},
            )  # fmt: skip

    def _judge(self, comp: Component, link: McuLink) -> None:
        st = link.stats
        comp.faults.update(
            {"rx_errors": st.rx_errors, "lost_frames": st.lost_frames, "mcu_resets": st.mcu_resets,
             "reconnects": max(0, st.connects - 1), "tx_dropped": st.tx_dropped,
             "tx_while_down": self.tx_while_down}
        )  # fmt: skip
        if not math.isnan(st.rtt_ms_last):
            comp.latency_ms("rtt", st.rtt_ms_last)
        if not link.connected:
            comp.failed(
                f"MCU link {st.state.value} on {self.port}"
                + (f": {st.last_error}" if st.last_error else "")
            )
            return
        status = self.last_status
        if status is not None and status.faults:
            comp.degraded(f"MCU faults: {m.Fault(status.faults)!r}")
        elif status is not None and status.watchdog_tripped and self.pipeline.gate.started:
            comp.degraded(f"MCU watchdog tripped: no wheel command for {status.cmd_age_ms} ms")
        else:
            comp.ok()

    def _handle(self, link: McuLink, msg: m.Message, now_ns: int) -> None:
        comp = self.comp
        if isinstance(msg, m.Odometry):
            comp.tick("odometry")
            self._odometry(link, msg, now_ns)
        elif isinstance(msg, m.ImuRaw):
            source = self.imu.source
            if self.relay_imu and source is not None:
                # McuImuSource maps the MCU clock itself (it also handles MCU reboots).
                source.feed(msg.mcu_time_us, msg.gyro, msg.accel, msg.temp, rx_t_ns=now_ns)  # type: ignore[attr-defined]
        elif isinstance(msg, m.Buttons):
            # The count is cumulative since the MCU booted; the first report after we
            # connect is the baseline (presses before the daemon ran are not replayed).
            if self._presses is not None and msg.heading_presses != self._presses:
                log.info("heading-offset button pressed on the robot")
                self.heading_button()
            self._presses = msg.heading_presses
        elif isinstance(msg, m.Status):
            if (
                self.last_status is not None
                and msg.watchdog_trips > self.last_status.watchdog_trips
            ):
                comp.fault("watchdog_trips", msg.watchdog_trips - self.last_status.watchdog_trips)
            self.last_status = msg
        elif isinstance(msg, m.Identity) and msg.nonce == 0:
            self.resets_seen += 1
            self.pipeline.odometry_reset()
            self._presses = 0  # the press counter restarts with the MCU
            log.warning("MCU reset itself (reset cause %s)", msg.reset_cause)

    def _odometry(self, link: McuLink, msg: m.Odometry, now_ns: int) -> None:
        # A mean speed over the interval belongs to its middle (the pipeline stamps it
        # there); the MCU's clock maps to ours once the link has its offset.
        t_end = link.mcu_time_to_ns(msg.mcu_time_us) or now_ns
        tpr = link.identity.ticks_per_rev if link.identity else None
        self.pipeline.odometry_message(
            msg.mcu_time_us, msg.ticks, t_end_ns=t_end, received_ns=now_ns, ticks_per_rev=tpr
        )
        gaps = self.pipeline.odometry.gaps
        if gaps > self._odometry_gaps:
            self.comp.fault("odometry_gap", gaps - self._odometry_gaps)
            self._odometry_gaps = gaps

    # --- commands out -------------------------------------------------------------------

    def send_wheels_soon(self, wheels: np.ndarray) -> None:
        """Write a WHEEL_SPEEDS frame now if the link is up (sync; used to stop at once)."""
        link = self.link
        if link is None or not link.connected:
            self.tx_while_down += 1
            return
        try:
            link.send_nowait(m.WheelSpeeds(wheel_rad_s=tuple(float(w) for w in wheels)))  # type: ignore[arg-type]
        except LinkDownError:
            self.tx_while_down += 1

    async def send_wheels(self, wheels: np.ndarray) -> None:
        """The control loop's send: never waits for the UART (the link queues it)."""
        self.send_wheels_soon(wheels)

    async def send_stop(self) -> None:
        """One zero command (shutdown)."""
        self.send_wheels_soon(np.zeros(4))

    async def close(self) -> None:
        """Nothing to do: the link closes with the task (kept for symmetry)."""
