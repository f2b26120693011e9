"""Telemetry node: listen to a CAN bus like a logger, decode every frame with the DBC files, log to Rerun.

The node never talks on the bus, so it cannot slow the real-time loop down, and it works the same on
the bench's own buses (`zenoh:`, `virtual:`) and on a real CAN segment with external ECUs.

    rec = new_recording()                                # rt/telemetry/sinks.py
    open_sinks(rec, save="telemetry.rrd")                # or a viewer, a web viewer on 127.0.0.1
    node = TelemetryNode("zenoh:bench", rec)             # or an open python-can bus
    node.start()                                         # background listener thread
    ...
    node.stop()                                          # final flush; then rec.flush(); rec.disconnect()

Data path (one thread, no locks): ``bus.recv()`` -> the TelemetryLogger (a can.Listener,
rt/telemetry/logger.py: decode, per-entity column buffers) -> ``rec.send_columns`` every ``1/flush_hz``
seconds (default 4 Hz) - every FAST_FLUSH_S while frames come faster than FAST_FRAMES_PER_S (a lockstep run
faster than real time: fewer, larger batches cost less per frame). What the recording holds (timelines, entities, fault and event logs):
docs/telemetry.md.
"""
from __future__ import annotations

import json
import logging
import os
import stat
import threading
import time
from pathlib import Path

from rt.telemetry.logger import UNDECODABLE, TelemetryLogger
from rt.telemetry.timing import TimingFeed

LOG = logging.getLogger(__name__)
FAST_FRAMES_PER_S = 2500.0     # about twice the bench's real-time frame rate
FAST_FLUSH_S = 1.0


class TelemetryNode:
    """A bus reader thread feeding a TelemetryLogger (its can.Listener interface), flushing it every
    1/flush_hz seconds from the same thread.

    bus:  a bus URL (opened with rt.bus.urls.open_bus and shut down by the node) or an open python-can bus
          (left open). rec: a rerun RecordingStream with its sinks set. Other keywords go to
          TelemetryLogger.
    """

    def __init__(self, bus, rec, *, flush_hz: float = 4.0, send_blueprint: bool = True, events_file=None, **kw):
        if isinstance(bus, str):
            from rt.bus.urls import open_bus
            self.bus = open_bus(bus)
            self._own_bus = True
        else:
            self.bus = bus
            self._own_bus = False
        self.rec = rec
        self.flush_period = 1.0 / flush_hz if flush_hz > 0 else 0.25
        self.logger = TelemetryLogger(rec, **kw)
        self.codec = self.logger.codec
        if send_blueprint:
            from rt.telemetry.blueprint import default_blueprint
            rec.send_blueprint(default_blueprint(self.logger.codec.db))
        # the plant's side file of the CAN log (can.events.jsonl: live parameter and helm changes), tailed
        self.events = EventTail(events_file) if events_file else None
        # the nodes' timing reports and this node's own (/timing/<node>/..., rt/telemetry/timing.py)
        self.timing = TimingFeed(self.bus)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._closed = False
        self.error: BaseException | None = None

    @property
    def stats(self) -> dict:
        """Node counters (frames, decoded, undecodable, rows, flushes, log lines written and suppressed by
        the rate limit, send and recv errors, decoded frames per message) plus the codec's counts (`codec`
        sub-dict) and `errors`, the undecodable frames of every kind."""
        d = self.logger.stats.as_dict()
        c = self.codec.stats
        d["codec"] = {k: getattr(c, k) for k in ("rx_frames", "rx_decoded", "rx_ok", *UNDECODABLE,
                                                  "counter_repeated", "counter_skipped", "counter_stale", "counter_resync",
                                                  "frames_lost", "out_of_range", "nan", "timeout")}
        d["errors"] = sum(d["codec"][k] for k in UNDECODABLE)
        d["timing_reports"] = {"received": self.timing.received, "bad": self.timing.bad}
        sim = self.logger.sim
        d["time_use"] = self.timing.meter.report(sim if sim == sim else 0.0)
        return d

    def run(self) -> None:
        """The listener loop (blocking) until stop(). Decodes, buffers, flushes on time."""
        lg = self.logger
        on_message = lg.on_message_received
        recv = self.bus.recv
        period = self.flush_period
        next_flush = time.monotonic() + period
        stop = self._stop
        self.timing.meter.restart()               # this thread's time from here on
        self._last_flush = (time.monotonic(), self.logger.stats.frames)
        to, step = self.timing.meter.to, self.timing.meter.step
        try:
            while not stop.is_set():
                timeout = next_flush - time.monotonic()
                if timeout > 0:
                    to("receive")
                    try:
                        msg = recv(timeout=min(timeout, 0.1))
                    except Exception as exc:  # noqa: BLE001 - a flaky bus must not kill telemetry
                        lg.on_error(exc)
                        stop.wait(0.05)
                        msg = None
                    if msg is not None:
                        to("decode")
                        on_message(msg)
                        step()
                    # drain without checking the clock for every frame
                    if msg is not None and time.monotonic() < next_flush:
                        continue
                now = time.monotonic()
                if now >= next_flush:
                    to("record")
                    if self.events is not None:
                        self.events.feed(lg)
                    self.timing.emit(lg)
                    lg.flush()
                    wait = self._flush_wait(now, period)
                    next_flush = max(next_flush + wait, now + 0.2 * wait)
        except BaseException as exc:  # pragma: no cover - reported by stop()
            self.error = exc
            LOG.exception("telemetry loop died")
            raise

    def _flush_wait(self, now: float, period: float) -> float:
        """Seconds to the next flush: `period`, or FAST_FLUSH_S while frames came faster than
        FAST_FRAMES_PER_S since the previous flush."""
        t0, n0 = self._last_flush
        frames = self.logger.stats.frames
        self._last_flush = (now, frames)
        return max(period, FAST_FLUSH_S) if (frames - n0) / max(now - t0, 1e-3) > FAST_FRAMES_PER_S else period

    def drain(self, max_s: float = 0.2, quiet_s: float = 0.05) -> int:
        """Ingest what is still queued on the bus: until it is quiet for `quiet_s` or `max_s` passed."""
        n = 0
        end = time.monotonic() + max_s
        while time.monotonic() < end:
            try:
                msg = self.bus.recv(timeout=quiet_s)
            except Exception:  # noqa: BLE001
                self.logger.stats.recv_errors += 1
                return n
            if msg is None:
                return n
            self.logger.on_message_received(msg)
            n += 1
        return n

    def start(self) -> "TelemetryNode":
        self._thread = threading.Thread(target=self.run, name="telemetry", daemon=True)
        self._thread.start()
        return self

    def stop(self, *, drain_s: float = 0.0, quiet_s: float = 0.05, timeout: float = 10.0) -> dict:
        """Stop the listener, optionally drain the bus (at most `drain_s`, until quiet for `quiet_s`),
        final flush. Returns stats."""
        if self._closed:
            return self.stats
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
        if drain_s > 0:
            self.drain(drain_s, quiet_s)
        if self.events is not None:
            self.events.feed(self.logger)
        self.timing.emit(self.logger)
        self.logger.stop()
        if self._own_bus:
            try:
                self.bus.shutdown()
            except Exception:  # noqa: BLE001
                LOG.exception("bus shutdown failed")
        self._closed = True
        return self.stats


class EventTail:
    """New lines of a JSON-lines side file (rt/nodes/plant/live_params.py EVENTS_FILE) into /log/events at their
    sim time (but the `clock` lines of a real-time run). A file that does not exist yet is looked for again at
    the next flush; an unparsable line is counted in `bad`. Bounded: only a regular file is opened (never a
    FIFO or device), at most READ_BYTES are read per flush and a line longer than MAX_LINE is dropped (`bad`)."""

    READ_BYTES = 1 << 20
    MAX_LINE = 1 << 16

    def __init__(self, path):
        self.path = Path(path)
        self.pos = 0
        self.lines = 0
        self.bad = 0
        self._part = b""

    def _read(self) -> bytes:
        try:
            if not stat.S_ISREG(os.stat(self.path).st_mode):
                return b""
            with open(self.path, "rb") as f:
                f.seek(self.pos)
                return f.read(self.READ_BYTES)
        except OSError:
            return b""

    def feed(self, lg) -> int:
        data = self._read()
        self.pos += len(data)
        *done, self._part = (self._part + data).split(b"\n")
        if len(self._part) > self.MAX_LINE:          # no end of line in sight: not a line of the side file
            self._part, self.bad = b"", self.bad + 1
        for raw in done:
            try:
                ev = json.loads(raw)
                t = float(ev["t"])
            except (ValueError, KeyError, TypeError, RecursionError):
                self.bad += 1
                continue
            if ev.get("kind") == "clock":     # a real-time run's sim time <-> wall time pair: not an event
                continue
            lg.log_event_at(f"side:{self.lines}", "INFO", event_text(ev), t, time.time())
            self.lines += 1
        return len(done)


def event_text(ev: dict) -> str:
    """One line for a side-file event."""
    kind = ev.get("kind")
    if kind == "param":
        return (f"param set {ev.get('key')} = {ev.get('value')} {ev.get('unit') or ''}".rstrip()
                + f" (was {ev.get('old')})")
    if kind == "helm":
        if ev.get("clear"):
            return "helm: set-points back to the load profile"
        return "helm set " + " ".join(f"{k}={v}" for k, v in (ev.get("set") or {}).items())
    return json.dumps(ev, sort_keys=True)
