"""``robotd replay``: a match log's pipeline calls made again through the daemon's
:class:`~robotd.daemon.pipeline.Pipeline`, on a simulated clock, as fast as the CPU allows.

The log (``robotd run|sim --log DIR``) holds every call the live pipeline was given, with
the clock's "now" at the call (robotd.daemon.call_log), and the configuration it ran
with. A replay builds a pipeline from that configuration (with ``--config`` and ``--set``
on top: the what-if), sets its clock to each call's time and makes the call; the same
calls in the same order on the same numbers give the same estimates, so two replays are
identical and a replay without changes repeats the live run. The clock answers each call
as the live clock did (the log holds its reads), so the feed's timing is the live one.

Figures: each estimate the replay answers against the one the live pipeline answered
(``replayed_vs_logged_max_m``, ``..._deg``), and, when the log holds a ``truth`` channel,
the error of the published poses against it, live and replayed. A truth message is
published right after the pose of the same instant, so it pairs with the estimate
recorded just before it in the log.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from robotd.angles import wrap_angle
from robotd.config import Config, load_config
from robotd.daemon.call_log import (
    CONFIG_TOPIC,
    PIPELINE_TOPIC,
    LoggedCall,
    decode_batch,
    logged_config_toml,
)
from robotd.daemon.pipeline import Pipeline
from robotd.matchlog.reader import LogReadError, read_log
from robotd.net.schema import TOPIC_TRUTH
from robotd.untrusted_json import UntrustedJsonError, loads

TRUTH_TOPIC = TOPIC_TRUTH.decode()  # the published topic, its log channel too


@dataclass(frozen=True)
class Truth:
    """A logged truth message: (x, y m, theta rad) and the index of the estimate it pairs
    with (the n-th ``estimate_at`` call of the log)."""

    estimate_index: int
    x: float
    y: float
    theta: float


@dataclass
class MatchLog:
    """What a replay needs from one or more files of a match: the config, the calls, truth."""

    files: list[str]
    config_toml: str
    calls: list[LoggedCall] = field(default_factory=list)
    truth: list[Truth] = field(default_factory=list)


def read_match(paths: Sequence[str | Path]) -> MatchLog:
    """The match in ``paths`` (one log's files, in order). LogReadError names the file and
    what is wrong: not MCAP, corrupt, no config record, no pipeline calls."""
    if not paths:
        raise LogReadError("no match log given: pass the .mcap files of one run")
    config_toml: str | None = None
    calls: list[LoggedCall] = []
    truth: list[Truth] = []
    estimates = 0
    for path in paths:
        for n, msg in enumerate(read_log(path)):
            where = f"{path} (message {n})"
            if msg.topic == PIPELINE_TOPIC:
                for call in decode_batch(msg.data, where):
                    estimates += call.call == "estimate_at"
                    calls.append(call)
            elif msg.topic == CONFIG_TOPIC and config_toml is None:
                config_toml = logged_config_toml(msg.data, where)
            elif msg.topic == TRUTH_TOPIC and estimates:
                truth.append(_truth(msg.data, estimates - 1, where))
    first = str(paths[0])
    if config_toml is None:
        raise LogReadError(
            f"{first}: no config record; replay needs a log written by this version's "
            "`robotd run|sim --log` (the first file of a run holds it)"
        )
    if not calls:
        raise LogReadError(f"{first}: no pipeline calls in the log: nothing to replay")
    return MatchLog([str(p) for p in paths], config_toml, calls, truth)


def _truth(data: bytes, index: int, where: str) -> Truth:
    try:
        msg = loads(data)
        return Truth(index, float(msg["x"]), float(msg["y"]), float(msg["theta"]))
    except (UntrustedJsonError, KeyError, TypeError, ValueError) as err:
        raise LogReadError(f"{where}: a truth message without x, y, theta ({err})") from None


@dataclass
class ReplayResult:
    """The figures of one replay (``--json``'s last line is :meth:`as_json`)."""

    files: list[str]
    calls: int
    poses: int  # estimates made again
    replayed_vs_logged_max_m: float
    replayed_vs_logged_max_deg: float
    truth_samples: int
    truth_rmse_m: float | None
    truth_max_m: float | None
    truth_heading_rmse_deg: float | None
    live_truth_rmse_m: float | None
    wall_s: float
    replayed: list[tuple[float, float, float]] = field(repr=False, default_factory=list)

    def as_json(self) -> dict[str, Any]:
        out = asdict(self)
        out.pop("replayed")
        return out


class ScriptedClock:
    """The replay's clock: each call's logged reads, in order, then its time again."""

    def __init__(self) -> None:
        self._t_ns = 0
        self._reads: list[int] = []

    def load(self, call: LoggedCall) -> None:
        """Answer as the live clock answered ``call``."""
        self._t_ns = call.t_ns
        self._reads = list(reversed(call.reads))

    def now_ns(self) -> int:
        return self._reads.pop() if self._reads else self._t_ns

    def sleep(self, seconds: float) -> None:  # the pipeline never sleeps
        raise RuntimeError("the replay's clock does not sleep")


def replay_calls(cfg: Config, calls: Sequence[LoggedCall]) -> Iterator[tuple[LoggedCall, Any]]:
    """Each call made again on a fresh pipeline of ``cfg``, with what it returned."""
    clock = ScriptedClock()
    pipeline = Pipeline(cfg, clock)
    for call in calls:
        clock.load(call)
        if call.call == "odometry_message":
            us, ticks, t_end, received, tpr = call.args
            out = pipeline.odometry_message(
                us, ticks, t_end_ns=t_end, received_ns=received, ticks_per_rev=tpr
            )
        else:
            out = getattr(pipeline, call.call)(*call.args)
        yield call, out


def replay(
    match: MatchLog, *, config_path: str | None = None, overrides: Sequence[str] = ()
) -> ReplayResult:
    """Replay ``match`` with the logged config < ``config_path`` < ``overrides``."""
    cfg = load_config(config_path, env={}, overrides=overrides, base_toml=match.config_toml)
    t0 = time.perf_counter()
    replayed: list[tuple[float, float, float]] = []
    logged: list[tuple[float, float, float]] = []
    max_m = max_rad = 0.0
    for call, out in replay_calls(cfg, match.calls):
        if call.call != "estimate_at":
            continue
        got = (out.x, out.y, out.theta)
        replayed.append(got)
        if call.pose is not None:
            logged.append(call.pose)
            max_m = max(max_m, math.dist(got[:2], call.pose[:2]))
            max_rad = max(max_rad, abs(wrap_angle(got[2] - call.pose[2])))
    wall_s = time.perf_counter() - t0
    rmse, worst, heading = _truth_errors(replayed, match.truth)
    live_rmse, _, _ = _truth_errors(logged, match.truth)
    return ReplayResult(
        files=match.files, calls=len(match.calls), poses=len(replayed),
        replayed_vs_logged_max_m=max_m, replayed_vs_logged_max_deg=math.degrees(max_rad),
        truth_samples=len(match.truth), truth_rmse_m=rmse, truth_max_m=worst,
        truth_heading_rmse_deg=heading, live_truth_rmse_m=live_rmse, wall_s=wall_s,
        replayed=replayed,
    )  # fmt: skip


def _truth_errors(
    poses: Sequence[tuple[float, float, float]], truth: Sequence[Truth]
) -> tuple[float | None, float | None, float | None]:
    """RMSE and max of the position error (m), heading RMSE (deg); None without truth."""
    pairs = [(poses[t.estimate_index], t) for t in truth if t.estimate_index < len(poses)]
    if not pairs:
        return None, None, None
    d = [math.dist(p[:2], (t.x, t.y)) for p, t in pairs]
    h = [wrap_angle(p[2] - t.theta) for p, t in pairs]
    return (
        math.sqrt(sum(e * e for e in d) / len(d)),
        max(d),
        math.degrees(math.sqrt(sum(e * e for e in h) / len(h))),
    )
