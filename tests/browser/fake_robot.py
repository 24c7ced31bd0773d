"""A faithful stand-in for a robotd daemon on the wire (robotd/net/messages.schema.json), for tests.

The wire is the real one: poses are built with ``robotd.net.schema.pose_message``, sent
through ``robotd.net.publisher.Publisher``, commands are validated by
``robotd.net.schema.parse_command`` and answered with its ``ok_reply`` / ``error_reply``,
and health follows messages.schema.json. Only the robot behind it is a model: ``start`` /
``stop`` gate motion, ``goto`` drives toward the goal (a first-order model at
``max_speed_m_s``), ``set_rate`` changes the pose publishing rate (the report's data
collection interval), ``set_heading_offset`` sets θ (default π/2, the paper's button).
Every request and its reply is kept in ``history``; ``refuse`` scripts an error reply per
command name (as the daemon's handler refuses with CommandError).

What it does NOT simulate: images, the EKF, the MCU, the cnn topic. Restarting it
(``close()`` then ``start()`` on the same ports) looks to a subscriber like a daemon
restart: the pose ``seq`` starts again at 0.
"""

from __future__ import annotations

import asyncio
import json
import math
import time
from dataclasses import dataclass, field
from typing import Any

import zmq
import zmq.asyncio

from robotd.angles import wrap_angle
from robotd.errors import CommandError
from robotd.field import Grid
from robotd.net.publisher import Publisher
from robotd.net.schema import (
    Command,
    CommandLimits,
    encode,
    error_reply,
    ok_reply,
    parse_command,
    pose_message,
)


@dataclass
class FakeRobot:
    """See the module docstring. Ports 0 pick free ones; ``pub_endpoint``/``cmd_endpoint`` say which."""

    name: str = "robot1"
    pub_port: int = 0
    cmd_port: int = 0
    rate_hz: float = 50.0  # pose publishing rate; set_rate changes it
    health_rate_hz: float = 2.0
    x: float = 3.375
    y: float = 4.5
    theta: float = math.pi / 2
    max_speed_m_s: float = 1.0
    max_turn_rad_s: float = 2.0
    refuse: dict[str, str] = field(default_factory=dict)
    history: list[tuple[bytes, dict[str, Any]]] = field(default_factory=list)
    enabled: bool = False
    goal: tuple[float, float, float | None] | None = None
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    seq: int = 0

    def __post_init__(self) -> None:
        self._ctx: zmq.asyncio.Context | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self._grid = Grid()
        self._limits = CommandLimits()
        self._var_xy = 0.01
        self._health_seq = 0
        self._t0 = time.monotonic()
        self.stop_reason: str | None = "not started"
        self.moving = (0.0, 0.0, 0.0)  # the velocity right now (vx, vy m/s, omega rad/s)

    @property
    def running(self) -> bool:
        return self.enabled

    @property
    def pub_endpoint(self) -> str:
        return f"tcp://127.0.0.1:{self.pub_port}"

    @property
    def cmd_endpoint(self) -> str:
        return f"tcp://127.0.0.1:{self.cmd_port}"

    def commands(self, name: str | None = None) -> list[dict[str, Any]]:
        """The requests that parsed as JSON objects (optionally only those called ``name``)."""
        out = []
        for raw, _ in self.history:
            try:
                obj = json.loads(raw)
            except ValueError:
                continue
            if isinstance(obj, dict) and name in (None, obj.get("cmd")):
                out.append(obj)
        return out

    # --- lifecycle ---------------------------------------------------------------------
    async def start(self) -> FakeRobot:
        self._ctx = zmq.asyncio.Context()
        self._pub = Publisher(f"tcp://127.0.0.1:{self.pub_port}", context=self._ctx)
        self.pub_port = int(self._pub.endpoint.rsplit(":", 1)[1])
        self._rep = self._ctx.socket(zmq.REP)
        self._rep.setsockopt(zmq.LINGER, 0)
        if self.cmd_port:
            self._rep.bind(self.cmd_endpoint)
        else:
            self.cmd_port = self._rep.bind_to_random_port("tcp://127.0.0.1")
        self.seq = 0
        self._health_seq = 0
        self._t0 = time.monotonic()
        self._tasks = [
            asyncio.create_task(self._pose_loop(), name="fake-robot-pose"),
            asyncio.create_task(self._health_loop(), name="fake-robot-health"),
            asyncio.create_task(self._command_loop(), name="fake-robot-commands"),
        ]
        return self

    async def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks = []
        if self._ctx is not None:
            self._pub.close()
            self._ctx.destroy(linger=0)
            self._ctx = None

    async def __aenter__(self) -> FakeRobot:
        return await self.start()

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    # --- the model ---------------------------------------------------------------------
    def step(self, dt_s: float) -> None:
        """Advance the robot ``dt_s`` seconds: toward the goal, or at the commanded velocity."""
        if not self.enabled:
            self.moving = (0.0, 0.0, 0.0)
            self._var_xy = min(self._var_xy + 0.002 * dt_s, 0.5)  # odometry only: grows
            return
        vx = vy = om = 0.0
        if self.goal is not None:
            gx, gy, gth = self.goal
            dx, dy = gx - self.x, gy - self.y
            dist = math.hypot(dx, dy)
            v = min(self.max_speed_m_s, dist / max(dt_s, 1e-6))
            if dist > 1e-6:
                vx, vy = dx / dist * v, dy / dist * v
            dth = 0.0 if gth is None else wrap_angle(gth - self.theta)
            lim = self.max_turn_rad_s * dt_s
            om = max(-lim, min(lim, dth)) / max(dt_s, 1e-6)
            if dist < 1e-3 and abs(dth) < 1e-3:
                self.goal = None
        else:
            vx, vy, om = self.velocity
        self.x += vx * dt_s
        self.y += vy * dt_s
        self.theta = wrap_angle(self.theta + om * dt_s)
        self.moving = (vx, vy, om)
        self._var_xy = 0.004  # vision fixes keep the uncertainty down

    def pose(self) -> dict[str, Any]:
        try:
            cell: int | None = self._grid.cell_of(self.x, self.y) if self.enabled else None
        except ValueError:
            cell = None
        vx, vy, om = self.moving
        v = self._var_xy
        return pose_message(
            robot=self.name,
            seq=self.seq,
            t=time.time(),
            x=self.x,
            y=self.y,
            theta=self.theta,
            vx=vx,
            vy=vy,
            omega=om,
            cov=[v, 0.3 * v, 0.0, 0.3 * v, 1.6 * v, 0.0, 0.0, 0.0, 0.0025],
            source="cnn" if self.enabled else "odometry",
            cell=cell,
            cell_p=0.82 if cell is not None else None,
        )

    def health(self) -> dict[str, Any]:
        def comp(state: str, rates: dict[str, float], reason: str | None = None) -> dict[str, Any]:
            return {
                "state": state,
                "reason": reason,
                "restarts": 0,
                "rates_hz": rates,
                "latency_ms": {"step": {"p50": 1.2, "p99": 3.4, "n": 100}},
                "faults": {},
            }

        self._health_seq += 1
        mode = "goto" if self.goal is not None else ("velocity" if any(self.velocity) else "idle")
        return {
            "v": 1,
            "robot": self.name,
            "seq": self._health_seq - 1,
            "t": time.time(),
            "uptime_s": time.monotonic() - self._t0,
            "state": "ok" if self.enabled else "degraded",
            "status": "running" if self.enabled else "waiting for start",
            "motion": {"enabled": self.enabled, "mode": mode, "stop_reason": self.stop_reason,
                       "pose_rate_hz": self.rate_hz},
            "components": {
                "camera": comp("ok", {"frames": 30.0}),
                "imu": comp("ok", {"samples": 200.0}),
                "mcu": comp("ok", {"status": 100.0}),
                "cnn": comp("ok" if self.enabled else "degraded", {"results": 15.0},
                            None if self.enabled else "waiting for start"),
            },
        }  # fmt: skip

    async def publish_raw(self, topic: bytes, payload: bytes) -> None:
        """Send any message, e.g. a malformed one, on the PUB (Publisher only sends good JSON)."""
        await self._pub._sock.send_multipart([topic, payload])

    async def _pose_loop(self) -> None:
        last = time.monotonic()
        while True:
            await asyncio.sleep(1.0 / self.rate_hz)
            now = time.monotonic()
            self.step(now - last)
            last = now
            self._pub.publish(b"pose", self.pose())
            self.seq += 1

    async def _health_loop(self) -> None:
        while True:
            self._pub.publish(b"health", self.health())
            await asyncio.sleep(1.0 / self.health_rate_hz)

    # --- commands ----------------------------------------------------------------------
    async def _command_loop(self) -> None:
        while True:
            raw = await self._rep.recv()
            reply = self.answer(raw)
            self.history.append((raw, reply))
            await self._rep.send(encode(reply))

    def answer(self, raw: bytes) -> dict[str, Any]:
        """The reply to one request (and its effect), the way the daemon answers."""
        try:
            command = parse_command(raw, self._limits)
            if command.name in self.refuse:
                raise CommandError(self.refuse[command.name])
            return ok_reply(**self._do(command))
        except CommandError as err:
            return error_reply(str(err))

    def _do(self, c: Command) -> dict[str, Any]:
        a = c.args
        if c.name == "status":
            return {"pose": self.pose(), "health": self.health()}
        if c.name == "start":
            self.enabled, self.stop_reason = True, None
        elif c.name == "stop":
            self.enabled, self.goal, self.velocity = False, None, (0.0, 0.0, 0.0)
            self.stop_reason = "stop command"
        elif c.name == "goto":
            self.goal = (a["x"], a["y"], a.get("theta"))
        elif c.name == "velocity":
            self.goal, self.velocity = None, (a["vx"], a["vy"], a["omega"])
        elif c.name == "set_rate":
            self.rate_hz = a["hz"]
            return {"hz": a["hz"]}
        elif c.name == "set_heading_offset":
            self.theta = a.get("theta", math.pi / 2)
            return {"theta": self.theta}
        elif c.name == "set_pose":
            self.x, self.y, self.theta = a["x"], a["y"], a["theta"]
        return {}


# --- as a process: `python -m tests.browser.fake_robot` ------------------------------------


def _state(robot: FakeRobot) -> dict[str, Any]:
    return {
        "enabled": robot.enabled,
        "rate_hz": robot.rate_hz,
        "x": robot.x,
        "y": robot.y,
        "theta": robot.theta,
        "goal": robot.goal,
    }


async def _serve(args: Any) -> None:
    import signal

    robot = FakeRobot(
        name=args.name,
        pub_port=args.pub_port,
        cmd_port=args.cmd_port,
        rate_hz=args.rate_hz,
        x=args.x,
        y=args.y,
        theta=args.theta,
        refuse=dict(r.split("=", 1) for r in args.refuse),
    )
    answer = robot.answer

    def answer_and_tell(raw: bytes) -> dict[str, Any]:
        # One JSON line per request on stdout: the test reads the history from there.
        reply = answer(raw)
        line = {"request": raw.decode(errors="replace"), "reply": reply, "state": _state(robot)}
        print(json.dumps(line), flush=True)
        return reply

    robot.answer = answer_and_tell  # type: ignore[method-assign]
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    async with robot:
        print(f"ready pub={robot.pub_endpoint} cmd={robot.cmd_endpoint}", flush=True)
        await stop.wait()


def main() -> None:
    import argparse

    p = argparse.ArgumentParser(description="a fake robotd on the wire, for tests")
    p.add_argument("--name", default="robot1")
    p.add_argument("--pub-port", type=int, default=0)
    p.add_argument("--cmd-port", type=int, default=0)
    p.add_argument("--rate-hz", type=float, default=50.0)
    p.add_argument("--x", type=float, default=3.375)
    p.add_argument("--y", type=float, default=4.5)
    p.add_argument("--theta", type=float, default=math.pi / 2)
    p.add_argument("--refuse", action="append", default=[], metavar="CMD=ERROR")
    asyncio.run(_serve(p.parse_args()))


if __name__ == "__main__":
    main()
