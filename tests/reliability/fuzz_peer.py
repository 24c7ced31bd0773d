"""A command peer in a process of its own: it sends requests with a window in flight and
collects the replies in order.

The fuzz rows run it out of the test's process so that the client's work (sending,
decoding ten thousand replies) takes neither the daemon's event loop nor its
interpreter's GIL, as a real peer on the base station would not. Only zmq and json are
imported here: a spawned process starts in well under a second.
"""

from __future__ import annotations

import json
from typing import Any

import zmq


def replies_in_order(
    endpoint: str, payloads: list[bytes], window: int, reply_timeout_s: float
) -> list[dict[str, Any] | None]:
    """Send ``payloads`` from one DEALER peer, ``window`` in flight, and return each reply
    (None for every request left when none came within ``reply_timeout_s``). One peer's
    requests are served in order, so the n-th reply answers the n-th request."""
    ctx = zmq.Context()
    dealer = ctx.socket(zmq.DEALER)
    dealer.setsockopt(zmq.LINGER, 0)
    dealer.connect(endpoint)
    replies: list[dict[str, Any] | None] = []
    sent = 0
    try:
        while sent < min(window, len(payloads)):
            dealer.send_multipart([b"", payloads[sent]])
            sent += 1
        while len(replies) < len(payloads):
            if not dealer.poll(int(reply_timeout_s * 1000)):
                replies.extend([None] * (len(payloads) - len(replies)))
                break
            _empty, raw = dealer.recv_multipart()
            replies.append(json.loads(raw))
            if sent < len(payloads):
                dealer.send_multipart([b"", payloads[sent]])
                sent += 1
    finally:
        dealer.close(linger=0)
        ctx.term()
    return replies
