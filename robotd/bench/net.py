"""Benchmark stages: the ZeroMQ pose stream on loopback, publish -> receive.

The publisher side is the daemon's own :class:`robotd.net.publisher.Publisher` (PUB,
never blocks, compact JSON of :func:`robotd.net.schema.pose_message`); the receiver is a
plain SUB socket in the same thread, as the base station's ``robotd echo`` would have.

- ``net.pose_pub_recv``: build + encode one ``pose`` message, publish it on
  ``tcp://127.0.0.1`` (the daemon's transport), receive it on the SUB and decode the
  JSON. The time covers both of libzmq's I/O threads and the kernel's loopback, i.e.
  what a subscriber on the same host sees; a remote base station adds the network.
- ``net.pose_encode``: the message build + JSON encode alone (the daemon's share of it).
- ``net.pose_burst``: 100 poses published back to back, then all 100 received
  (``per_s`` counts messages): the stream's throughput, far above the 100 Hz it needs.

The sockets live until interpreter exit (Stage has no teardown hook).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any, Final

from robotd.bench.core import Stage, close_at_exit

SUBSCRIBE_WAIT_MS: Final = 2000  # a SUB joins asynchronously: wait this long for the first message
RECV_TIMEOUT_MS: Final = 1000  # a lost message fails the stage instead of hanging the suite
BURST: Final = 100


def _pose(seq: int) -> dict[str, Any]:
    from robotd.net.schema import pose_message

    return pose_message(
        robot="bench",
        seq=seq,
        t=1.7e9 + seq * 0.01,
        x=3.1,
        y=4.2,
        theta=0.7,
        vx=0.5,
        vy=-0.1,
        omega=0.3,
        cov=[0.01, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 0.002],
        source="cnn",
        cell=40,
        cell_p=0.93,
    )


class _Pair:
    """The daemon's Publisher bound on a free loopback port and a connected SUB."""

    def __init__(self) -> None:
        import zmq
        import zmq.asyncio

        from robotd.net.publisher import Publisher
        from robotd.net.schema import TOPIC_POSE

        self.topic = TOPIC_POSE
        self.pub_ctx = zmq.asyncio.Context()
        self.pub = Publisher("tcp://127.0.0.1:0", context=self.pub_ctx)
        self.sub_ctx = zmq.Context()
        self.sub = self.sub_ctx.socket(zmq.SUB)
        self.sub.setsockopt(zmq.LINGER, 0)
        self.sub.setsockopt(zmq.RCVHWM, 0)  # the burst must not be dropped on our side
        self.sub.setsockopt(zmq.SUBSCRIBE, TOPIC_POSE)
        self.sub.connect(self.pub.endpoint)
        self.poller = zmq.Poller()
        self.poller.register(self.sub, zmq.POLLIN)
        self.seq = 0
        close_at_exit(self.close)
        self._join()

    def _join(self) -> None:
        """Publish until the SUB's subscription has reached the PUB (slow-joiner)."""
        waited = 0
        while waited < SUBSCRIBE_WAIT_MS:
            self.pub.publish(self.topic, _pose(-1))
            if self.poller.poll(10):
                self.sub.recv_multipart()
                while self.poller.poll(0):  # drain the extra joins
                    self.sub.recv_multipart()
                return
            waited += 10
        raise RuntimeError(f"SUB did not join {self.pub.endpoint} in {SUBSCRIBE_WAIT_MS} ms")

    def send(self) -> None:
        self.seq += 1
        self.pub.publish(self.topic, _pose(self.seq))

    def recv(self) -> dict[str, Any]:
        if not self.poller.poll(RECV_TIMEOUT_MS):
            raise RuntimeError(f"pose {self.seq} not received within {RECV_TIMEOUT_MS} ms")
        _topic, data = self.sub.recv_multipart()
        msg: dict[str, Any] = json.loads(data)
        return msg

    def close(self) -> None:
        self.sub.close(linger=0)
        self.pub.close()
        self.sub_ctx.term()
        self.pub_ctx.term()


def _pub_recv() -> Callable[[], Any]:
    pair = _Pair()

    def call() -> None:
        pair.send()
        msg = pair.recv()
        if msg["seq"] != pair.seq:
            raise RuntimeError(f"received pose {msg['seq']}, sent {pair.seq}")

    return call


def _encode() -> Callable[[], Any]:
    from robotd.net.schema import encode

    seq = iter(range(1 << 62))
    return lambda: encode(_pose(next(seq)))


def _burst() -> Callable[[], Any]:
    pair = _Pair()

    def call() -> None:
        for _ in range(BURST):
            pair.send()
        for _ in range(BURST):
            pair.recv()

    return call


def stages() -> list[Stage]:
    """ZeroMQ pose publish -> receive on loopback, encode alone, and burst throughput."""
    return [
        Stage("net.pose_pub_recv", _pub_recv, n=1000, warmup=50),
        Stage("net.pose_encode", _encode, n=2000, warmup=50),
        Stage("net.pose_burst", _burst, n=30, warmup=3, items_per_call=BURST),
    ]
