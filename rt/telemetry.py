"""Telemetry node: listen to a CAN bus like a logger, decode every frame with the DBC files, log to Rerun.

The node never talks on the bus, so it cannot slow the real-time loop down, and it works the same on
the bench's own buses (`zenoh:`, `virtual:`) and on a real CAN segment with external ECUs.

    rec = rr.RecordingStream("beips", recording_id=uuid4())
    rec.set_sinks(rr.FileSink("telemetry.rrd"))          # or see open_sinks()
    node = TelemetryNode("zenoh:bench", rec)             # or an open python-can bus
    node.start()                                         # background listener thread
    ...
    node.stop()                                          # final flush; then rec.flush(); rec.disconnect()

Data path (one thread, no locks): ``bus.recv()`` -> ``Codec.decode`` (never raises; every error is
counted and reported as a CodecEvent) -> per-entity column buffers -> ``rec.send_columns`` every
``1/flush_hz`` seconds (default 4 Hz), so the Rerun SDK sees a few large chunks instead of one call per
sample.

Timelines
---------
``sim_time`` (duration, s): SimClock.SimTime of the latest SimClock frame; every frame after it gets that
time until the next SimClock. Without any SimClock on the bus, Plant_Timing.StepCount (24 bits, unwrapped)
times the SimClock cycle time from the DBC (the plant step) is used instead. Frames that arrive before
the first clock of either kind have no sim_time (they are on wall_time only).
``wall_time`` (timestamp): the frame's receive timestamp (python-can ``Message.timestamp``; time.time() if
the frame carries none).

Entity layout
-------------
``/can/<Message>/<Signal>``     every decoded signal of every decoded frame, physical DBC units
                                 (one sample per frame, Counter and CRC included)
``/power/<x>``                   kW: battery = Vbatt*Ibatt (positive = discharge); conv1/conv2 =
                                 Conv{1,2}_Status.Power (positive = boost, battery to bus); drive1/drive2 =
                                 Drv{1,2}_Status.Idc * DcBus_Status.Vdc; hotel = Hotel_Status.AcLoad (AC side);
                                 charger = Chg_Status.ShorePower (drawn from shore); losses = battery +
                                 charger - drive1 - drive2 - hotel (everything not delivered to a load,
                                 computed at each DcBus_Status frame from the latest values)
``/battery/{soc,voltage,current,temperature}``  soc in % (SOC * 100), V, A (positive = discharge), degC
``/dcbus/{voltage,voltage_ref,converters_active}``
``/drive{1,2}/{speed_rpm,speed_ref_rpm,torque,id,iq,id_ref,iq_ref}``   rpm, Nm, A
``/thruster{1,2}/{azimuth_ref,azimuth_act,thrust}``   deg (ref from Helm_Cmd, act from Thr_Status), kN
``/vessel/{speed,heading,phase}``  m/s, deg, phase code (0 BERTH, 1 MANOEUVRING, 2 TRANSIT, 3 UNKNOWN)
``/vessel/track``                LineStrips2D in the local frame x = east [m], y = north [m]: one segment
                                 per ``1/track_hz`` s (default 1 s) of sim time, each starting at the
                                 previous segment's last point; the blueprint shows all segments
                                 (infinite visible time range), so the whole track accumulates
``/vessel/position``             Points2D, current position (same rate)
``/timing/{exec_last_us,exec_max_us,overruns,lag_ms}``  Plant_Timing; lag_ms = how far sim time lags
                                 wall time since the first clock (lateness of a real-time run; for a
                                 lockstep run it shows the speed-up/slow-down against real time)
``/log/faults``                  TextLog: codec events (bad CRC, wrong DLC, unknown IDs, counter errors,
                                 timeouts, out-of-range values, ...), PLANT's receive-side fault counter
                                 increments (Plant_Faults), fault/timeout/overrun flags raised or
                                 cleared (any signal named Fault/CmdTimeout/Overrun or with a FAULT
                                 value label). Rate-limited per key (first one immediately, then one
                                 summary line per ``event_window_s``) and capped globally.
``/log/events``                  TextLog: state changes (vessel phase, charger mode, contactor state).
``/stats/{frames,decoded,errors}``  cumulative node counters, wall_time only, at each flush.

``TelemetryNode.stats`` (dict) counts frames, decoded frames, undecodable frames (all codec error
kinds are in ``node.codec.stats``), logged rows, flushes and log entries suppressed by the rate limit.
"""
from __future__ import annotations

import logging
import math
import os
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from rt.codec import Codec, CodecEvent

LOG = logging.getLogger(__name__)

APP_ID = "beips"
SIM = "sim_time"
WALL = "wall_time"

#: codec event kinds -> TextLog level
_EVENT_LEVEL = {
    "error_frame": "ERROR", "remote_frame": "WARN", "fd_frame": "WARN", "extended_id": "WARN",
    "unknown_id": "WARN", "wrong_dlc": "ERROR", "bad_crc": "ERROR", "decode_error": "ERROR",
    "counter_repeated": "WARN", "counter_skipped": "WARN", "counter_stale": "WARN",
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


def analytics_off_env(env: dict[str, str] | None = None) -> dict[str, str]:
    """Environment for Rerun processes with analytics off.

    Rerun's analytics (re_analytics) are disabled when it detects CI (env ``CI`` set) unless
    ``FORCE_RERUN_ANALYTICS`` is set; there is no dedicated opt-out variable, and the persistent opt-out
    (``rerun analytics disable``) writes to HOME, which we never do. Set ``BEIPS_RERUN_ANALYTICS=1`` to
    leave Rerun's own default alone.
    """
    env = dict(os.environ if env is None else env)
    if env.get("BEIPS_RERUN_ANALYTICS") != "1":
        env.setdefault("CI", "true")
        env.pop("FORCE_RERUN_ANALYTICS", None)
    return env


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


class TelemetryLogger:
    """Decode frames and log them to a Rerun RecordingStream in batches (no bus, no thread).

    ingest(msg) for every frame (from one thread), flush() a few times a second, close() at the end.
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
        self.track_dt = 1.0 / track_hz if track_hz > 0 else math.inf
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
        self._track = self._s("/vessel/track")
        self._position = self._s("/vessel/position")
        # time state
        self.sim: float = math.nan
        self._have_clock = False
        self._clock_dt = self._sim_clock_period(db)
        self._timing_last_step: int | None = None
        self._timing_steps = 0
        self._sim0 = None        # (sim, wall) at the first clock, for lag_ms
        self._last_wall = 0.0    # latest frame timestamp
        self._last_mono = time.monotonic()
        # derived-value state
        self._vdc: float | None = None
        self._p: dict[str, float] = {}
        self._track_pts: list[tuple[float, float]] = []
        self._track_last: tuple[float, float] | None = None
        self._track_t0: float | None = None
        self._last_flags: dict[tuple, Any] = {}
        self._plant_faults_last: dict[str, int] | None = None
        self._derive: dict[str, Callable] = {
            "SimClock": self._d_simclock, "Batt_Status": self._d_batt, "DcBus_Status": self._d_dcbus,
            "Conv_Cmd": self._d_convcmd, "Conv1_Status": self._d_conv1, "Conv2_Status": self._d_conv2,
            "Drv1_Status": self._d_drv1, "Drv2_Status": self._d_drv2, "Drv1_Cmd": self._d_drv1cmd,
            "Drv2_Cmd": self._d_drv2cmd, "Helm_Cmd": self._d_helm, "Thr_Status": self._d_thr,
            "Hotel_Status": self._d_hotel, "Chg_Status": self._d_chg, "Vessel_Status": self._d_vessel,
            "Plant_Timing": self._d_timing, "Plant_Faults": self._d_plant_faults,
        }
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
    def _sim_clock_period(db) -> float:
        try:
            ct = db.get_message_by_name("SimClock").cycle_time
            return ct / 1000.0 if ct else 0.01
        except KeyError:
            return 0.01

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
        named = {
            "/power/battery": "battery [kW]", "/power/conv1": "conv 1 [kW]", "/power/conv2": "conv 2 [kW]",
            "/power/drive1": "drive 1 [kW]", "/power/drive2": "drive 2 [kW]", "/power/hotel": "hotel [kW]",
            "/power/charger": "charger (shore) [kW]", "/power/losses": "losses [kW]",
            "/battery/soc": "SOC [%]", "/battery/voltage": "Vbatt [V]", "/battery/current": "Ibatt [A]",
            "/battery/temperature": "T batt [degC]",
            "/dcbus/voltage": "Vdc [V]", "/dcbus/voltage_ref": "Vdc ref [V]",
            "/dcbus/converters_active": "converters active",
            "/vessel/speed": "speed through water [m/s]", "/vessel/heading": "heading [deg]",
            "/vessel/phase": "phase (0 berth, 1 manoeuvring, 2 transit)",
            "/timing/exec_last_us": "step exec last [us]", "/timing/exec_max_us": "step exec max [us]",
            "/timing/overruns": "overruns", "/timing/lag_ms": "sim lag behind wall [ms]",
            "/stats/frames": "frames rx", "/stats/decoded": "frames decoded", "/stats/errors": "undecodable",
        }
        for i in (1, 2):
            named.update({
                f"/drive{i}/speed_rpm": f"drive {i} speed [rpm]", f"/drive{i}/speed_ref_rpm": f"drive {i} speed ref [rpm]",
                f"/drive{i}/torque": f"drive {i} torque [Nm]", f"/drive{i}/id": f"drive {i} id [A]",
                f"/drive{i}/iq": f"drive {i} iq [A]", f"/drive{i}/id_ref": f"drive {i} id ref [A]",
                f"/drive{i}/iq_ref": f"drive {i} iq ref [A]",
                f"/thruster{i}/azimuth_ref": f"azimuth {i} ref [deg]",
                f"/thruster{i}/azimuth_act": f"azimuth {i} act [deg]", f"/thruster{i}/thrust": f"thrust {i} [kN]",
            })
        for path, name in named.items():
            self._static(path, rr.SeriesLines(names=[name]))
        # styling only: static *positions* would shadow the temporal ones
        self._static("/vessel/track", rr.LineStrips2D.from_fields(colors=[[40, 120, 220]], radii=[-1.5]))
        self._static("/vessel/position", rr.Points2D.from_fields(colors=[[230, 60, 40]], radii=[-5.0]))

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

    # ------------------------------------------------------------------ ingest
    def ingest(self, msg) -> None:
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
        fn = self._derive.get(name)
        if fn is not None:
            try:
                fn(sig, wall)       # SimClock / Plant_Timing update self.sim first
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

    def _emit(self, path: str, wall: float, value: float) -> None:
        s = self._series[path] if path in self._series else self._s(path)
        s.add(self.sim, wall, value)
        self._buffered += 1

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

    # ------------------------------------------------------------------ derived views
    def _d_simclock(self, s, w):
        self.sim = float(s["SimTime"])
        self._have_clock = True
        if self._sim0 is None:
            self._sim0 = (self.sim, w)

    def _d_timing(self, s, w):
        if not self._have_clock:            # fallback clock: unwrapped 24-bit step counter x step period
            step = int(s["StepCount"])
            if self._timing_last_step is not None:
                self._timing_steps += (step - self._timing_last_step) % (1 << 24)
            else:
                self._timing_steps = step
            self._timing_last_step = step
            self.sim = self._timing_steps * self._clock_dt
            if self._sim0 is None:
                self._sim0 = (self.sim, w)
        self._emit("/timing/exec_last_us", w, s["ExecLast"])
        self._emit("/timing/exec_max_us", w, s["ExecMax"])
        self._emit("/timing/overruns", w, s["Overruns"])
        if self._sim0 is not None:
            self._emit("/timing/lag_ms", w, ((w - self._sim0[1]) - (self.sim - self._sim0[0])) * 1e3)

    def _d_batt(self, s, w):
        p = s["Vbatt"] * s["Ibatt"] / 1e3
        self._p["battery"] = p
        self._emit("/power/battery", w, p)
        self._emit("/battery/soc", w, s["SOC"] * 100.0)
        self._emit("/battery/voltage", w, s["Vbatt"])
        self._emit("/battery/current", w, s["Ibatt"])
        self._emit("/battery/temperature", w, s["Temp"])

    def _d_dcbus(self, s, w):
        self._vdc = s["Vdc"]
        self._emit("/dcbus/voltage", w, s["Vdc"])
        self._emit("/dcbus/converters_active", w, s["ConvActive"])
        p = self._p
        if "battery" in p and "drive1" in p and "drive2" in p:
            loss = (p["battery"] + p.get("charger", 0.0) - p["drive1"] - p["drive2"] - p.get("hotel", 0.0))
            self._emit("/power/losses", w, loss)

    def _d_convcmd(self, s, w):
        self._emit("/dcbus/voltage_ref", w, s["VdcRef"])

    def _d_conv1(self, s, w):
        self._p["conv1"] = s["Power"]
        self._emit("/power/conv1", w, s["Power"])

    def _d_conv2(self, s, w):
        self._p["conv2"] = s["Power"]
        self._emit("/power/conv2", w, s["Power"])

    def _drv(self, i, s, w):
        self._emit(f"/drive{i}/speed_rpm", w, s["Speed"])
        self._emit(f"/drive{i}/torque", w, s["Torque"])
        self._emit(f"/drive{i}/id", w, s["Id"])
        self._emit(f"/drive{i}/iq", w, s["Iq"])
        if self._vdc is not None:
            p = s["Idc"] * self._vdc / 1e3
            self._p[f"drive{i}"] = p
            self._emit(f"/power/drive{i}", w, p)

    def _d_drv1(self, s, w):
        self._drv(1, s, w)

    def _d_drv2(self, s, w):
        self._drv(2, s, w)

    def _d_drv1cmd(self, s, w):
        self._emit("/drive1/id_ref", w, s["IdRef"])
        self._emit("/drive1/iq_ref", w, s["IqRef"])

    def _d_drv2cmd(self, s, w):
        self._emit("/drive2/id_ref", w, s["IdRef"])
        self._emit("/drive2/iq_ref", w, s["IqRef"])

    def _d_helm(self, s, w):
        self._emit("/thruster1/azimuth_ref", w, s["Az1Ref"])
        self._emit("/thruster2/azimuth_ref", w, s["Az2Ref"])
        self._emit("/drive1/speed_ref_rpm", w, s["Drv1SpeedRef"])
        self._emit("/drive2/speed_ref_rpm", w, s["Drv2SpeedRef"])

    def _d_thr(self, s, w):
        self._emit("/thruster1/azimuth_act", w, s["Az1Act"])
        self._emit("/thruster2/azimuth_act", w, s["Az2Act"])
        self._emit("/thruster1/thrust", w, s["Thrust1"])
        self._emit("/thruster2/thrust", w, s["Thrust2"])

    def _d_hotel(self, s, w):
        self._p["hotel"] = s["AcLoad"]
        self._emit("/power/hotel", w, s["AcLoad"])

    def _d_chg(self, s, w):
        self._p["charger"] = s["ShorePower"]
        self._emit("/power/charger", w, s["ShorePower"])

    def _d_vessel(self, s, w):
        self._emit("/vessel/speed", w, s["SpeedThroughWater"])
        self._emit("/vessel/heading", w, s["Heading"])
        self._emit("/vessel/phase", w, s["Phase"])
        if self.track_dt == math.inf:       # track disabled (track_hz <= 0)
            return
        pt = (float(s["PosEast"]), float(s["PosNorth"]))
        self._track_pts.append(pt)
        t = self.sim if not math.isnan(self.sim) else w
        if self._track_t0 is None:
            self._track_t0 = t
        if t - self._track_t0 >= self.track_dt or t < self._track_t0:
            self._emit_track(w)
            self._track_t0 = t

    def _emit_track(self, w):
        if not self._track_pts:
            return
        seg = ([self._track_last] if self._track_last is not None else []) + self._track_pts
        self._track_last = self._track_pts[-1]
        self._track_pts = []
        self._track.add(self.sim, w, seg)
        self._position.add(self.sim, w, seg[-1])
        self._buffered += 2

    def _d_plant_faults(self, s, w):
        cur = {k: int(s[k]) for k in ("Timeouts", "CrcErrors", "CounterErrors", "DlcErrors", "UnknownIds")}
        last = self._plant_faults_last
        self._plant_faults_last = cur
        if last is None:
            if any(cur.values()):
                self._faults.add("plant_faults", "WARN", "PLANT receive-side counters at start: "
                                 + ", ".join(f"{k} {v}" for k, v in cur.items() if v), self.sim, w)
            return
        for k, v in cur.items():
            dv = (v - last[k]) % 4096
            if dv:
                self._faults.add(f"plant_faults.{k}", "WARN", f"PLANT saw {dv} new {k} (counter {v})", self.sim, w)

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
        if self._last_wall and self.timeout_factor > 0:
            self.codec.check_timeouts(now, self.timeout_factor)
        if final:
            self._emit_track(self._last_wall or now)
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
                elif path == "/vessel/track":
                    cols = rr.LineStrips2D.columns(strips=v)
                elif path == "/vessel/position":
                    cols = rr.Points2D.columns(positions=v)
                else:
                    cols = rr.Scalars.columns(scalars=np.asarray(v, dtype=np.float64))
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

    def close(self) -> None:
        """Final flush (summaries of pending rate-limited events included)."""
        self.flush(final=True)


# ---------------------------------------------------------------------------------------------------
class TelemetryNode:
    """A bus listener thread feeding a TelemetryLogger, flushing every 1/flush_hz seconds.

    bus:  a bus URL (opened with rt.busurl.open_bus and shut down by the node) or an open python-can bus
          (left open). rec: a rerun RecordingStream with its sinks set. Other keywords go to
          TelemetryLogger.
    """

    def __init__(self, bus, rec, *, flush_hz: float = 4.0, send_blueprint: bool = True, **kw):
        if isinstance(bus, str):
            from rt.busurl import open_bus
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
            from rt.blueprint import default_blueprint
            rec.send_blueprint(default_blueprint(self.logger.codec.db))
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._closed = False
        self.error: BaseException | None = None

    @property
    def stats(self) -> dict:
        """Node counters plus the codec's error counts (`codec` sub-dict)."""
        d = self.logger.stats.as_dict()
        c = self.codec.stats
        d["codec"] = {k: getattr(c, k) for k in ("rx_frames", "rx_decoded", "rx_ok", *UNDECODABLE,
                                                  "counter_repeated", "counter_skipped", "counter_stale",
                                                  "frames_lost", "out_of_range", "nan", "timeout")}
        d["errors"] = sum(d["codec"][k] for k in UNDECODABLE)
        return d

    def run(self) -> None:
        """The listener loop (blocking) until stop(). Decodes, buffers, flushes on time."""
        lg = self.logger
        bus = self.bus
        recv = bus.recv
        period = self.flush_period
        next_flush = time.monotonic() + period
        stop = self._stop
        try:
            while not stop.is_set():
                timeout = next_flush - time.monotonic()
                if timeout > 0:
                    try:
                        msg = recv(timeout=min(timeout, 0.1))
                    except Exception:  # noqa: BLE001 - a flaky bus must not kill telemetry
                        lg.stats.recv_errors += 1
                        LOG.exception("bus recv failed")
                        stop.wait(0.05)
                        msg = None
                    if msg is not None:
                        lg.ingest(msg)
                    # drain without checking the clock for every frame
                    if msg is not None and time.monotonic() < next_flush:
                        continue
                now = time.monotonic()
                if now >= next_flush:
                    lg.flush()
                    next_flush = max(next_flush + period, now + 0.2 * period)
        except BaseException as exc:  # pragma: no cover - reported by stop()
            self.error = exc
            LOG.exception("telemetry loop died")
            raise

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
            self.logger.ingest(msg)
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
        self.logger.close()
        if self._own_bus:
            try:
                self.bus.shutdown()
            except Exception:  # noqa: BLE001
                LOG.exception("bus shutdown failed")
        self._closed = True
        return self.stats


# ---------------------------------------------------------------------------------------------------
def new_recording(application_id: str = APP_ID, recording_id: str | None = None):
    """A non-global RecordingStream (several can live in one process)."""
    import uuid

    import rerun as rr
    return rr.RecordingStream(application_id, recording_id=recording_id or str(uuid.uuid4()),
                              make_default=False, make_thread_default=False)


def rerun_executable() -> str:
    """Path of the `rerun` binary shipped with rerun-sdk (the `rerun_cli` package).

    Not the `.venv/bin/rerun` entry-point script: that is a Python wrapper running the binary as its
    child, so terminating it would orphan the real server (and its listening sockets)."""
    import shutil
    from pathlib import Path
    env = os.environ.get("RERUN_CLI_PATH")
    if env and Path(env).exists():
        return env
    try:
        import rerun_cli
        p = Path(rerun_cli.__file__).with_name("rerun")
        if p.exists():
            return str(p)
    except ImportError:
        pass
    found = shutil.which("rerun")
    if not found:
        raise FileNotFoundError("the rerun CLI was not found (install rerun-sdk in this environment)")
    return found


# `rerun rrd optimize` speed on the 2-core reference machine: ~0.08 s per MB of .rrd (64 s for the 785 MiB
# of an LP1 `make run`); the budget allows three times that, and at least 60 s
OPTIMIZE_S_PER_MB = 0.25
OPTIMIZE_MIN_S = 60.0


def optimize_budget_s(path: str) -> float:
    """Seconds to allow `optimize_rrd(path)` (from the file's size now)."""
    try:
        mb = os.path.getsize(path) / 1e6
    except OSError:
        mb = 0.0
    return max(OPTIMIZE_MIN_S, OPTIMIZE_S_PER_MB * mb)


def optimize_rrd(path: str, timeout: float | None = None) -> None:
    """`rerun rrd optimize` in place: compact chunks and write a footer (manifest) for random access.
    The result goes to `<path>.optimizing` and replaces `path` only when complete; on failure, timeout
    (default optimize_budget_s) or interruption (KeyboardInterrupt, SystemExit) the child is killed,
    the partial file removed and `path` left as it was."""
    import subprocess
    tmp = f"{path}.optimizing"
    timeout = optimize_budget_s(path) if timeout is None else timeout
    p = subprocess.Popen([rerun_executable(), "rrd", "optimize", str(path), "-o", tmp], env=analytics_off_env(),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _, err = p.communicate(timeout=timeout)
        if p.returncode != 0:
            raise RuntimeError(f"rerun rrd optimize failed ({p.returncode}): {err.strip()[-500:]}")
    except BaseException:
        p.kill()
        p.wait()
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    finally:
        for f in (p.stdout, p.stderr):
            f.close()
    os.replace(tmp, path)


def _die_with_parent() -> None:  # runs in the rerun child between fork and exec
    """PR_SET_PDEATHSIG(SIGTERM): a SIGKILLed node leaves no `rerun --serve-web` behind."""
    try:
        import ctypes
        import signal
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)
    except Exception:  # noqa: BLE001 - best effort (non-Linux)
        pass


def has_display(env: dict | None = None) -> bool:
    env = os.environ if env is None else env
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


def _wait_port(port: int, proc=None, timeout: float = 15.0) -> None:
    import socket
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"rerun exited with status {proc.returncode} before listening on {port}")
        with socket.socket() as s:
            s.settimeout(0.2)
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise TimeoutError(f"nothing listens on 127.0.0.1:{port} after {timeout:g} s")


@dataclass
class Sinks:
    """What open_sinks() set up: URLs to print and child processes to stop at the end."""
    save: str | None = None
    grpc_url: str | None = None       # where the recording is streamed (spawned viewer / server / --connect)
    web_url: str | None = None        # served web viewer, with ?url= pointing at the gRPC server
    procs: list = field(default_factory=list)
    messages: list[str] = field(default_factory=list)

    def close(self, timeout: float = 5.0) -> None:
        """Stop the `rerun --serve-web` child (a spawned desktop viewer is left to the user)."""
        for p, keep in self.procs:
            if keep or p.poll() is not None:
                continue
            p.terminate()
            try:
                p.wait(timeout)
            except Exception:  # noqa: BLE001
                p.kill()
                p.wait(timeout)


def open_sinks(rec, *, save: str | None = None, spawn: bool = False, connect: str | None = None,
               serve: bool = False, web_port: int = 9090, grpc_port: int = 9876, viewer_port: int = 9876,
               server_memory_limit: str = "1GiB", write_footer: bool = False, log_dir: str | None = None) -> Sinks:
    """Attach the requested sinks to `rec` (set_sinks replaces any previous sink).

    save:    FileSink (.rrd; valid after rec.flush() + rec.disconnect()). write_footer=False by default:
             the SDK keeps one manifest entry per chunk in memory until the footer is written, and the
             node writes ~flush_hz x (number of entities) chunks per second (about 800/s, ~1 kB each:
             +50 MB/min measured), so a footer costs memory without bound on long runs. A footerless .rrd
             is valid (`rerun rrd verify`, the viewer, RrdReader.stream()); optimize_rrd() compacts the
             chunks and adds the footer afterwards.
    connect: GrpcSink to a running viewer/server (``rerun+http://127.0.0.1:9876/proxy``).
    spawn:   start the desktop viewer (``rerun --bind 127.0.0.1 --port viewer_port``) if a display exists,
             else a clear message in Sinks.messages and no viewer.
    serve:   start ``rerun --serve-web --bind 127.0.0.1`` (web viewer on web_port, gRPC on grpc_port, both
             on 127.0.0.1 only - the SDK's in-process serve_web_viewer() binds 0.0.0.0 and has no bind
             argument in 0.41) and stream to it over gRPC.
    """
    import subprocess
    from urllib.parse import quote

    import rerun as rr
    out = Sinks()
    sinks = []
    env = analytics_off_env()
    if save:
        from pathlib import Path
        Path(save).parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(save), write_footer=write_footer))
        out.save = str(save)
    urls = []
    if connect:
        urls.append(connect)
    stdout = subprocess.DEVNULL
    if log_dir:
        from pathlib import Path
        Path(log_dir).mkdir(parents=True, exist_ok=True)
    if serve:
        argv = [rerun_executable(), "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(web_port),
                "--port", str(grpc_port), "--server-memory-limit", server_memory_limit]
        log = open(os.path.join(log_dir, "rerun-serve.log"), "ab") if log_dir else stdout
        p = subprocess.Popen(argv, env=env, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                             start_new_session=True, preexec_fn=_die_with_parent)
        out.procs.append((p, False))
        _wait_port(grpc_port, p)
        _wait_port(web_port, p)
        g = f"rerun+http://127.0.0.1:{grpc_port}/proxy"
        urls.append(g)
        out.web_url = f"http://127.0.0.1:{web_port}/?url={quote(g, safe='')}"
        out.messages.append(f"web viewer: {out.web_url}  (gRPC {g}; both on 127.0.0.1 only)")
    if spawn:
        if has_display(env):
            argv = [rerun_executable(), "--bind", "127.0.0.1", "--port", str(viewer_port),
                    "--expect-data-soon", "--hide-welcome-screen"]
            p = subprocess.Popen(argv, env={**env, "RERUN_APP_ONLY": "true"}, stdin=subprocess.DEVNULL,
                                 stdout=stdout, stderr=stdout, start_new_session=True)
            out.procs.append((p, True))
            _wait_port(viewer_port, p)
            urls.append(f"rerun+http://127.0.0.1:{viewer_port}/proxy")
            out.messages.append(f"spawned the Rerun viewer (pid {p.pid}) on 127.0.0.1:{viewer_port}")
        else:
            out.messages.append("no display (DISPLAY/WAYLAND_DISPLAY unset): not spawning the desktop viewer; "
                                "use --serve for the web viewer on 127.0.0.1, --save FILE.rrd, or "
                                "--connect URL to a viewer running elsewhere")
    for u in urls:
        sinks.append(rr.GrpcSink(u))
    out.grpc_url = urls[-1] if urls else None
    if sinks:
        rec.set_sinks(*sinks)
    return out
