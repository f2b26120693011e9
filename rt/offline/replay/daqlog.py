"""Read a CAN log in the thesis DAQ layout (dbc/klitsa_daq.dbc) into signal series, counting what is wrong.

    log = read_daq_log("day.blf")          # candump .log, .blf, .asc, ... (python-can's LogReader)
    log.series["Eng1_Signals.Eng1_Speed"]  # (t [s, log time base], value [DBC unit]) numpy arrays
    log.health                             # counts: frames, unknown, wrong DLC, invalid values, gaps, ...

Nothing in a log raises but an unreadable file or one with no DAQ frame at all (DaqLogError, one line):
frames of other layouts are counted and skipped (a bench log also carries the HIL frames), frames with the
wrong length are counted, signals at their "not available" raw code or below their sensor-fault floor (the
DBC's SigRawNotAvailable / SigRawValidMin attributes) are counted and dropped, values outside the DBC
range counted and clamped to it, out-of-order timestamps are counted and sorted, gaps longer than GAP_CYCLES cycle times are counted
with their total length (the series is held across them).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import dbc
from rt.frames.database import cycle_time_s

REQUIRED = ("Eng1_Signals", "Eng2_Signals", "Thrust1_Signals", "Thrust2_Signals")
GAP_CYCLES = 5          # assumption: five missed 10 Hz frames (0.5 s) make a gap worth reporting


class DaqLogError(ValueError):
    """The log cannot be used at all; the message names the file and why."""


@dataclass
class MessageHealth:
    frames: int = 0
    wrong_dlc: int = 0
    out_of_order: int = 0
    gaps: int = 0
    gap_s: float = 0.0
    longest_gap_s: float = 0.0
    invalid: dict = field(default_factory=dict)     # signal -> frames whose value was dropped
    out_of_range: dict = field(default_factory=dict)  # signal -> frames outside the DBC range (clamped)

    def as_dict(self) -> dict:
        return {"frames": self.frames, "wrong_dlc": self.wrong_dlc, "out_of_order": self.out_of_order,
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

    @property
    def duration(self) -> float:
        return self.t_last - self.t_first

    def health(self) -> dict:
        top = sorted(self.other_ids.items(), key=lambda kv: (-kv[1], kv[0]))[:8]
        return {"file": str(self.path), "duration_s": round(self.duration, 2),
                "messages": {n: h.as_dict() for n, h in self.messages.items()},
                "other_layout_frames": self.other_frames, "error_or_remote_frames": self.error_frames,
                "other_ids": {f"0x{i:X}": n for i, n in top}, "notes": list(self.notes)}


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
    try:
        return can.LogReader(str(path))
    except ValueError as exc:                  # python-can: unknown suffix
        raise DaqLogError(f"{path}: {exc} (a CAN log python-can reads: .log, .blf, .asc, .csv, .trc, .mf4)") from None
    except OSError as exc:
        raise DaqLogError(f"{path}: cannot open ({exc.strerror or exc})") from None
    except Exception as exc:     # noqa: BLE001 - a reader that checks the header (BLF) raises its own error
        raise DaqLogError(f"{path}: unreadable as a CAN log ({type(exc).__name__}: {exc})") from None


def read_daq_log(path: str | Path) -> DaqLog:
    path = Path(path)
    db = daq_database()
    by_id = {m.frame_id: m for m in db.messages}
    lim = {m.name: {s.name: _limits(s) for s in m.signals} for m in db.messages}
    rows: dict[str, list] = {m.name: [] for m in db.messages}
    health = {m.name: MessageHealth() for m in db.messages}
    last_t: dict[str, float] = {}
    other, errors, other_ids = 0, 0, {}
    reader = _reader(path)
    try:
        for msg in reader:
            if msg.is_error_frame or msg.is_remote_frame:
                errors += 1
                continue
            m = by_id.get(msg.arbitration_id) if not msg.is_extended_id else None
            if m is None:
                other += 1
                other_ids[msg.arbitration_id] = other_ids.get(msg.arbitration_id, 0) + 1
                continue
            h = health[m.name]
            h.frames += 1
            if len(msg.data) != m.length:
                h.wrong_dlc += 1
                continue
            t = float(msg.timestamp)
            if m.name in last_t and t < last_t[m.name]:
                h.out_of_order += 1
            last_t[m.name] = max(t, last_t.get(m.name, t))
            raw = m.decode(bytes(msg.data), decode_choices=False, scaling=False)
            vals = {}
            for s in m.signals:
                na, lo, mn, mx = lim[m.name][s.name]
                r = raw[s.name]
                v = r * s.scale + s.offset
                if (na and r == na) or r < lo:
                    h.invalid[s.name] = h.invalid.get(s.name, 0) + 1
                    continue
                if not mn - 1e-9 <= v <= mx + 1e-9:
                    h.out_of_range[s.name] = h.out_of_range.get(s.name, 0) + 1
                    v = min(max(v, mn), mx)
                vals[s.name] = v
            rows[m.name].append((t, vals))
    except Exception as exc:     # noqa: BLE001 - a damaged file: python-can raises what its parser meets
        raise DaqLogError(f"{path}: unreadable as a CAN log ({type(exc).__name__}: {exc})") from None
    finally:
        stop = getattr(reader, "stop", None)
        if stop:
            stop()
    got = [n for n in rows if rows[n]]
    if not got:
        seen = ", ".join(f"0x{i:X}" for i, _ in sorted(other_ids.items(), key=lambda kv: -kv[1])[:5])
        raise DaqLogError(f"{path}: no frame of the DAQ layout (dbc/klitsa_daq.dbc)"
                          + (f"; {other} frames with other IDs ({seen})" if other else "; the log is empty"))
    for n in REQUIRED:
        h = health[n]
        if not rows[n]:
            why = (f"all {h.frames} had the wrong length - not the DAQ layout?" if h.frames and h.wrong_dlc == h.frames
                   else "none in the log")
            raise DaqLogError(f"{path}: the replay needs {', '.join(REQUIRED)}; {n} frames: {why}")
    series, notes = {}, []
    for name, rs in rows.items():
        if not rs:
            notes.append(f"no {name} frames")
            continue
        rs.sort(key=lambda r: r[0])                 # stable: equal times keep the log's order
        ts = np.array([r[0] for r in rs])
        cyc = cycle_time_s(db.get_message_by_name(name))
        d = np.diff(ts)
        big = d > GAP_CYCLES * cyc if cyc else np.zeros(len(d), dtype=bool)
        h = health[name]
        h.gaps, h.gap_s = int(big.sum()), float(d[big].sum())
        h.longest_gap_s = float(d.max()) if len(d) else 0.0
        for s in db.get_message_by_name(name).signals:
            pts = [(r[0], r[1][s.name]) for r in rs if s.name in r[1]]
            if pts:
                series[f"{name}.{s.name}"] = (np.array([p[0] for p in pts]), np.array([p[1] for p in pts], dtype=float))
    t_all = [series[s][0] for s in series]
    return DaqLog(path, float(min(t[0] for t in t_all)), float(max(t[-1] for t in t_all)), series, health,
                  other, errors, other_ids, notes)

