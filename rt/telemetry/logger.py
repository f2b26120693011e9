"""The telemetry logger: decoded frames -> per-entity column buffers -> batched Rerun `send_columns`.

A python-can Listener (`on_message_received`, `stop`) with no bus and no thread of its own: every call
comes from the one thread that delivers the frames (TelemetryNode's listener thread, or a can.Notifier).
For each frame it decodes it with the DBC codec (never raising: every error is counted and reported as
a CodecEvent), buffers its signals under `/can/<Message>/<Signal>`, runs the message's derived view
(rt/telemetry/derive.py), logs fault/timeout/overrun flags raised or cleared and state changes, and
sends everything buffered to the recording at flush() (or when `max_buffer_rows` are buffered), so the
Rerun SDK sees a few large chunks instead of one call per sample. Timelines, entities and the fault log
are described in docs/telemetry.md.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np

from rt.frames.codec import Codec, CodecEvent
from rt.telemetry import derive

LOG = logging.getLogger(__name__)

SIM = "sim_time"
WALL = "wall_time"

#: codec event kinds -> TextLog level
_EVENT_LEVEL = {
    "error_frame": "ERROR", "remote_frame": "WARN", "fd_frame": "WARN", "extended_id": "WARN",
    "unknown_id": "WARN", "wrong_dlc": "ERROR", "bad_crc": "ERROR", "decode_error": "ERROR",
    "counter_repeated": "WARN", "counter_skipped": "WARN", "counter_stale": "WARN", "counter_resync": "INFO",
    "out_of_range": "WARN", "nan": "ERROR", "timeout": "WARN", "clamped": "DEBUG",
}
#: codec events that mean the frame was not decoded
UNDECODABLE = ("error_frame", "remote_frame", "fd_frame", "extended_id", "unknown_id", "wrong_dlc",
               "bad_crc", "decode_error")
_FLAG_SIGNALS = ("Fault", "CmdTimeout", "Overrun")
_BAD_LABELS = ("FAULT", "TIMEOUT")
#: (message, signal) whose changes are logged as events (INFO), with their VAL_ labels
_STATE_SIGNALS = (("Vessel_Status", "Phase"), ("Chg_Status", "Mode"), ("Batt_Limits", "ContactorState"),
                  ("Chg_Cmd", "Mode"))


# ---------------------------------------------------------------------------------------------------
class _Series:
    """Buffered samples of one entity: sim time (NaN = none), wall time, values (one or more columns)."""

    __slots__ = ("path", "sim", "wall", "vals", "sent")

    def __init__(self, path: str):
        self.path = path
        self.sim: list[float] = []
        self.wall: list[float] = []
        self.vals: list[Any] = []
        self.sent = 0

    def add(self, sim: float, wall: float, value: Any) -> None:
        self.sim.append(sim)
        self.wall.append(wall)
        self.vals.append(value)

    def take(self):
        sim, wall, vals = self.sim, self.wall, self.vals
        self.sim, self.wall, self.vals = [], [], []
        return sim, wall, vals


def _index_splits(sim: list[float], wall: list[float]):
    """Yield (indexes, row slice-or-mask) pairs: rows with sim time get both timelines, others wall only."""
    s = np.asarray(sim, dtype=np.float64)
    w = np.asarray(wall, dtype=np.float64)
    import rerun as rr
    has = ~np.isnan(s)
    if has.all():
        yield [rr.TimeColumn(SIM, duration=s), rr.TimeColumn(WALL, timestamp=w)], None
        return
    if has.any():
        yield [rr.TimeColumn(SIM, duration=s[has]), rr.TimeColumn(WALL, timestamp=w[has])], has
    no = ~has
    yield [rr.TimeColumn(WALL, timestamp=w[no])], no


@dataclass(slots=True)
class _Key:
    first_wall: float
    count: int = 0          # events since the last line written for this key
    text: str = ""
    level: str = "WARN"


class _RateLimitedLog:
    """TextLog entries for one entity path, rate-limited per key and capped globally.

    The first event of a key is written at once; later ones within `window_s` (wall seconds) are counted
    and summarised in one line ("<key>: N more in the last X s, latest: ...") when the window ends.
    At most `max_per_s` lines per wall second in all; the rest is counted in `suppressed` and summarised.
    """

    def __init__(self, series: _Series, window_s: float = 1.0, max_per_s: int = 20, max_keys: int = 1024):
        self.series = series
        self.window_s = window_s
        self.max_per_s = max_per_s
        self.max_keys = max_keys
        self._keys: dict[str, _Key] = {}
        self._sec = -1.0
        self._in_sec = 0
        self.suppressed = 0
        self._suppressed_unreported = 0
        self.written = 0
        self.events = 0

    def _write(self, sim: float, wall: float, level: str, text: str) -> None:
        sec = math.floor(wall)
        if sec != self._sec:
            self._sec, self._in_sec = sec, 0
        if self._in_sec >= self.max_per_s:
            self.suppressed += 1
            self._suppressed_unreported += 1
            return
        self._in_sec += 1
        self.written += 1
        self.series.add(sim, wall, (text, level))

    def add(self, key: str, level: str, text: str, sim: float, wall: float) -> None:
        self.events += 1
        k = self._keys.get(key)
        if k is None:
            if len(self._keys) >= self.max_keys:       # bounded memory under a flood of distinct keys
                self.tick(sim, wall, force=True)
                self._keys.clear()
            self._keys[key] = _Key(wall)
            self._write(sim, wall, level, text)
            return
        if wall - k.first_wall >= self.window_s and k.count == 0:
            k.first_wall = wall                         # quiet key: a new window starts with this event
            self._write(sim, wall, level, text)
            return
        k.count += 1
        k.text, k.level = text, level

    def tick(self, sim: float, wall: float, force: bool = False) -> None:
        """Write the summaries of windows that have ended (all of them if `force`)."""
        for key, k in list(self._keys.items()):
            if k.count and (force or wall - k.first_wall >= self.window_s):
                span = max(wall - k.first_wall, 0.0)
                n, k.count = k.count, 0
                k.first_wall = wall
                self._write(sim, wall, k.level, f"{key}: {n} more in the last {span:.1f} s, latest: {k.text}")
            elif not k.count and wall - k.first_wall > 60.0:
                del self._keys[key]                     # forget keys quiet for a minute
        if self._suppressed_unreported and (force or math.floor(wall) != self._sec):
            n, self._suppressed_unreported = self._suppressed_unreported, 0
            self._in_sec = 0
            self._sec = math.floor(wall)
            self.written += 1
            self.series.add(sim, wall, (f"rate limit: {n} log line(s) suppressed", "WARN"))


# ---------------------------------------------------------------------------------------------------
@dataclass
class TelemetryStats:
    frames: int = 0            # frames received
    decoded: int = 0           # frames decoded (logged under /can)
    undecodable: int = 0       # frames the codec refused (see codec.stats for the kind)
    rows: int = 0              # scalar/text rows sent to Rerun
    flushes: int = 0
    send_errors: int = 0       # send_columns calls that raised (logged, never fatal)
    log_lines: int = 0         # TextLog lines written
    log_suppressed: int = 0    # TextLog lines dropped by the global rate cap (summarised)
    recv_errors: int = 0       # bus.recv() raised (logged, the loop goes on)
    by_message: dict[str, int] = field(default_factory=dict)   # decoded frames per message

    def as_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "by_message"}
        d["by_message"] = dict(self.by_message)
        return d



class TelemetryLogger(can.Listener):
    """Decode frames and log them to a Rerun RecordingStream in batches (no bus, no thread).

    on_message_received(msg) (alias ingest) for every frame, flush() a few times a second (else every
    `max_buffer_rows` buffered samples), stop() (alias close) at the end; all from one thread.
    """

    def __init__(self, rec, *, db=None, codec: Codec | None = None, track_hz: float = 1.0,
                 timeout_factor: float = 5.0, event_window_s: float = 1.0, max_log_per_s: int = 50,
                 max_buffer_rows: int = 200_000, log_static: bool = True):
        self.rec = rec
        self.codec = codec or Codec(db, on_event=self._on_codec_event)
        if codec is not None:
            prev = codec.on_event
            codec.on_event = (lambda ev: (self._on_codec_event(ev), prev(ev))) if prev else self._on_codec_event
        self.stats = TelemetryStats()
        self.timeout_factor = timeout_factor
        self.max_buffer_rows = max_buffer_rows
        self._buffered = 0
        db = self.codec.db
        self._msgs = {m.name: m for m in db.messages}
        # /can groups: one buffer per message, values = the decoded dicts
        self._can: dict[str, _Series] = {}
        self._can_sigs: dict[str, list[str]] = {}
        for m in sorted(db.messages, key=lambda m: m.frame_id):
            self._can[m.name] = _Series(f"/can/{m.name}")
            self._can_sigs[m.name] = [s.name for s in m.signals]
        self._series: dict[str, _Series] = {}
        self._faults = _RateLimitedLog(self._s("/log/faults"), event_window_s, max_log_per_s)
        self._events = _RateLimitedLog(self._s("/log/events"), event_window_s, max_log_per_s)
        # time state
        self.sim: float = math.nan
        self._last_wall = 0.0    # latest frame timestamp
        self._last_mono = time.monotonic()
        self._last_flags: dict[tuple, Any] = {}
        #: message name -> derived view (rt/telemetry/derive.py), and the views' state
        self.views: dict[str, derive.View] = dict(derive.VIEWS)
        self.view_state = derive.new_state(db, track_hz)
        self._flag_specs = self._find_flag_signals(db)
        self._state_specs: dict[str, list[str]] = {}
        for mname, sname in _STATE_SIGNALS:
            if mname in self._msgs:
                self._state_specs.setdefault(mname, []).append(sname)
        if log_static:
            self._log_static()

    # ------------------------------------------------------------------ setup
    def _s(self, path: str) -> _Series:
        s = self._series.get(path)
        if s is None:
            s = self._series[path] = _Series(path)
        return s

    @staticmethod
    def _find_flag_signals(db) -> dict[str, list[tuple[str, frozenset]]]:
        out: dict[str, list[tuple[str, frozenset]]] = {}
        for m in db.messages:
            for s in m.signals:
                bad = set()
                if s.name in _FLAG_SIGNALS:
                    bad.add(1)
                for v, label in (s.choices or {}).items():
                    if str(label) in _BAD_LABELS:
                        bad.add(int(v))
                if bad:
                    out.setdefault(m.name, []).append((s.name, frozenset(bad)))
        return out

    def _log_static(self) -> None:
        """SeriesLines names (with units) for every scalar entity, logged once as static data."""
        import rerun as rr
        for m in self._msgs.values():
            for s in m.signals:
                unit = f" [{s.unit}]" if s.unit else ""
                self._static(f"/can/{m.name}/{s.name}", rr.SeriesLines(names=[f"{m.name}.{s.name}{unit}"]))
        for path, name in (("/stats/frames", "frames rx"), ("/stats/decoded", "frames decoded"),
                           ("/stats/errors", "undecodable")):
            self._static(path, rr.SeriesLines(names=[name]))
        for path, arch in derive.static_archetypes():
            self._static(path, arch)

    def _static(self, path: str, arch) -> None:
        try:
            self.rec.log(path, arch, static=True)
        except Exception:  # noqa: BLE001 - styling only
            LOG.exception("static log of %s failed", path)

    # ------------------------------------------------------------------ events
    def _on_codec_event(self, ev: CodecEvent) -> None:
        w = ev.timestamp if ev.timestamp and math.isfinite(ev.timestamp) and 1e8 < ev.timestamp < 1e10 \
            else (self._last_wall or time.time())
        # unknown/extended IDs and bad frame types aggregate per kind (a flood of random IDs is one key)
        key = f"{ev.kind} {ev.message}" if ev.message else ev.kind
        if ev.signal and ev.kind in ("out_of_range", "nan"):
            key += f".{ev.signal}"
        self._faults.add(key, _EVENT_LEVEL.get(ev.kind, "WARN"), f"{ev.kind}: {ev.detail}", self.sim, w)

    # ------------------------------------------------------------------ ingest (the Listener)
    def on_message_received(self, msg: can.Message) -> None:
        """Decode one frame and buffer its samples. Never raises for bad frames."""
        st = self.stats
        st.frames += 1
        ts = msg.timestamp
        # a frame's own timestamp only when it is a plausible finite epoch time (inf/NaN would make Rerun
        # reject the whole chunk)
        wall = ts if ts and math.isfinite(ts) and 1e8 < ts < 1e10 else time.time()
        self._last_wall = wall
        self._last_mono = time.monotonic()
        d = self.codec.decode(msg)
        if d is None:
            st.undecodable += 1
            return
        name = d.name
        st.decoded += 1
        sig = d.signals
        fn = self.views.get(name)
        if fn is not None:
            try:
                fn(self, sig, wall)     # SimClock / Plant_Timing update self.sim first
            except Exception:  # noqa: BLE001 - a derived view must never stop the node
                LOG.exception("derived values of %s failed", name)
        self._can[name].add(self.sim, wall, sig)
        st.by_message[name] = st.by_message.get(name, 0) + 1
        self._buffered += 1
        if name in self._flag_specs:
            self._check_flags(name, sig, d.channel, wall)
        if name in self._state_specs:
            self._check_states(name, sig, d.channel, wall)
        if self._buffered >= self.max_buffer_rows:
            self.flush()

    ingest = on_message_received

    def on_error(self, exc: Exception) -> None:
        """The bus failed to deliver a frame: counted (stats.recv_errors) and logged, never fatal."""
        self.stats.recv_errors += 1
        LOG.error("bus recv failed", exc_info=exc)

    # ------------------------------------------------------------------ for the derived views
    def emit(self, path: str, wall: float, value: Any) -> None:
        """Buffer one sample of entity `path` at the current sim time."""
        s = self._series[path] if path in self._series else self._s(path)
        s.add(self.sim, wall, value)
        self._buffered += 1

    def emit_at(self, path: str, sim: float, wall: float, value: Any) -> None:
        """Buffer one sample of entity `path` at sim time `sim` (data that does not come as frames: the
        nodes' timing reports)."""
        s = self._series[path] if path in self._series else self._s(path)
        s.add(sim, wall, value)
        self._buffered += 1

    def log_event_at(self, key: str, level: str, text: str, sim: float, wall: float) -> None:
        """A /log/events line at a given sim time (events that do not come as frames, e.g. the plant's side
        file of live changes)."""
        self._events.add(key, level, text, sim, wall)

    def log_fault(self, key: str, level: str, text: str, wall: float) -> None:
        """A /log/faults line (rate-limited per `key`)."""
        self._faults.add(key, level, text, self.sim, wall)

    def _check_flags(self, name: str, sig: dict, channel, wall: float) -> None:
        for sname, bad in self._flag_specs[name]:
            v = sig[sname]
            key = (name, sname, channel)
            was = self._last_flags.get(key)
            self._last_flags[key] = v
            now_bad, was_bad = v in bad, (was in bad) if was is not None else False
            if now_bad == was_bad:
                continue
            label = self.codec.choice_name(name, sname, v) or str(v)
            if now_bad:
                self._faults.add(f"{name}.{sname} raised", "ERROR", f"{name}.{sname} = {label} (raised)",
                                 self.sim, wall)
            else:
                self._faults.add(f"{name}.{sname} cleared", "INFO", f"{name}.{sname} = {label} (cleared)",
                                 self.sim, wall)

    def _check_states(self, name: str, sig: dict, channel, wall: float) -> None:
        for sname in self._state_specs[name]:
            v = sig[sname]
            key = (name, sname, channel)
            was = self._last_flags.get(key)
            self._last_flags[key] = v
            if was is None or was == v:
                continue
            a = self.codec.choice_name(name, sname, was) or str(was)
            b = self.codec.choice_name(name, sname, v) or str(v)
            self._events.add(f"{name}.{sname}", "INFO", f"{name}.{sname}: {a} -> {b}", self.sim, wall)

    # ------------------------------------------------------------------ flush
    def now_on_frame_clock(self) -> float:
        """The current time on the frames' timestamp clock (extrapolated from the latest frame)."""
        if not self._last_wall:
            return time.time()
        return self._last_wall + (time.monotonic() - self._last_mono)

    def flush(self, *, final: bool = False) -> None:
        """Send every buffered sample with send_columns; write rate-limit summaries; check timeouts."""
        import rerun as rr
        st = self.stats
        now = self.now_on_frame_clock()
        if self._last_wall and self.timeout_factor > 0 and not final:
            # not at the final flush: the bus going quiet when the run ends is no timeout of every message
            self.codec.check_timeouts(now, self.timeout_factor)
        if final:
            derive.finish(self, self._last_wall or now)
        self._faults.tick(self.sim, now, force=final)
        self._events.tick(self.sim, now, force=final)
        st.log_lines = self._faults.written + self._events.written
        st.log_suppressed = self._faults.suppressed + self._events.suppressed
        for name, ser in self._can.items():
            if not ser.vals:
                continue
            sim, wall, rows = ser.take()
            n = len(rows)
            sigs = self._can_sigs[name]
            cols = {sg: np.fromiter((r[sg] for r in rows), dtype=np.float64, count=n) for sg in sigs}
            for idx, sel in _index_splits(sim, wall):
                for sg, arr in cols.items():
                    self._send(f"{ser.path}/{sg}", idx, rr.Scalars.columns(scalars=arr if sel is None else arr[sel]))
            st.rows += n * len(sigs)
        for path, ser in self._series.items():
            if not ser.vals:
                continue
            sim, wall, vals = ser.take()
            n = len(vals)
            for idx, sel in _index_splits(sim, wall):
                v = vals if sel is None else [x for x, keep in zip(vals, sel) if keep]
                if path.startswith("/log/"):
                    cols = rr.TextLog.columns(text=[t for t, _ in v], level=[lv for _, lv in v])
                else:
                    cols = derive.columns(path, v)
                self._send(path, idx, cols)
            st.rows += n
        w = np.array([now])
        idx = [rr.TimeColumn(WALL, timestamp=w)]
        for path, v in (("/stats/frames", st.frames), ("/stats/decoded", st.decoded),
                        ("/stats/errors", st.undecodable)):
            self._send(path, idx, rr.Scalars.columns(scalars=np.array([float(v)])))
        self._buffered = 0
        st.flushes += 1

    def _send(self, path, indexes, columns) -> None:
        try:
            self.rec.send_columns(path, indexes=indexes, columns=columns)
        except Exception:  # noqa: BLE001 - a bad batch must not kill the node
            self.stats.send_errors += 1
            LOG.exception("send_columns(%s) failed", path)

    def stop(self) -> None:
        """Final flush (summaries of pending rate-limited events included)."""
        self.flush(final=True)

    close = stop
