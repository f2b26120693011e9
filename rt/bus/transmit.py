"""Sending a burst of frames in order on any python-can bus, waiting out a full transmit queue.

    failed = send_all(bus, frames)         # frames not sent (each retried for up to `patience_s`)

A SocketCAN socket answers ENOBUFS ("No buffer space available") while its frames wait in the kernel -
on a loaded machine or in an emulated VM for a while - and python-can raises CanOperationError at once.
Giving up at the first refusal would drop the rest of the burst, the lockstep SimClock (always last)
included, again at every repeat; retrying a frame for a moment keeps the burst whole and in order. A
bus with `send_many` (the zenoh interface) takes the burst as one sample.
"""
from __future__ import annotations

import errno
import time

import can

RETRY_ERRNOS = frozenset({errno.ENOBUFS, errno.EAGAIN})


def _retryable(exc: can.CanError) -> bool:
    return getattr(exc, "error_code", None) in RETRY_ERRNOS or "No buffer space" in str(exc)


def send_all(bus: can.BusABC, frames, *, patience_s: float = 1.0) -> list[tuple[can.Message, str]]:
    """Send `frames` in order; a frame the bus refuses for want of buffer space is retried (1 ms apart)
    for up to `patience_s`. Returns the (frame, reason) of each frame that could not be sent."""
    frames = list(frames)
    send_many = getattr(bus, "send_many", None)
    if send_many is not None and len(frames) > 1:
        try:
            send_many(frames)
            return []
        except can.CanError as exc:
            return [(f, str(exc)) for f in frames]
    failed = []
    for f in frames:
        deadline = None
        while True:
            try:
                bus.send(f)
                break
            except can.CanError as exc:
                now = time.monotonic()
                deadline = now + patience_s if deadline is None else deadline
                if not _retryable(exc) or now >= deadline:
                    failed.append((f, str(exc)))
                    break
                time.sleep(0.001)
    return failed
