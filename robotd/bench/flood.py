"""Benchmark stage ``daemon.command_flood``: the control loop while a peer floods the commands.

The requirement: one peer pipelining requests can neither starve another peer's ``stop``
nor hold the event loop; the 100 Hz control loop's jitter p99 stays <= 2 ms during a
flood. One call of the stage is one run of the real :class:`robotd.daemon.Daemon`
against the simulated robot (as ``daemon.realtime``, :mod:`robotd.bench.daemon`, but
the simulator at nice 10: :data:`SIM_SCHED`), in a fresh interpreter, with flood-off and
flood-on windows in the same run:

- the windows follow :data:`PATTERN` (off, on, on, off twice: an ABBA order, so a load
  that drifts linearly over the run weighs on both conditions alike), SEGMENT_S each,
  SETTLE_S left out after every switch (the flooder's backlog drains, its start-up
  burst passes). One daemon for both conditions: the same process, heap, warm-up, CPU
  placement and minute of the shared machine, which separate processes (one per
  condition, tens of seconds apart) would not give; the windows' samples are pooled
  per condition;
- the flooder (:func:`run_flooder`) is a separate process, as a real flood comes over
  the network from another machine and spends none of the daemon interpreter's CPU. It
  runs under SCHED_IDLE (as ``sim.process_sched=idle`` runs the simulator in
  ``daemon.realtime``; nice 19 where that is refused), so it takes only CPU the daemon
  leaves. It is one DEALER that keeps
  WINDOW requests in flight as fast as replies come back, cycling through :data:`MIX`:
  six kinds of malformed command (2000-deep nesting, invalid UTF-8, truncated JSON,
  NaN, an unknown key, a wrong type) and two valid ``status`` (the expensive valid one);
- every PROBE_EVERY_S, in both conditions, a second peer (a fresh REQ socket in its own
  ZeroMQ context) sends ``stop``: ``stop_probe_ms`` is send -> reply on the connected
  socket, ``stop_probe_total_ms`` includes the connection; ``stop_probe_ahead`` is how
  many requests the server handled between the send and taking the ``stop`` (libzmq's
  ROUTER fair-queues between peers: at most about one of the flooder's, plus any it had
  dequeued already), ``stop_probe_handled`` those until the reply reached the prober.

Reported in the extras (``*_flood`` is the flood condition): control jitter p50/p99 and
ticks skipped, pose rates, the daemon's CPU, the event-loop thread's CPU and its time
runnable but waiting for a CPU (``loop_thread_waiting_for_cpu_pct``, from schedstat),
frames rendered and CNN results (the simulator runs at nice 10, :data:`SIM_SCHED`; where
the machine has no CPU to spare it still renders fewer frames in the flood windows, and
the daemon then has less vision work there: compare ``frames_rendered_hz``), the
requests sent, answered
and handled per second, the flooder's mean in-flight count (near WINDOW: the server is
the bottleneck; far below: the flooder was starved of CPU), the command server's
counters, the commands task's restarts, the server's own cost per request kind
(``request_cost_us``, timed on the running daemon after the windows), and ``targets``.

Run it with ``robotd bench --area daemon --only command_flood`` or ``python -m
robotd.bench.flood [--json] [--mix all|malformed|status] [--rt [PRIORITY]] [--set
KEY=VALUE ...]`` (``--mix``: only one half of :data:`MIX`; ``--rt``: the daemon under
SCHED_FIFO, as ``robotd.bench.daemon --rt``); ``python -m robotd.bench.flood flooder
ENDPOINT`` is the flooder process (commands ``on``, ``off``, ``quit`` on stdin, one JSON
line per ``off`` on stdout).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import queue
import sys
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Final, TextIO

import zmq
import zmq.asyncio

from robotd.bench.core import Stage
from robotd.daemon.health import LatencyStats

if TYPE_CHECKING:
    from robotd.config import Config
    from robotd.daemon.service import Daemon

WARMUP_S: Final = 4.0
SEGMENT_S: Final = 3.0
SETTLE_S: Final = 0.5
PATTERN: Final = ("off", "on", "on", "off", "off", "on", "on", "off")
WINDOW: Final = 200  # requests the flooder keeps in flight
PROBE_EVERY_S: Final = 0.4
PROBE_TIMEOUT_S: Final = 2.0
PROBE_COMMAND: Final = b'{"cmd": "stop"}'
DRAIN_TIMEOUT_S: Final = 5.0  # the flooder waits this long for its last replies after "off"
FLOODER_START_S: Final = 60.0
COST_REPEATS: Final = 200  # server cost per request kind: calls timed (median)
# The simulator (the camera's frames) at nice 10, not SCHED_IDLE as in daemon.realtime: a
# flood keeps the event loop ~80-95 % busy, and with the machine's other core taken (a
# shared host) a SCHED_IDLE simulator rendered 0.4-7 frames/s in the flood windows against
# 19-30 without, so the daemon had almost no vision work while flooded and the two
# conditions were not alike. On the robot the camera is hardware and delivers 30 fps.
SIM_SCHED: Final = "nice"
MALFORMED: Final[tuple[tuple[str, bytes], ...]] = (
    ("deep_nesting", b"[" * 2000 + b"]" * 2000),
    ("invalid_utf8", b'{"cmd": "status", "x": "\xff\xfe"}'),
    ("truncated", b'{"cmd": "goto", "x": 1.0, "y'),
    ("nan", b'{"cmd": "goto", "x": NaN, "y": 1}'),
    ("unknown_key", b'{"cmd": "status", "zz_unknown": 1}'),
    ("wrong_type", b'{"cmd": "velocity", "vx": "fast", "vy": 0, "omega": 0}'),
)
STATUS: Final = ("status", b'{"cmd": "status"}')
MIX: Final = (*MALFORMED, STATUS, STATUS)  # 2 of 8 valid
# --mix: the default, and the two halves of it alone (what the flood's cost comes from)
MIXES: Final = {"all": MIX, "malformed": MALFORMED, "status": (STATUS,)}
# encode() writes {"v":1,"ok":...} compactly, in that order (robotd.net.schema.ok_reply)
OK_PREFIX: Final = b'{"v":1,"ok":true'
FLOOD_TARGETS: Final = {
    "control_jitter_p99_ms_flood": ("<=", 2.0),
    "control_jitter_p99_ms": ("<=", 2.0),
    "commands_restarts": ("==", 0),
    "commands_internal_errors": ("==", 0),
}


# --- the flooder process ------------------------------------------------------------------


def lower_priority(sched: str) -> str:
    """Run the calling process (and the threads it starts after this) at ``sched``:
    ``idle`` (SCHED_IDLE; nice 19 where refused), ``nice`` (nice 19) or ``normal``.
    Returns the policy in force, for the report."""
    if sched == "idle":
        try:
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
            return "SCHED_IDLE"
        except (AttributeError, OSError) as err:
            os.nice(19 - os.nice(0))
            return f"nice 19 (SCHED_IDLE refused: {err})"
    if sched == "nice":
        os.nice(19 - os.nice(0))
        return "nice 19"
    with contextlib.suppress(AttributeError, OSError):  # started by a SCHED_FIFO daemon
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return "normal"


@dataclass
class _FloodCounts:
    sent: int = 0
    answered: int = 0
    ok: int = 0
    status_sent: int = 0
    polls: int = 0
    inflight_sum: int = 0
    t0: float = field(default_factory=time.monotonic)
    cpu0: float = field(default_factory=time.process_time)

    def report(self, lost: int) -> dict[str, Any]:
        return {
            "sent": self.sent,
            "answered": self.answered,
            "ok": self.ok,
            "status_sent": self.status_sent,
            "lost": lost,
            "wall_s": time.monotonic() - self.t0,
            "cpu_s": time.process_time() - self.cpu0,
            "mean_inflight": self.inflight_sum / self.polls if self.polls else 0.0,
        }


def run_flooder(
    endpoint: str,
    *,
    window: int = WINDOW,
    sched: str = "idle",
    mix: str = "all",
    commands: Iterable[str],
    out: TextIO,
) -> None:
    """Flood ``endpoint`` between ``on`` and ``off`` lines of ``commands`` until ``quit``.

    Writes one JSON line to ``out`` when connected (``ready``, the policy) and one per
    ``off`` once the requests in flight are answered (or DRAIN_TIMEOUT_S passed):
    requests sent, replies received, ``ok`` replies, ``status`` sent, replies never
    received (``lost``), the burst's wall and CPU seconds, the mean in-flight count.
    ``mix``: a key of :data:`MIXES`, the requests sent in turn.
    """
    payloads = MIXES[mix]
    policy = lower_priority(sched)  # before the context: its I/O thread inherits it
    ctx = zmq.Context()
    sock = ctx.socket(zmq.DEALER)
    sock.setsockopt(zmq.LINGER, 0)
    sock.connect(endpoint)
    inbox: queue.SimpleQueue[str] = queue.SimpleQueue()

    def read() -> None:
        for line in commands:
            inbox.put(line.strip())
        inbox.put("quit")

    threading.Thread(target=read, name="flood-control", daemon=True).start()

    def emit(doc: dict[str, Any]) -> None:
        out.write(json.dumps(doc) + "\n")
        out.flush()

    def receive(counts: _FloodCounts) -> int:
        got = 0
        while True:
            try:
                frames = sock.recv_multipart(zmq.NOBLOCK)
            except zmq.Again:
                return got
            got += 1
            counts.answered += 1
            if frames[-1].startswith(OK_PREFIX):
                counts.ok += 1

    emit({"ready": True, "sched": policy, "window": window, "mix": mix, "pid": os.getpid()})
    flooding, inflight, i = False, 0, 0
    counts = _FloodCounts()
    try:
        while True:
            if flooding:
                try:
                    cmd: str | None = inbox.get_nowait()
                except queue.Empty:
                    cmd = None
            else:
                cmd = inbox.get()
            if cmd == "quit":
                return
            if cmd == "on" and not flooding:
                receive(_FloodCounts())  # late replies to a burst that timed out its drain
                flooding, counts = True, _FloodCounts()
            elif cmd == "off" and flooding:
                flooding = False
                deadline = time.monotonic() + DRAIN_TIMEOUT_S
                while inflight and time.monotonic() < deadline:
                    if sock.poll(50, zmq.POLLIN):
                        inflight -= receive(counts)
                emit(counts.report(lost=inflight))
                inflight = 0  # replies that come later are dropped when the next burst starts
            if not flooding:
                continue
            while inflight < window:
                kind, payload = payloads[i % len(payloads)]
                try:
                    sock.send_multipart([b"", payload], zmq.NOBLOCK)
                except zmq.Again:
                    break
                i += 1
                inflight += 1
                counts.sent += 1
                counts.status_sent += kind == "status"
            counts.polls += 1
            counts.inflight_sum += inflight
            if sock.poll(10, zmq.POLLIN):
                inflight = max(0, inflight - receive(counts))
    finally:
        sock.close(linger=0)
        ctx.term()


def _flooder_main(argv: list[str]) -> int:
    """``flooder ENDPOINT [--window N] [--sched idle|nice|normal] [--mix all|...]``."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m robotd.bench.flood flooder")
    parser.add_argument("endpoint")
    parser.add_argument("--window", type=int, default=WINDOW)
    parser.add_argument("--sched", choices=("idle", "nice", "normal"), default="idle")
    parser.add_argument("--mix", choices=tuple(MIXES), default="all")
    args = parser.parse_args(argv)
    run_flooder(args.endpoint, window=args.window, sched=args.sched, mix=args.mix,
                commands=sys.stdin, out=sys.stdout)  # fmt: skip
    return 0


class FlooderProcess:
    """The parent's handle on a :func:`run_flooder` process (asyncio)."""

    def __init__(self, proc: asyncio.subprocess.Process, ready: dict[str, Any]) -> None:
        self._proc = proc
        self.ready = ready  # the flooder's first line: its scheduling policy, window, pid

    @classmethod
    async def start(
        cls, endpoint: str, *, window: int = WINDOW, sched: str = "idle", mix: str = "all"
    ) -> FlooderProcess:
        """Start the flooder connected to ``endpoint``; returns once it says it is ready."""
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "robotd.bench.flood", "flooder", endpoint,
            "--window", str(window), "--sched", sched, "--mix", mix,
            stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
        )  # fmt: skip
        try:
            ready = await cls._line(proc, FLOODER_START_S)
        except BaseException:
            with contextlib.suppress(ProcessLookupError):
                proc.kill()
            await proc.wait()
            raise
        return cls(proc, ready)

    @staticmethod
    async def _line(proc: asyncio.subprocess.Process, timeout_s: float) -> dict[str, Any]:
        assert proc.stdout is not None
        async with asyncio.timeout(timeout_s):
            line = await proc.stdout.readline()
        if not line:
            raise RuntimeError(f"flooder process exited (code {await proc.wait()})")
        doc: dict[str, Any] = json.loads(line)
        return doc

    async def _say(self, word: str) -> None:
        assert self._proc.stdin is not None
        self._proc.stdin.write(word.encode() + b"\n")
        await self._proc.stdin.drain()

    async def on(self) -> None:
        """Start flooding."""
        await self._say("on")

    async def off(self) -> dict[str, Any]:
        """Stop flooding; the burst's counts once its requests are answered."""
        await self._say("off")
        return await self._line(self._proc, DRAIN_TIMEOUT_S + 10.0)

    async def close(self) -> None:
        """Tell the flooder to quit; kill it if it does not within a few seconds."""
        with contextlib.suppress(ConnectionError, RuntimeError):
            await self._say("quit")
        try:
            async with asyncio.timeout(5.0):
                await self._proc.wait()
        except TimeoutError:
            with contextlib.suppress(ProcessLookupError):
                self._proc.kill()
            await self._proc.wait()


# --- the second peer ----------------------------------------------------------------------


@dataclass(frozen=True)
class Probe:
    """One request from a fresh REQ socket: ms from send to reply, from connect to reply,
    requests the server handled between the send and the reply (the probe included), ok,
    and ``ahead``: requests the server handled between the send and taking the probe's
    own (None where that was not watched)."""

    reply_ms: float
    total_ms: float
    handled: int
    ok: bool
    ahead: int | None = None


class StopWatch:
    """Wraps a daemon's ``stop`` handler to note the server's request count when a
    ``stop`` reaches it (the flooder sends none: every ``stop`` is a probe's)."""

    def __init__(self, daemon: Daemon) -> None:
        self.taken_at: int | None = None
        handler = daemon.commands
        real = handler._cmd_stop

        def stop() -> dict[str, Any]:
            self.taken_at = _handled(daemon)
            return real()

        setattr(handler, "_cmd_stop", stop)  # noqa: B010 (an instance attribute over the method)


async def probe(
    endpoint: str,
    ctx: zmq.asyncio.Context,
    handled: Callable[[], int],
    command: bytes = PROBE_COMMAND,
    watch: StopWatch | None = None,
) -> Probe:
    """Send ``command`` from a fresh REQ socket; ``handled()``: the server's request count.

    The socket has ZMQ_IMMEDIATE set, so its send succeeds only once the connection is
    up: the send -> reply time is then the server's share, the connection excluded.
    ``watch``: the daemon's :class:`StopWatch`, for :attr:`Probe.ahead`.
    Raises TimeoutError after PROBE_TIMEOUT_S.
    """
    if watch is not None:
        watch.taken_at = None
    sock = ctx.socket(zmq.REQ)
    sock.setsockopt(zmq.LINGER, 0)
    sock.setsockopt(zmq.IMMEDIATE, 1)
    try:
        t_connect = time.perf_counter()
        sock.connect(endpoint)
        async with asyncio.timeout(PROBE_TIMEOUT_S):
            while True:
                t_send, n0 = time.perf_counter(), handled()
                try:
                    await sock.send(command, flags=zmq.DONTWAIT)
                    break
                except zmq.Again:
                    await asyncio.sleep(0.002)
            raw = await sock.recv()
        t1, n1 = time.perf_counter(), handled()
    finally:
        sock.close(linger=0)
    taken = None if watch is None else watch.taken_at
    return Probe((t1 - t_send) * 1e3, (t1 - t_connect) * 1e3, n1 - n0,
                 raw.startswith(OK_PREFIX), None if taken is None else taken - n0)  # fmt: skip


# --- the run ------------------------------------------------------------------------------


class JitterTee(LatencyStats):
    """The control loop's jitter window as health shows it (its 512 samples, so that a
    ``status`` costs what it costs in service), and every sample into :attr:`into` too."""

    def __init__(self, into: LatencyStats) -> None:
        super().__init__()
        self.into = into

    def add_ms(self, ms: float) -> None:
        """Record one lateness in ms."""
        super().add_ms(ms)
        self.into.add_ms(ms)


@dataclass
class _Condition:
    """What one condition's windows add up to."""

    jitter: LatencyStats  # one that keeps every sample (KEEP_ALL)
    seconds: float = 0.0
    poses: int = 0
    periodic_poses: int = 0
    skipped: int = 0
    frames: int = 0
    cnn: int = 0
    cpu_s: float = 0.0
    loop_cpu_s: float = 0.0
    loop_wait_s: float = 0.0
    handled: int = 0
    probes: list[Probe] = field(default_factory=list)
    probe_timeouts: int = 0


def _handled(daemon: Daemon) -> int:
    cmd = daemon.cmd
    assert cmd is not None
    return cmd.served + cmd.refused + cmd.bad_envelopes


def _loop_thread_sched() -> tuple[float, float]:
    """(seconds on a CPU, seconds runnable but waiting for one) of the calling thread, the
    event loop's (/proc/thread-self/schedstat); zeros where that is not available."""
    try:
        with open("/proc/thread-self/schedstat", encoding="ascii") as fh:
            on_cpu, waiting = fh.read().split()[:2]
    except (OSError, ValueError):
        return 0.0, 0.0
    return int(on_cpu) / 1e9, int(waiting) / 1e9


def _snapshot(daemon: Daemon, sim: Any, threads: list[threading.Thread]) -> dict[str, float]:
    from robotd.bench.daemon import _thread_cpu_s

    loop_cpu_s, loop_wait_s = _loop_thread_sched()
    return {
        "loop_cpu_s": loop_cpu_s,
        "loop_wait_s": loop_wait_s,
        "t": time.monotonic(),
        "poses": daemon.pose_seq,
        "periodic_poses": daemon.pose_loop.ticks,
        "skipped": daemon.motion.loop.skipped,
        "frames": sim.frames_rendered,
        "cnn": daemon.pipeline.counts.cnn_results,
        "cpu_s": sum(_thread_cpu_s(t) for t in threads),
        "handled": _handled(daemon),
    }


async def _segment(
    daemon: Daemon,
    sim: Any,
    cond: _Condition,
    seconds: float,
    probe_ctx: zmq.asyncio.Context,
    watch: StopWatch | None = None,
) -> None:
    from robotd.bench.daemon import _daemon_threads

    assert daemon.cmd is not None
    threads = _daemon_threads()
    s0 = _snapshot(daemon, sim, threads)
    end = s0["t"] + seconds
    while (left := end - time.monotonic()) > 0:
        await asyncio.sleep(min(PROBE_EVERY_S, left))
        if end - time.monotonic() < PROBE_TIMEOUT_S / 4:
            continue  # no probe that would run on past the window
        try:
            cond.probes.append(
                await probe(daemon.cmd.endpoint, probe_ctx, lambda: _handled(daemon), watch=watch)
            )
        except TimeoutError:
            cond.probe_timeouts += 1
    s1 = _snapshot(daemon, sim, threads)
    cond.seconds += s1["t"] - s0["t"]
    for key in ("poses", "periodic_poses", "skipped", "frames", "cnn", "handled"):
        setattr(cond, key, getattr(cond, key) + int(s1[key] - s0[key]))
    for key in ("cpu_s", "loop_cpu_s", "loop_wait_s"):
        setattr(cond, key, getattr(cond, key) + s1[key] - s0[key])


def _pct(values: list[float], q: float) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def _condition_metrics(cond: _Condition, suffix: str) -> dict[str, Any]:
    jitter = cond.jitter.summary()
    s = cond.seconds or float("nan")
    replies = [p.reply_ms for p in cond.probes]
    totals = [p.total_ms for p in cond.probes]
    aheads = [p.ahead for p in cond.probes if p.ahead is not None]
    return {
        f"control_jitter_p99_ms{suffix}": jitter["p99"],
        f"control_jitter_p50_ms{suffix}": jitter["p50"],
        f"control_ticks{suffix}": jitter["n"],
        f"control_ticks_skipped{suffix}": cond.skipped,
        f"pose_rate_hz{suffix}": cond.poses / s,
        f"periodic_pose_rate_hz{suffix}": cond.periodic_poses / s,
        f"daemon_cpu_with_inference_pct{suffix}": 100.0 * cond.cpu_s / s,
        f"loop_thread_cpu_pct{suffix}": 100.0 * cond.loop_cpu_s / s,
        f"loop_thread_waiting_for_cpu_pct{suffix}": 100.0 * cond.loop_wait_s / s,
        f"frames_rendered_hz{suffix}": cond.frames / s,
        f"cnn_results_hz{suffix}": cond.cnn / s,
        f"requests_handled_per_s{suffix}": cond.handled / s,
        f"measured_s{suffix}": cond.seconds,
        f"stop_probes{suffix}": len(cond.probes),
        f"stop_probe_timeouts{suffix}": cond.probe_timeouts,
        f"stop_probes_not_ok{suffix}": sum(not p.ok for p in cond.probes),
        f"stop_probe_ms_p50{suffix}": _pct(replies, 0.5),
        f"stop_probe_ms_max{suffix}": max(replies, default=None),
        f"stop_probe_total_ms_p50{suffix}": _pct(totals, 0.5),
        f"stop_probe_total_ms_max{suffix}": max(totals, default=None),
        f"stop_probe_handled_p50{suffix}": _pct([float(p.handled) for p in cond.probes], 0.5),
        f"stop_probe_handled_max{suffix}": max((p.handled for p in cond.probes), default=None),
        f"stop_probe_ahead_p50{suffix}": _pct([float(a) for a in aheads], 0.5),
        f"stop_probe_ahead_max{suffix}": max(aheads, default=None),
    }


async def request_costs(daemon: Daemon, repeats: int = COST_REPEATS) -> dict[str, float]:
    """The command server's own cost per request kind of :data:`MIX` (µs, median of
    ``repeats``): decode, validate, handle, encode the reply, as ``serve`` does, without
    ZeroMQ. Holds the event loop for the whole measurement (run it after the windows)."""
    import statistics

    cmd = daemon.cmd
    assert cmd is not None
    out: dict[str, float] = {}
    for kind, payload in dict(MIX).items():
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            await cmd.handle_request([payload])
            times.append((time.perf_counter() - t0) * 1e6)
        out[kind] = statistics.median(times)
        await asyncio.sleep(0)
    return out


def _targets(out: dict[str, Any]) -> dict[str, Any]:
    judged: dict[str, Any] = {}
    for key, (op, target) in FLOOD_TARGETS.items():
        value = out.get(key)
        met = None
        if value is not None:
            met = value <= target if op == "<=" else value == target
        judged[key] = {"value": value, "target": f"{op} {target:g}", "met": met}
    return judged


async def _flood_run(
    cfg: Config,
    *,
    warmup_s: float = WARMUP_S,
    segment_s: float = SEGMENT_S,
    settle_s: float = SETTLE_S,
    pattern: tuple[str, ...] = PATTERN,
    window: int = WINDOW,
    flooder_sched: str = "idle",
    mix: str = "all",
    rt_priority: int | None = None,
    cost_repeats: int = COST_REPEATS,
) -> dict[str, Any]:
    """The run of the module docstring; its metrics. ``flooder_sched``, ``mix``: the
    flooder's (:func:`run_flooder`); ``rt_priority``: the daemon under SCHED_FIFO."""
    from robotd.bench.daemon import KEEP_ALL, _set_fifo
    from robotd.daemon.service import Daemon
    from robotd.daemon.simproc import SimRobotProcess

    sim = SimRobotProcess(cfg)
    await sim.start()  # before SCHED_FIFO: the simulator is "the hardware"
    policy = "normal" if rt_priority is None else _set_fifo(rt_priority)
    daemon = await asyncio.to_thread(Daemon, cfg, sim=sim)
    task = asyncio.create_task(daemon.run(signals=False))
    probe_ctx = zmq.asyncio.Context()
    flooder: FlooderProcess | None = None
    out: dict[str, Any] = {}
    try:
        async with asyncio.timeout(30.0):
            await daemon.ready.wait()
        assert daemon.cmd is not None
        flooder = await FlooderProcess.start(daemon.cmd.endpoint, window=window,
                                             sched=flooder_sched, mix=mix)  # fmt: skip
        await asyncio.sleep(warmup_s)
        conds = {
            "off": _Condition(LatencyStats(KEEP_ALL)),
            "on": _Condition(LatencyStats(KEEP_ALL)),
        }
        discard = LatencyStats(KEEP_ALL)  # the settle time after each switch
        tee = JitterTee(discard)
        watch = StopWatch(daemon)
        daemon.motion.loop.jitter = tee
        daemon.health.component("control").latencies["jitter"] = tee
        bursts: list[dict[str, Any]] = []
        state = "off"
        for want in pattern:
            if want != state:
                tee.into = discard
                if want == "on":
                    await flooder.on()
                else:
                    bursts.append(await flooder.off())
                state = want
                await asyncio.sleep(settle_s)
            tee.into = conds[want].jitter
            await _segment(daemon, sim, conds[want], segment_s, probe_ctx, watch)
        tee.into = discard
        if state == "on":
            bursts.append(await flooder.off())
        out.update(_condition_metrics(conds["off"], ""))
        out.update(_condition_metrics(conds["on"], "_flood"))
        on_s = sum(b["wall_s"] for b in bursts) or float("nan")
        sent, answered = sum(b["sent"] for b in bursts), sum(b["answered"] for b in bursts)
        out.update({
            "flood_requests_sent": sent,
            "flood_requests_answered": answered,
            "flood_requests_lost": sum(b["lost"] for b in bursts),
            "flood_ok_replies": sum(b["ok"] for b in bursts),
            "flood_status_sent": sum(b["status_sent"] for b in bursts),
            "flood_sent_per_s": sent / on_s,
            "flood_answered_per_s": answered / on_s,
            "flood_mean_inflight": sum(b["mean_inflight"] for b in bursts) / max(len(bursts), 1),
            "flooder_cpu_pct": 100.0 * sum(b["cpu_s"] for b in bursts) / on_s,
            "flooder_sched": flooder.ready["sched"],
            "flood_window": window,
            "flood_mix": [kind for kind, _ in MIXES[mix]],
            "scheduling": policy,
        })  # fmt: skip
        j0, j1 = out["control_jitter_p99_ms"], out["control_jitter_p99_ms_flood"]
        out["control_jitter_p99_flood_ratio"] = j1 / j0 if j0 else None
        cmd = daemon.cmd
        out.update({
            "commands_restarts": daemon.health.component("commands").restarts,
            "commands_served": cmd.served,
            "commands_refused": cmd.refused,
            "commands_internal_errors": cmd.internal_errors,
            "commands_bad_envelopes": cmd.bad_envelopes,
            "commands_send_failures": cmd.send_failures,
            "commands_spurious_wakeups": cmd.spurious_wakeups,
            "pattern": list(pattern),
            "segment_s": segment_s,
            "settle_s": settle_s,
            "load_1min": os.getloadavg()[0],
            "vision_state": daemon.health.component("vision").state,
        })  # fmt: skip
        out["targets"] = _targets(out)
        # last: it sends requests of its own through the server (counted above already)
        out["request_cost_us"] = await request_costs(daemon, cost_repeats)
    finally:
        if flooder is not None:
            await flooder.close()
        probe_ctx.destroy(linger=0)
        daemon.request_stop("benchmark over")
        await task
    return out


def flood_config(*overrides: str) -> Config:
    """The benchmark's configuration (robotd.bench.daemon.bench_config) with the simulator
    at nice 10 instead of SCHED_IDLE (:data:`SIM_SCHED`); ``overrides`` come after."""
    from robotd.bench.daemon import bench_config

    return bench_config(f"sim.process_sched={SIM_SCHED}", *overrides)


def flood_metrics(cfg: Config | None = None, **kwargs: Any) -> dict[str, Any]:
    """:func:`_flood_run` on ``cfg`` (default :func:`flood_config`)."""
    return asyncio.run(_flood_run(cfg or flood_config(), **kwargs))


def _in_fresh_process() -> dict[str, Any]:
    import subprocess

    run_s = WARMUP_S + len(PATTERN) * (SEGMENT_S + SETTLE_S)
    proc = subprocess.run(
        [sys.executable, "-m", "robotd.bench.flood", "--json"],
        capture_output=True, text=True, timeout=run_s + 180.0, check=False,
    )  # fmt: skip
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode != 0 or not lines:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-5:]
        raise RuntimeError(f"command flood benchmark failed (exit {proc.returncode}): {tail}")
    out: dict[str, Any] = json.loads(lines[-1])
    return out


def command_flood_stage() -> Stage:
    """``daemon.command_flood``: one call = one run in a fresh interpreter; the extras."""
    result: dict[str, Any] = {}

    def setup() -> Callable[[], Any]:
        def run() -> None:
            result.clear()
            result.update(_in_fresh_process())

        return run

    return Stage("daemon.command_flood", setup, n=1, warmup=0, extra=lambda: dict(result))


def main(argv: list[str]) -> int:
    """``python -m robotd.bench.flood [--json] [--mix all|malformed|status] [--rt [PRIORITY]]
    [--set KEY=VALUE ...]``, or ``flooder ...`` (the flooder process)."""
    if argv[:1] == ["flooder"]:
        return _flooder_main(argv[1:])
    from robotd.bench.daemon import UNIT_RT_PRIORITY
    from robotd.commands.common import print_json_line, print_table

    sets = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--set"]
    mix = argv[argv.index("--mix") + 1] if "--mix" in argv[:-1] else "all"
    rt = None
    if "--rt" in argv:  # --rt [PRIORITY]: the unit's scheduling, as robotd.bench.daemon
        nxt = argv[argv.index("--rt") + 1] if argv.index("--rt") + 1 < len(argv) else ""
        rt = int(nxt) if nxt.isdigit() else UNIT_RT_PRIORITY
    metrics = flood_metrics(flood_config(*sets), mix=mix, rt_priority=rt)
    metrics["settings"] = sets
    print(f"machine: {os.cpu_count()} cores; load {os.getloadavg()[0]:.1f}; daemon "
          f"{metrics['scheduling']}; flooder {metrics['flooder_sched']}, mix {mix}")  # fmt: skip
    rows = [
        [key, judged["value"], judged["target"],
         {None: "n/a", True: "ok", False: "MISS"}[judged["met"]]]
        for key, judged in metrics["targets"].items()
    ]  # fmt: skip
    for key in ("control_jitter_p50_ms", "control_ticks_skipped", "pose_rate_hz",
                "stop_probe_ms_p50", "stop_probe_ms_max"):  # fmt: skip
        rows.append([key, metrics[key], "", ""])
        rows.append([key + "_flood", metrics[key + "_flood"], "", ""])
    rows.append(["flood_answered_per_s", metrics["flood_answered_per_s"], "", ""])
    print_table(["metric", "value", "target", ""], rows)
    if "--json" in argv:
        print_json_line(metrics)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
