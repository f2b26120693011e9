"""A two-way CAN gateway between two python-can buses (e.g. a Zenoh bench and a real can0).

    gw = Gateway(bus_a, bus_b, id_filter=parse_id_filter("0x100-0x1FF,0x300"))
    gw.start(); ...; gw.stop(); print(gw.stats())

One thread per direction reads one bus and writes the other. No echo loops: the command opens both
buses with ``receive_own_messages=False``, so a bus does not hand our own writes back; and, as a
safety net for buses or adapters that do (``receive_own_messages=True``, echoing adapters, a loop
through another gateway), every frame forwarded A->B is remembered for `echo_window` seconds, and
an identical frame (id, flags, dlc, data) then read *from B* is taken as the echo of our own write and
dropped once, counted as ``echo_suppressed``. The price: a genuine identical frame from another node on
B inside that window is dropped too (two nodes sending the same ID is a CAN design error anyway).

`msg.is_rx` is deliberately not used: python-can's socketcan sets ``is_rx=False`` for every frame
created on the local host (MSG_DONTROUTE), including frames from other local processes on vcan0.

The ID filter (if any) applies to both directions; frames outside it are counted as ``filtered``.
"""
from __future__ import annotations

import collections
import logging
import re
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Iterable

import can

log = logging.getLogger(__name__)

_ID_RE = re.compile(r"^\s*(0[xX][0-9a-fA-F]+|\d+)\s*$")


class IdFilter:
    """A set of CAN IDs given as single IDs and inclusive ranges; `IdFilter.parse("0x100-0x1FF,0x300")`."""

    def __init__(self, ranges: Iterable[tuple[int, int]]):
        merged: list[tuple[int, int]] = []
        for lo, hi in sorted((int(lo), int(hi)) for lo, hi in ranges):
            if lo > hi or lo < 0 or hi > 0x1FFFFFFF:
                raise ValueError(f"bad ID range 0x{lo:X}-0x{hi:X}")
            if merged and lo <= merged[-1][1] + 1:  # overlapping or adjacent: merge
                merged[-1] = (merged[-1][0], max(merged[-1][1], hi))
            else:
                merged.append((lo, hi))
        self.ranges = merged

    @classmethod
    def parse(cls, text: str) -> "IdFilter":
        ranges = []
        for part in text.split(","):
            part = part.strip()
            if not part:
                continue
            lo_s, sep, hi_s = part.partition("-")
            m_lo = _ID_RE.match(lo_s)
            m_hi = _ID_RE.match(hi_s) if sep else m_lo
            if not m_lo or not m_hi:
                raise ValueError(
                    f"bad ID filter item {part!r}: use hex or decimal IDs and ranges, e.g. "
                    f"'0x100-0x1FF,0x300,768'")
            lo, hi = int(m_lo.group(1), 0), int(m_hi.group(1), 0)
            if lo > hi:
                raise ValueError(f"bad ID range {part!r}: start above end")
            if hi > 0x1FFFFFFF:
                raise ValueError(f"ID {part!r} above 0x1FFFFFFF (29 bits)")
            ranges.append((lo, hi))
        if not ranges:
            raise ValueError("empty ID filter")
        return cls(ranges)

    def __contains__(self, can_id: int) -> bool:
        return any(lo <= can_id <= hi for lo, hi in self.ranges)

    def __str__(self) -> str:
        return ",".join(f"0x{lo:X}" if lo == hi else f"0x{lo:X}-0x{hi:X}" for lo, hi in self.ranges)


def parse_id_filter(text: str | None) -> IdFilter | None:
    return None if text is None or not text.strip() else IdFilter.parse(text)


@dataclass
class DirectionStats:
    forwarded: int = 0
    filtered: int = 0
    echo_suppressed: int = 0
    errors: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


def _fingerprint(msg: can.Message) -> tuple:
    return (msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame,
            msg.is_fd, msg.dlc, bytes(msg.data))


@dataclass
class _Direction:
    name: str
    src: can.BusABC
    dst: can.BusABC
    stats: DirectionStats = field(default_factory=DirectionStats)
    # fingerprints of frames we wrote to `dst`, with the time written (echo candidates on `dst`)
    written: dict = field(default_factory=lambda: collections.defaultdict(collections.deque))
    written_count: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)


class Gateway:
    """Forward frames both ways between `bus_a` and `bus_b` (see the module docstring)."""

    def __init__(self, bus_a: can.BusABC, bus_b: can.BusABC, id_filter: IdFilter | None = None,
                 echo_window: float = 0.2, poll: float = 0.1,
                 on_error: Callable[[str, Exception], None] | None = None):
        self.bus_a, self.bus_b = bus_a, bus_b
        self.id_filter = id_filter
        self.echo_window = float(echo_window)
        self.poll = float(poll)
        self.on_error = on_error
        self.a2b = _Direction("a->b", bus_a, bus_b)
        self.b2a = _Direction("b->a", bus_b, bus_a)
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self.started_at: float | None = None

    # ------------------------------------------------------------------ control
    def start(self) -> "Gateway":
        if self._threads:
            raise RuntimeError("gateway already started")
        self._stop.clear()
        self.started_at = time.monotonic()
        for d, back in ((self.a2b, self.b2a), (self.b2a, self.a2b)):
            t = threading.Thread(target=self._run, args=(d, back), name=f"gateway {d.name}", daemon=True)
            self._threads.append(t)
            t.start()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout)
        self._threads = []

    @property
    def running(self) -> bool:
        return any(t.is_alive() for t in self._threads)

    def __enter__(self) -> "Gateway":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def stats(self) -> dict[str, dict[str, int]]:
        return {"a->b": self.a2b.stats.as_dict(), "b->a": self.b2a.stats.as_dict()}

    def format_stats(self) -> str:
        parts = []
        for d in (self.a2b, self.b2a):
            s = d.stats
            extra = [f"{k.replace('_', ' ')} {v}" for k, v in s.as_dict().items()
                     if k != "forwarded" and v]
            parts.append(f"{d.name} {s.forwarded}" + (f" ({', '.join(extra)})" if extra else ""))
        return "forwarded " + " | ".join(parts)

    # ------------------------------------------------------------------ work
    def _is_echo(self, d: _Direction, msg: can.Message, now: float) -> bool:
        """True if `msg`, read from d.src, is a frame the other direction wrote to d.src."""
        with d.lock:
            q = d.written.get(_fingerprint(msg))
            while q and now - q[0] > self.echo_window:
                q.popleft()
                d.written_count -= 1
            if q:
                q.popleft()
                d.written_count -= 1
                return True
            return False

    def _remember(self, d: _Direction, msg: can.Message, now: float) -> None:
        """Remember that `msg` was written to d.src (called by the opposite direction)."""
        with d.lock:
            d.written[_fingerprint(msg)].append(now)
            d.written_count += 1
            if d.written_count > 4096 or len(d.written) > 4096:  # purge expired entries
                for key in list(d.written):
                    q = d.written[key]
                    while q and now - q[0] > self.echo_window:
                        q.popleft()
                        d.written_count -= 1
                    if not q:
                        del d.written[key]

    def _run(self, d: _Direction, back: _Direction) -> None:
        s = d.stats
        while not self._stop.is_set():
            try:
                msg = d.src.recv(self.poll)
            except can.CanOperationError as exc:
                if self._stop.is_set():
                    break
                s.errors += 1
                self._report(d.name, exc)
                if getattr(d.src, "_is_shutdown", False):
                    break
                time.sleep(self.poll)
                continue
            if msg is None:
                continue
            now = time.monotonic()
            if self.echo_window > 0 and self._is_echo(d, msg, now):
                s.echo_suppressed += 1
                continue
            if self.id_filter is not None and msg.arbitration_id not in self.id_filter:
                s.filtered += 1
                continue
            out = can.Message(
                arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame,
                is_fd=msg.is_fd, bitrate_switch=msg.bitrate_switch,
                error_state_indicator=msg.error_state_indicator, dlc=msg.dlc, data=msg.data,
                timestamp=msg.timestamp, check=False,
            )
            if self.echo_window > 0:
                self._remember(back, out, now)  # an identical frame read back from dst is our echo
            try:
                d.dst.send(out)
                s.forwarded += 1
            except can.CanError as exc:
                s.errors += 1
                self._report(d.name, exc)

    def _report(self, name: str, exc: Exception) -> None:
        if self.on_error is not None:
            self.on_error(name, exc)
        else:
            log.warning("gateway %s: %s", name, exc)
