"""Read a CAN log in the thesis DAQ layout (dbc/klitsa_daq.dbc) into signal series, counting what is wrong.

    log = read_daq_log("day.blf")          # candump .log, .blf, .asc, ... (python-can's LogReader)
    log.series["Eng1_Signals.Eng1_Speed"]  # (t [s, log time base], value [DBC unit]) numpy arrays
    log.health                             # counts: frames, unknown, wrong DLC, invalid values, gaps, ...

Nothing in a log raises but an unreadable file or one with no DAQ frame at all (DaqLogError, one line):
frames of other layouts are counted and skipped (a bench log also carries the HIL frames), frames with the
wrong length are counted, signals at their "not available" raw code or below their sensor-fault floor (the
DBC's SigRawNotAvailable / SigRawValidMin attributes) are counted and dropped, values outside the DBC
range counted and clamped to it, out-of-order timestamps are counted and sorted, gaps longer than GAP_CYCLES cycle times are counted
with their total length (the series is held across them). A gap longer than a berth (LOGGER_OFF_S) is the
logger switched off: the log is split into segments there (`log.segments`, the replay joins them without
the gap); a small piece cut off by such a gap (a frame stamped far outside the log) is dropped as a stray
timestamp and counted. An ASC file's timestamps are taken from its date header (absolute).
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import dbc
from rt.frames.database import cycle_time_s

EPOCH_MIN = 1e8         # timestamps above this are epoch seconds (1973 on), below relative ones
REQUIRED = ("Eng1_Signals", "Eng2_Signals", "Thrust1_Signals", "Thrust2_Signals")
GAP_CYCLES = 5          # assumption: five missed 10 Hz frames (0.5 s) make a gap worth reporting
LOGGER_OFF_S = 900.0    # s: a gap longer than the longest berth of the thesis profiles (Table 31: LP1 894 s) is
                        # the logger off, not a berth: a new segment
STRAY_FRACTION = 0.01   # a piece of the log with < 1 % of its frames ...
STRAY_MAX_S = 60.0      # ... lasting < 60 s, cut off by a logger-off gap, is a stray timestamp (assumption)
MAX_SPAN_S = 30 * 3600.0   # s of data one log may hold (a day and its margins; assumption: one day per log)


class DaqLogError(ValueError):
    """The log cannot be used at all; the message names the file and why."""


@dataclass
class MessageHealth:
    frames: int = 0
    wrong_dlc: int = 0
    out_of_order: int = 0
    stray: int = 0                                  # frames stamped far outside the log, dropped
    gaps: int = 0
    gap_s: float = 0.0
    longest_gap_s: float = 0.0
    invalid: dict = field(default_factory=dict)     # signal -> frames whose value was dropped
    out_of_range: dict = field(default_factory=dict)  # signal -> frames outside the DBC range (clamped)

    def as_dict(self) -> dict:
        return {"frames": self.frames, "wrong_dlc": self.wrong_dlc, "out_of_order": self.out_of_order,
                "stray": self.stray,
                "gaps": self.gaps, "gap_s": round(self.gap_s, 2), "longest_gap_s": round(self.longest_gap_s, 2),
                "invalid_values": dict(self.invalid), "out_of_range": dict(self.out_of_range)}


@dataclass
class DaqLog:
    path: Path
    t_first: float                          # first DAQ timestamp [s] (the log's time base: epoch or relative)
    t_last: float
    series: dict                            # signal name -> (t, value) numpy arrays, sorted by time
    messages: dict                          # message name -> MessageHealth
    other_frames: int = 0                   # frames of other layouts (e.g. the bench's HIL frames)
    error_frames: int = 0                   # error and remote frames
    other_ids: dict = field(default_factory=dict)    # id -> count (the most frequent are reported)
    notes: list = field(default_factory=list)
    segments: list = field(default_factory=list)     # [(t0, t1)] log time with data (split at logger-off gaps)
    stray_frames: int = 0

    @property
    def duration(self) -> float:
        return self.t_last - self.t_first

    def health(self) -> dict:
        top = sorted(self.other_ids.items(), key=lambda kv: (-kv[1], kv[0]))[:8]
        return {"file": str(self.path), "duration_s": round(self.duration, 2),
                "messages": {n: h.as_dict() for n, h in self.messages.items()},
                "other_layout_frames": self.other_frames, "error_or_remote_frames": self.error_frames,
                "other_ids": {f"0x{i:X}": n for i, n in top}, "notes": list(self.notes),
                "segments": [[round(a, 3), round(b, 3)] for a, b in self.segments], "stray_frames": self.stray_frames,
                "time_base": "epoch (UTC)" if self.t_first > EPOCH_MIN else "relative (s)"}


def daq_database():
    import cantools
    return cantools.database.load_file(str(dbc.DAQ), database_format="dbc")


def _limits(sig) -> tuple[int, int, float, float]:
    a = sig.dbc.attributes if sig.dbc else {}
    na = int(a["SigRawNotAvailable"].value) if "SigRawNotAvailable" in a else 0
    lo = int(a["SigRawValidMin"].value) if "SigRawValidMin" in a else 0
    mn = -np.inf if sig.minimum is None else float(sig.minimum)
    mx = np.inf if sig.maximum is None else float(sig.maximum)
    return na, lo, mn, mx


def _reader(path: Path):
    import can
    if not path.exists():
        raise DaqLogError(f"{path}: no such file")
    if path.is_dir():
        raise DaqLogError(f"{path}: is a directory, not a CAN log")
    if path.stat().st_size == 0:
        raise DaqLogError(f"{path}: the file is empty")
    kw = {"relative_timestamp": False} if path.suffix.lower() == ".asc" else {}   # honour the ASC date header
    try:
        return can.LogReader(str(path), **kw)
    except ValueError as exc:                  # python-can: unknown suffix
        raise DaqLogError(f"{path}: {exc} (a CAN log python-can reads: .log, .blf, .asc, .csv, .trc, .mf4)") from None
    except OSError as exc:
        raise DaqLogError(f"{path}: cannot open ({exc.strerror or exc})") from None
    except struct.error:
        raise DaqLogError(f"{path}: truncated or not a {path.suffix} file (its header is incomplete)") from None
    except Exception as exc:     # noqa: BLE001 - a reader that checks the header (BLF) raises its own error
        raise DaqLogError(f"{path}: unreadable as a CAN log ({type(exc).__name__}: {exc})") from None


class _Collect:
    """The frames of a log, per DAQ message in the order read, and the counts of what was wrong."""

    def __init__(self, db):
        self.by_id = {m.frame_id: m for m in db.messages}
        self.lim = {m.name: {s.name: _limits(s) for s in m.signals} for m in db.messages}
        self.rows: dict[str, list] = {m.name: [] for m in db.messages}
        self.health = {m.name: MessageHealth() for m in db.messages}
        self.other, self.errors, self.other_ids = 0, 0, {}

    def frame(self, msg) -> None:
        if msg.is_error_frame or msg.is_remote_frame:
            self.errors += 1
            return
        m = self.by_id.get(msg.arbitration_id) if not msg.is_extended_id else None
        if m is None:
            self.other += 1
            self.other_ids[msg.arbitration_id] = self.other_ids.get(msg.arbitration_id, 0) + 1
            return
        h = self.health[m.name]
        h.frames += 1
        if len(msg.data) != m.length:
            h.wrong_dlc += 1
            return
        raw = m.decode(bytes(msg.data), decode_choices=False, scaling=False)
        vals = {}
        for s in m.signals:
            na, lo, mn, mx = self.lim[m.name][s.name]
            r = raw[s.name]
            v = r * s.scale + s.offset
            if (na and r == na) or r < lo:
                h.invalid[s.name] = h.invalid.get(s.name, 0) + 1
                continue
            if not mn - 1e-9 <= v <= mx + 1e-9:
                h.out_of_range[s.name] = h.out_of_range.get(s.name, 0) + 1
                v = min(max(v, mn), mx)
            vals[s.name] = v
        self.rows[m.name].append((float(msg.timestamp), vals))


def read_daq_log(path: str | Path) -> DaqLog:
    """The log's DAQ signals as series, its defects counted (module docstring)."""
    path = Path(path)
    db = daq_database()
    col = _Collect(db)
    reader = _reader(path)
    try:
        for msg in reader:
            col.frame(msg)
    except Exception as exc:     # noqa: BLE001 - a damaged file: python-can raises what its parser meets
        raise DaqLogError(f"{path}: unreadable as a CAN log ({type(exc).__name__}: {exc})") from None
    finally:
        stop = getattr(reader, "stop", None)
        if stop:
            stop()
    _require(path, col)
    segments, stray, notes = _segments(col)
    series = _series(db, col, stray, notes)
    t_all = [series[s][0] for s in series]
    log = DaqLog(path, float(min(t[0] for t in t_all)), float(max(t[-1] for t in t_all)), series, col.health,
                 col.other, col.errors, col.other_ids, notes)
    log.segments = segments
    log.stray_frames = sum(len(v) for v in stray.values())
    span = sum(b - a for a, b in segments)
    if span > MAX_SPAN_S:
        raise DaqLogError(f"{path}: {span / 3600:.1f} h of DAQ data in one log (more than {MAX_SPAN_S / 3600:g} h); "
                          "replay one day per log")
    return log


def _require(path: Path, col: _Collect) -> None:
    """DaqLogError unless the log has DAQ frames and every message the replay needs."""
    rows, other, other_ids = col.rows, col.other, col.other_ids
    if not any(rows.values()):
        seen = ", ".join(f"0x{i:X}" for i, _ in sorted(other_ids.items(), key=lambda kv: -kv[1])[:5])
        raise DaqLogError(f"{path}: no frame of the DAQ layout (dbc/klitsa_daq.dbc)"
                          + (f"; {other} frames with other IDs ({seen})" if other else "; the log is empty"))
    for n in REQUIRED:
        h = col.health[n]
        if not rows[n]:
            why = (f"all {h.frames} had the wrong length - not the DAQ layout?" if h.frames and h.wrong_dlc == h.frames
                   else "none in the log")
            raise DaqLogError(f"{path}: the replay needs {', '.join(REQUIRED)}; {n} frames: {why}")


def _segments(col: _Collect) -> tuple[list, dict, list]:
    """(segments [(t0, t1)] of log time with data, stray frame times per message, notes). A gap longer
    than LOGGER_OFF_S between DAQ frames starts a new segment (the logger was off); a segment holding less
    than STRAY_FRACTION of the frames and shorter than STRAY_MAX_S is a stray timestamp: dropped, counted."""
    t = np.sort(np.concatenate([np.array([r[0] for r in rs]) for rs in col.rows.values() if rs]))
    cut = np.flatnonzero(np.diff(t) > LOGGER_OFF_S)
    bounds = list(zip(np.r_[0, cut + 1], np.r_[cut + 1, len(t)]))
    keep, stray_spans, notes = [], [], []
    for a, b in bounds:
        if (b - a) < STRAY_FRACTION * len(t) and t[b - 1] - t[a] < STRAY_MAX_S:
            stray_spans.append((t[a], t[b - 1]))
        else:
            keep.append((float(t[a]), float(t[b - 1])))
    if not keep:                                  # nothing big enough: keep the largest piece
        a, b = max(bounds, key=lambda ab: ab[1] - ab[0])
        keep = [(float(t[a]), float(t[b - 1]))]
        stray_spans = [(t[x], t[y - 1]) for x, y in bounds if (x, y) != (a, b)]
    stray = {}
    for name, rs in col.rows.items():
        out = [r for r in rs if any(lo <= r[0] <= hi for lo, hi in stray_spans)]
        if out:
            stray[name] = out
    n_stray = sum(len(v) for v in stray.values())
    if n_stray:
        ref = keep[0][0]
        where = ", ".join(f"{x - ref:+.3g} s" for x, _ in stray_spans[:3])
        notes.append(f"{n_stray} frame(s) stamped far outside the log ({where} from its start) dropped as stray "
                     "timestamps")
    for (a0, a1), (b0, b1) in zip(keep, keep[1:]):
        notes.append(f"logger off for {(b0 - a1) / 3600:.2f} h (no DAQ frame from {a1 - keep[0][0]:.1f} s to "
                     f"{b0 - keep[0][0]:.1f} s): a new segment; the gap is not replayed")
    return keep, stray, notes


def _series(db, col: _Collect, stray: dict, notes: list) -> dict:
    """Per signal (t, value) arrays sorted by time, without the stray frames; out-of-order and gap counts."""
    series = {}
    for name, rs in col.rows.items():
        if stray.get(name):
            drop = {id(r) for r in stray[name]}
            rs = [r for r in rs if id(r) not in drop]
        h = col.health[name]
        h.stray = len(stray.get(name, ()))
        if not rs:
            notes.append(f"no {name} frames")
            continue
        ts = np.array([r[0] for r in rs])
        h.out_of_order = int(np.sum(ts[1:] < np.maximum.accumulate(ts)[:-1])) if len(ts) > 1 else 0
        rs = [rs[i] for i in np.argsort(ts, kind="stable")]     # stable: equal times keep the log's order
        ts = np.array([r[0] for r in rs])
        cyc = cycle_time_s(db.get_message_by_name(name))
        d = np.diff(ts)
        big = d > GAP_CYCLES * cyc if cyc else np.zeros(len(d), dtype=bool)
        h.gaps, h.gap_s = int(big.sum()), float(d[big].sum())
        h.longest_gap_s = float(d.max()) if len(d) else 0.0
        for s in db.get_message_by_name(name).signals:
            pts = [(r[0], r[1][s.name]) for r in rs if s.name in r[1]]
            if pts:
                series[f"{name}.{s.name}"] = (np.array([p[0] for p in pts]), np.array([p[1] for p in pts], dtype=float))
    return series
