"""The receive side of a `ZenohBus`: samples to python-can Messages (`Decoder`), and receive timeouts
for a Zenoh channel subscriber, which has none of its own (`Waker`).

A `recv(timeout)` that has to wait arms the bus's `Waker`; at the deadline its thread puts a wake-up
sample (`wire.WAKE_MAGIC`) to its own session only (``Locality.SESSION_LOCAL``, never on the network).
The receiver that gets it checks its own deadline. The thread sleeps toward the earliest armed deadline,
so receives that get their frames in time cost it no wake-ups. Receive modes for users: docs/zenoh.md.
"""
from __future__ import annotations

import logging
import threading
import time

from can import Message

import zenoh

from rt.bus.zenoh.wire import F_EXT, HEADER, WAKE_MAGIC, WIRE_VERSION, decode_frame, sample_frames

log = logging.getLogger(__name__)


def exact_ids(filters) -> frozenset | None:
    """The IDs of python-can filters that are all exact standard-ID matches, else None (BusABC filters)."""
    ids = set()
    for f in filters or ():
        if f.get("can_mask") == 0x7FF and not f.get("extended", False) and 0 <= f.get("can_id", -1) <= 0x7FF:
            ids.add(int(f["can_id"]))
        else:
            return None
    return frozenset(ids) if ids else None


class Decoder:
    """The frames of the samples one bus receives; never raises. Drops its own frames (by sender id) and,
    with a `whitelist` of exact IDs, every other frame before a Message is built; counts sequence gaps
    ("lost"), whitelisted-out frames ("filtered") and malformed payloads ("malformed") in `stats`."""

    __slots__ = ("sender_id", "channel", "stats", "whitelist", "sender_ts", "_last_seq")

    def __init__(self, sender_id: int, channel: str, stats: dict[str, int], sender_ts: bool):
        self.sender_id = sender_id
        self.channel = channel
        self.stats = stats
        self.whitelist: frozenset | None = None
        self.sender_ts = sender_ts          # keep the sender's timestamp (else: the arrival time)
        self._last_seq: dict[int, int] = {}

    def frames(self, payload: bytes, source: str | None = None) -> list[Message]:
        """The frames of one sample (none for a wake-up sample), each with the sender's tag `source`."""
        try:
            parts = sample_frames(payload)
        except Exception as exc:  # malformed: count, never raise into zenoh or out of recv
            self._malformed(exc)
            return []
        out = []
        for p in parts:
            msg = self.frame(p)
            if msg is not None:
                msg.source = source
                out.append(msg)
        return out

    def frame(self, payload: bytes) -> Message | None:
        """Decode one frame payload: None if filtered out, own, or malformed (each counted)."""
        wl = self.whitelist
        try:
            if wl is not None and len(payload) >= HEADER.size:
                h = HEADER.unpack_from(payload)
                if h[0] == WIRE_VERSION and (h[1] & F_EXT or h[6] not in wl) and h[4] != self.sender_id:
                    self._count_gap(h[4], h[5])
                    self.stats["filtered"] += 1
                    return None
            sender, seq, ts, msg = decode_frame(payload)
        except Exception as exc:  # malformed: count, never raise into zenoh or out of recv
            self._malformed(exc)
            return None
        if sender == self.sender_id:
            return None  # own frame: looped back locally in send() when receive_own_messages
        self._count_gap(sender, seq)
        if not self.sender_ts:
            msg.timestamp = time.time()
        msg.channel = self.channel
        return msg

    def _count_gap(self, sender: int, seq: int) -> None:
        last = self._last_seq.get(sender)
        if last is not None:
            gap = (seq - last - 1) & 0xFFFFFFFF
            if gap and gap < 0x80000000:
                self.stats["lost"] += gap
        self._last_seq[sender] = seq

    def _malformed(self, exc) -> None:
        self.stats["malformed"] += 1
        if self.stats["malformed"] == 1:
            log.warning("zenoh channel %s: dropping malformed payload (%s); further ones counted "
                        "in stats['malformed']", self.channel, exc)


class Waker:
    """Wakes the receiver of `key` on `session` at the armed deadline (time.monotonic)."""

    def __init__(self, session: "zenoh.Session", key: str, name: str):
        self._session = session
        self._key = key
        self._name = name
        self._cond = threading.Condition()
        self._deadline: float | None = None   # armed receive deadline
        self._target: float | None = None     # the deadline the thread sleeps toward
        self._thread: threading.Thread | None = None
        self._closed = False

    def arm(self, deadline: float) -> None:
        with self._cond:
            self._deadline = deadline
            if self._thread is None:
                self._thread = threading.Thread(target=self._loop, name=self._name, daemon=True)
                self._thread.start()
            elif self._target is None or deadline < self._target:
                self._cond.notify()

    def disarm(self) -> None:
        self._deadline = None           # a late wake-up just adds no frames

    def wake(self) -> None:
        """Put a wake-up sample now."""
        try:
            self._session.put(self._key, WAKE_MAGIC, allowed_destination=zenoh.Locality.SESSION_LOCAL)
        except Exception:       # session closing: the receiver is being woken by the shutdown anyway
            log.debug("zenoh wake-up put failed", exc_info=True)

    def close(self) -> None:
        """The thread exits (the bus is shutting down)."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def _loop(self) -> None:
        cond = self._cond
        while True:
            with cond:
                while True:
                    if self._closed:
                        return
                    d = self._deadline
                    if d is None:
                        self._target = None
                        cond.wait()
                        continue
                    now = time.monotonic()
                    if now < d:
                        self._target = d
                        cond.wait(d - now)
                        continue
                    self._deadline = self._target = None
                    break
            self.wake()
